"""The documentation: generated tables current, every tool and table documented,
the paper cited by its printed numbers (no LaTeX labels left)."""

import re
from pathlib import Path

import pytest

from ksb import flags, paper, schema
from ksb.cli import docs

ROOT = Path(__file__).resolve().parents[1]
FILES = docs.default_files(ROOT)


def test_generated_blocks_are_current():
    stale = docs.update(FILES, check=True)
    assert not stale, ("stale generated docs (run `.venv/bin/python -m ksb.cli.docs`): "
                       + "; ".join(stale))


def test_every_tool_table_and_flag_is_documented():
    found = set(docs.blocks(FILES))
    missing = [f"options {t}" for t in docs.TOOLS if f"options {t}" not in found]
    missing += [f"columns {t}" for t in schema.TABLES if f"columns {t}" not in found]
    missing += [k for k in ("flags", "labels") if k not in found]
    assert not missing, f"no generated block for: {', '.join(missing)}"
    readme = (ROOT / "README.md").read_text()
    assert flags.markdown_table() in readme


def test_option_table_says_what_help_says():
    text = docs.options_table("ksb-measure")
    o = next(o for o in docs.tool("ksb-measure").options if o.name == "box_factor")
    row = next(line for line in text.splitlines() if line.startswith("| `--box-factor`"))
    assert f"`{o.default_text()}`" in row and "| rg |" in row and ">= 0.5" in row
    # '|' in a help text must not split the cell, '*' not start emphasis
    assert "\\|dx\\|" in row and "\\*" in row
    bool_row = next(line for line in docs.options_table("ksb-stuff").splitlines()
                    if "`igm`" in line)
    assert "`--igm` / `--no-igm`" in bool_row


def test_render_replaces_only_the_blocks(tmp_path):
    md = tmp_path / "page.md"
    md.write_text("intro\n<!-- BEGIN columns qpoly -->\nold\n<!-- END columns qpoly -->\n"
                  "outro\n")
    assert docs.main(["--check", str(md)]) == 1
    assert md.read_text().count("old") == 1          # --check changes nothing
    assert docs.main([str(md)]) == 0
    text = md.read_text()
    assert text.startswith("intro\n") and text.endswith("outro\n") and "old" not in text
    assert docs.columns_table("qpoly") in text
    assert docs.main(["--check", str(md)]) == 0


@pytest.mark.parametrize("text, problem", [
    ("<!-- BEGIN options ksb-measure -->\n", "no '<!-- END options ksb-measure -->'"),
    ("<!-- BEGIN nonsense -->\n<!-- END nonsense -->\n", "unknown block kind"),
    ("<!-- BEGIN options ksb-nope -->\n<!-- END options ksb-nope -->\n", "unknown tool"),
    ("<!-- BEGIN columns nope -->\n<!-- END columns nope -->\n", "unknown table"),
])
def test_bad_blocks_are_errors(tmp_path, capsys, text, problem):
    md = tmp_path / "bad.md"
    md.write_text(text)
    assert docs.main([str(md)]) == 2
    assert problem in capsys.readouterr().err


def test_paper_numbering():
    n = paper.NUMBERING
    for kind, count in (("eq", 23), ("fig", 17), ("table", 4), ("step", 8)):
        numbers = [int(i.number) for i in n if i.kind == kind]
        assert numbers == list(range(1, count + 1)), kind
    assert len(paper.LABELS) == sum(1 for i in n if i.label)
    assert paper.cite("goodposeq") == "eq. (16)"
    assert paper.cite("applicationref") == "sect. 2.1"
    assert paper.cite("summary2table") == "table 3"
    assert paper.cite("psfsfig") == "fig. 13"
    assert paper.cite("sortoutstep") == "step 3"


#: labels that are also the names of make gauss's output files (truevalues.csv,
#: ...): allowed as names, not as citations
FILE_NAMES = {"truevalues", "measuredvalues", "noisevalues", "weightbestfig", "rganisofig"}
#: where the labels belong: the numbering, its page and its test
LABEL_HOMES = {ROOT / "ksb" / "paper.py", ROOT / "docs" / "paper-labels.md",
               Path(__file__).resolve()}


def _sources():
    for pattern in ("ksb/**/*.py", "bin/*.py", "tests/*.py", "configs/**/*.yaml",
                    "README.md", "docs/*.md", "Makefile", "pyproject.toml"):
        for path in sorted(ROOT.glob(pattern)):
            if path not in LABEL_HOMES:
                yield path


def test_no_latex_label_cited():
    names = sorted(paper.LABELS, key=len, reverse=True)
    bare = re.compile(r"(?<![\w:])(" + "|".join(re.escape(n) for n in names
                                                if n not in FILE_NAMES) + r")\b")
    cited = re.compile(r"\b(eqs?|sects?|sections?|tables?|figs?|figures?|steps?)\.?\s*\(?\s*("
                       + "|".join(FILE_NAMES) + r")\b", re.IGNORECASE)
    found = []
    for path in _sources():
        for i, line in enumerate(path.read_text().splitlines(), start=1):
            for m in list(bare.finditer(line)) + list(cited.finditer(line)):
                found.append(f"{path.relative_to(ROOT)}:{i}: {m.group(0)}")
    assert not found, ("cite the paper by its printed numbers (docs/paper-labels.md), "
                       "not by LaTeX labels:\n" + "\n".join(found))


def _anchor(heading):
    """GitHub's anchor of a Markdown heading."""
    text = re.sub(r"[^\w\- ]", "", heading.strip().lower().replace("`", ""))
    return text.replace(" ", "-")


def test_links_between_pages_resolve():
    link = re.compile(r"\]\(([^)#\s]*)(?:#([^)\s]+))?\)")
    bad = []
    for page in FILES:
        for target, anchor in link.findall(page.read_text()):
            if target.startswith(("http:", "https:")):
                continue
            dest = (page.parent / target).resolve() if target else page
            if not dest.exists():
                bad.append(f"{page.name}: {target} (no such file)")
                continue
            if anchor and dest.suffix == ".md":
                heads = {_anchor(line.lstrip("#")) for line in dest.read_text().splitlines()
                         if line.startswith("#")}
                if anchor not in heads:
                    bad.append(f"{page.name}: {target}#{anchor} (no such heading)")
    assert not bad, "broken links: " + "; ".join(bad)
