"""The generated parts of the documentation, held in sync with the code.

README.md and the pages in docs/ contain blocks between two markers::

    <!-- BEGIN options ksb-measure -->
    ...
    <!-- END options ksb-measure -->

whose contents are made here from the one declaration of each fact:

* ``options TOOL``: the option table of a tool (``ksb-measure``, ...,
  ``skytable``, ``report``), from ``TOOL.options`` of its module in
  :mod:`ksb.cli` (which the config dataclasses declare, :mod:`ksb.config`);
* ``columns TABLE``: the columns of a table of :data:`ksb.schema.TABLES`
  (name, type, unit, meaning);
* ``flags``: the bit flags, :func:`ksb.flags.markdown_table`;
* ``labels``: the paper's LaTeX labels and printed numbers,
  :data:`ksb.paper.NUMBERING`.

``python -m ksb.cli.docs`` rewrites every block in place; ``python -m ksb.cli.docs
--check`` changes nothing and exits with status 1, naming each stale
block, when a block differs from what the code says (``make test`` runs
that check, tests/test_docs.py).  Text outside the blocks is never touched.

This module imports the command-line modules (for their option tables);
it does no numerical work.
"""

import argparse
import importlib
import re
import sys
from pathlib import Path

import numpy as np

from ..errors import InputError

#: tool name -> module of ksb.cli holding its ``TOOL``
TOOLS = {
    "ksb-stuff": "stuff",
    "ksb-skymaker": "skymaker",
    "ksb-findpeaks": "findpeaks",
    "ksb-measure": "measure",
    "ksb-psffit": "psffit",
    "ksb-shear": "shear",
    "ksb-metacal": "metacal",
    "skytable": "skytable",
    "report": "report",
    "slurmgrid": "slurmgrid",
    "slurmbias": "slurmbias",
    "posdiff": "posdiff",
    "validation": "validation",
}

#: the repository (README.md, docs/) of this checkout
ROOT = Path(__file__).resolve().parents[2]

_BEGIN = re.compile(r"^<!-- BEGIN (\w+)(?: ([\w.:-]+))? -->$")
_END = "<!-- END {} -->"


def cell(text):
    """``text`` safe inside a Markdown table cell: ``|`` would split the cell,
    ``*`` start emphasis (``P*sm``), ``<`` an HTML tag (``<tr P*sh>``)."""
    return (str(text).replace("\\", "\\\\").replace("|", "\\|").replace("*", "\\*")
            .replace("<", "&lt;"))


def tool(name):
    """The :class:`ksb.cli.common.Tool` called ``name``."""
    if name not in TOOLS:
        raise KeyError(f"unknown tool {name!r} (known: {', '.join(TOOLS)})")
    return importlib.import_module(f"ksb.cli.{TOOLS[name]}").TOOL


def _type(o):
    if o.type is tuple:
        return f"list of {o.item.__name__}"
    return o.type.__name__


def _allowed(o):
    parts = []
    if o.choices:
        parts.append("one of " + ", ".join(f"`{c}`" for c in o.choices))
    for bound, sign in (("ge", ">="), ("gt", ">"), ("le", "<="), ("lt", "<")):
        value = getattr(o, bound)
        if value is not None:
            parts.append(f"{sign} {value:g}")
    if o.type is tuple and o.length is not None:
        lengths = (o.length,) if isinstance(o.length, int) else tuple(o.length)
        parts.append(" or ".join(str(n) for n in lengths) + " values")
    return cell("; ".join(parts))


def _flag(o):
    if o.type is bool:
        base = o.flag[2:]
        return f"`--{base}` / `--no-{base}`"
    return f"`{o.flag}`"


def _default(o):
    text = o.default_text()
    return f"`{text}`" if text else "(empty)"


def options_table(name):
    """The option table of tool ``name`` as Markdown: flag, config-file key,
    type, default, unit, allowed values, meaning (the --help text)."""
    options = tool(name).options
    if not options:
        return "No options besides the common ones (`-o`, `-c`, `-q`, `--help`, `--version`)."
    rows = ["| flag | YAML key | type | default | unit | allowed | meaning |",
            "|---|---|---|---|---|---|---|"]
    for o in options:
        rows.append(f"| {_flag(o)} | `{o.name}` | {_type(o)} | {_default(o)} | "
                    f"{cell(o.unit)} | {_allowed(o)} | {cell(o.help)} |")
    return "\n".join(rows)


def columns_table(table):
    """The columns of schema table ``table`` as Markdown: name, numpy type,
    unit (TUNIT), meaning (the TTYPE comment)."""
    from .. import schema
    if table not in schema.TABLES:
        raise KeyError(f"unknown table {table!r} (known: {', '.join(schema.TABLES)})")
    rows = ["| column | type | unit | meaning |", "|---|---|---|---|"]
    for c in schema.TABLES[table]:
        rows.append(f"| `{c.name}` | {np.dtype(c.dtype).name} | {cell(c.unit)} | "
                    f"{cell(c.doc)} |")
    return "\n".join(rows)


def flags_table(_arg=None):
    """The flag table (:func:`ksb.flags.markdown_table`)."""
    from .. import flags
    return flags.markdown_table()


def labels_table(_arg=None):
    """The paper's numbered items: printed number, kind, LaTeX label, what."""
    from .. import paper
    rows = ["| printed | kind | LaTeX label | what |", "|---|---|---|---|"]
    for n in paper.NUMBERING:
        label = f"`{n.label}`" if n.label else ""
        rows.append(f"| {paper.printed(n)} | {n.kind} | {label} | {cell(n.what)} |")
    return "\n".join(rows)


MAKERS = {"options": options_table, "columns": columns_table, "flags": flags_table,
          "labels": labels_table}


def render(text, source="text"):
    """``text`` with every block regenerated; returns (new text, [block names])."""
    lines = text.split("\n")
    out, blocks, i = [], [], 0
    while i < len(lines):
        m = _BEGIN.match(lines[i])
        if not m:
            out.append(lines[i])
            i += 1
            continue
        kind, arg = m.group(1), m.group(2)
        key = f"{kind} {arg}" if arg else kind
        end = _END.format(key)
        try:
            j = lines.index(end, i + 1)
        except ValueError:
            raise InputError(f"block '{key}' has no '{end}'", source) from None
        if kind not in MAKERS:
            raise InputError(f"unknown block kind {kind!r} (known: {', '.join(MAKERS)})",
                             source)
        try:
            body = MAKERS[kind](arg)
        except KeyError as exc:
            raise InputError(f"block '{key}': {exc.args[0]}", source) from None
        out += [lines[i], "", body, "", end]
        blocks.append(key)
        i = j + 1
    return "\n".join(out), blocks


def default_files(root=ROOT):
    """README.md and every docs/*.md of the repository at ``root``."""
    root = Path(root)
    return [root / "README.md"] + sorted((root / "docs").glob("*.md"))


def update(paths, check=False):
    """Regenerate the blocks of ``paths`` (rewrite them unless ``check``).

    Returns the list of ``"FILE: block"`` strings that were (or, with
    ``check``, would be) changed.
    """
    stale = []
    for path in paths:
        path = Path(path)
        old = path.read_text()
        new, blocks = render(old, str(path))
        if new == old:
            continue
        _, old_blocks = _split(old)
        _, new_blocks = _split(new)
        stale += [f"{path}: {k}" for k in blocks if old_blocks.get(k) != new_blocks.get(k)]
        if not check:
            path.write_text(new)
    return stale


def _split(text):
    """(text outside blocks, {block: body}) of a Markdown file."""
    bodies, rest, key, buf = {}, [], None, []
    for line in text.split("\n"):
        m = _BEGIN.match(line)
        if key is None and m:
            key = f"{m.group(1)} {m.group(2)}" if m.group(2) else m.group(1)
            buf = []
        elif key is not None and line == _END.format(key):
            bodies[key] = "\n".join(buf)
            key = None
        elif key is not None:
            buf.append(line)
        else:
            rest.append(line)
    return "\n".join(rest), bodies


def blocks(paths):
    """Every block name found in ``paths`` ("options ksb-measure", ...)."""
    found = []
    for path in paths:
        found += list(_split(Path(path).read_text())[1])
    return found


def main(argv=None):
    """``python -m ksb.cli.docs [--check] [FILE.md ...]``; returns the exit status."""
    p = argparse.ArgumentParser(prog="python -m ksb.cli.docs", description=(
        "Regenerate the option, column, flag and label tables of README.md and "
        "docs/*.md from the code."))
    p.add_argument("files", nargs="*", help="Markdown files (default: README.md, docs/*.md)")
    p.add_argument("--check", action="store_true",
                   help="change nothing; exit 1 if any block is stale")
    args = p.parse_args(argv)
    paths = [Path(f) for f in args.files] or default_files()
    try:
        stale = update(paths, check=args.check)
    except (OSError, ValueError) as exc:
        print(f"ksb.cli.docs: error: {exc}", file=sys.stderr)
        return 2
    for s in stale:
        print(f"ksb.cli.docs: {'stale' if args.check else 'updated'}: {s}", file=sys.stderr)
    if args.check and stale:
        print("ksb.cli.docs: run `python -m ksb.cli.docs` to regenerate", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
