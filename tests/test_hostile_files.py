"""Hostile input, classes 1 and 2 of issue 12: outputs that are inputs or not plain
files, and the operating system saying no.

Every row is one case: its id, what it checks, the command (files relative
to a fresh copy of the hostile fixture, :mod:`ksb.testing.hostile`), and
what the one-line error must name.  A refusal must be exit 2 with one line
``TOOL: error: SOURCE: problem``, nothing written and every input untouched,
found before any work is done (:func:`ksb.testing.hostile.play`).
"""

import os
import shutil
import stat
import subprocess
import sys
import threading

import fitsio
import pytest

from ksb.testing.hostile import Case, play

ROOT = os.geteuid() == 0

#: each tool's command with OUT for the output, and its first input file
COMMANDS = {
    "stuff": (["-o", "OUT", "--nx", "64", "--ny", "64", "-c", "stuff"], None),
    "skymaker": (["cat.fits", "-o", "OUT", "--nx", "64", "--ny", "64"], "cat.fits"),
    "findpeaks": (["image.fits", "-o", "OUT"], "image.fits"),
    "measure": (["image.fits", "peaks.fits", "-o", "OUT"], "image.fits"),
    "psffit": (["shapes.fits", "image.fits", "-o", "OUT"], "shapes.fits"),
    "shear": (["shapes.fits", "psf.fits", "-o", "OUT"], "shapes.fits"),
}
SECOND = {"measure": "peaks.fits", "psffit": "image.fits", "shear": "psf.fits"}


def cmd(tool, out, *extra):
    argv, _ = COMMANDS[tool]
    return [out if a == "OUT" else a for a in argv] + list(extra)


def link(name, target):
    return lambda d: os.symlink(target, os.path.join(d, name))


def hardlink(name, target):
    return lambda d: os.link(os.path.join(d, target), os.path.join(d, name))


def device(name):
    """A character device like /dev/null (as root; otherwise the case is skipped)."""
    def setup(d):
        if not ROOT:
            pytest.skip("making a device node needs root")
        os.mknod(os.path.join(d, name), 0o666 | stat.S_IFCHR, os.makedev(1, 3))
    return setup


def fifo(name):
    return lambda d: os.mkfifo(os.path.join(d, name))


def written(name, *, link_to=None):
    """check: ``name`` is a valid FITS file now (through the link ``link_to``)."""
    def check(d, out, err):
        with fitsio.FITS(os.path.join(d, name)) as f:
            assert len(f) >= 1
        if link_to:
            assert os.path.islink(os.path.join(d, link_to)), "the link was replaced"
    return check


LONG = "x" * 300 + ".fits"
LONG_OK = "y" * 240 + ".fits"   # fits the file system; its temporary name is shortened

CASES = []
for tool, (argv, first) in COMMANDS.items():
    t = f"ksb-{tool}"
    inp = first or "stuff.yaml"
    setup_in = None
    if first is None:  # ksb-stuff reads no file but its config: that is its input
        def setup_in(d):
            with open(os.path.join(d, "stuff.yaml"), "w") as fh:
                fh.write("nx: 64\n")
        argv_in = ["-o", "stuff.yaml", "-c", "stuff.yaml"]
    CASES += [
        # class 1: an output that is an input, or not a plain file
        Case(f"out-is-input-{tool}", f"{t} -o its own input: refused, the input kept", tool,
             cmd(tool, inp) if first else argv_in, inp, "would overwrite an input file",
             setup=setup_in),
        Case(f"out-symlink-to-input-{tool}", f"{t} -o a symbolic link to its input: the "
             "same file by identity, refused", tool,
             cmd(tool, "lnk.fits") if first else argv_in[:1] + ["lnk.fits"] + argv_in[2:],
             "lnk.fits", "would overwrite an input file",
             setup=(link("lnk.fits", inp) if first else
                    (lambda d, s=setup_in: (s(d), link("lnk.fits", "stuff.yaml")(d))))),
        Case(f"out-hardlink-to-input-{tool}", f"{t} -o a hard link to its input: refused",
             tool, cmd(tool, "hard.fits") if first else
             argv_in[:1] + ["hard.fits"] + argv_in[2:], "hard.fits",
             "would overwrite an input file",
             setup=(hardlink("hard.fits", inp) if first else
                    (lambda d, s=setup_in: (s(d), hardlink("hard.fits", "stuff.yaml")(d))))),
        Case(f"out-input-via-dotdot-{tool}", f"{t} -o the input named through adir/..: "
             "refused", tool, cmd(tool, f"adir/../{inp}") if first else
             ["-o", "adir/../stuff.yaml", "-c", "stuff.yaml"], f"adir/../{inp}",
             "would overwrite an input file", setup=setup_in),
        Case(f"out-device-{tool}", f"{t} -o a character device (as /dev/null is): refused, "
             "not replaced by a regular file", tool, cmd(tool, "null"), "null",
             "not a regular file", setup=device("null")),
        Case(f"out-fifo-{tool}", f"{t} -o a named pipe: refused", tool, cmd(tool, "pipe"),
             "pipe", "not a regular file", setup=fifo("pipe")),
        Case(f"out-symlink-to-device-{tool}", f"{t} -o a link to a device: refused", tool,
             cmd(tool, "ln_null"), "ln_null", "not a regular file",
             setup=lambda d: (device("null")(d), link("ln_null", "null")(d))),
        # class 2: the operating system saying no, found before the work
        Case(f"os-out-is-directory-{tool}", f"{t} -o an existing directory: refused at "
             "once", tool, cmd(tool, "adir"), "adir", "is a directory"),
        Case(f"os-out-dir-missing-{tool}", f"{t} -o into a directory that does not exist",
             tool, cmd(tool, "nodir/out.fits"), "nodir/out.fits",
             "output directory does not exist"),
        Case(f"os-out-parent-is-file-{tool}", f"{t} -o under a regular file", tool,
             cmd(tool, "list.txt/out.fits"), "list.txt/out.fits",
             "output directory does not exist"),
        Case(f"os-out-name-too-long-{tool}", f"{t} -o a 300-character file name", tool,
             cmd(tool, LONG), LONG, "file name too long"),
        Case(f"os-config-is-directory-{tool}", f"{t} -c a directory: 'is a directory', not "
             "'no such config file'", tool, cmd(tool, "out.fits", "-c", "adir"), "adir",
             "is a directory, not a config file"),
        Case(f"os-config-not-utf8-{tool}", f"{t} -c a binary file: not text", tool,
             cmd(tool, "out.fits", "-c", "binary.yaml"), "binary.yaml", "not a text file"),
        Case(f"os-config-device-{tool}", f"{t} -c /dev/zero: not a regular file", tool,
             cmd(tool, "out.fits", "-c", "/dev/zero"), "/dev/zero", "not a regular file"),
        Case(f"os-config-missing-{tool}", f"{t} -c a file that does not exist", tool,
             cmd(tool, "out.fits", "-c", "nofile.yaml"), "nofile.yaml",
             "no such config file"),
    ]
    if first:
        CASES += [
            Case(f"os-input-missing-{tool}", f"{t} an input that does not exist", tool,
                 [a.replace(first, "missing.fits") for a in cmd(tool, "out.fits")],
                 "missing.fits", "no such file"),
            Case(f"os-input-directory-{tool}", f"{t} a directory as input", tool,
                 [a.replace(first, "adir") for a in cmd(tool, "out.fits")], "adir",
                 "is a directory"),
            Case(f"os-input-device-{tool}", f"{t} /dev/zero as input: not read forever",
                 tool, [a.replace(first, "/dev/zero") for a in cmd(tool, "out.fits")],
                 "/dev/zero", "not a regular file"),
            Case(f"os-input-fifo-{tool}", f"{t} a named pipe as input: refused, not "
                 "blocked on", tool, [a.replace(first, "pipe") for a in cmd(tool, "out.fits")],
                 "pipe", "not a regular file", setup=fifo("pipe")),
            Case(f"out-long-name-ok-{tool}", f"{t} -o a 245-character name: written (the "
                 "temporary name is shortened to fit)", tool, cmd(tool, LONG_OK), status=0,
                 check=written(LONG_OK)),
            Case(f"out-symlink-writes-through-{tool}", f"{t} -o a link to another file: "
                 "the link's target is replaced, the link kept", tool,
                 cmd(tool, "lnk_other.fits"), status=0,
                 check=written("other.fits", link_to="lnk_other.fits"),
                 setup=lambda d: (open(os.path.join(d, "other.fits"), "w").close(),
                                  link("lnk_other.fits", "other.fits")(d))),
        ]
    if tool in SECOND:
        second = SECOND[tool]
        CASES += [
            Case(f"out-is-second-input-{tool}", f"{t} -o its second input", tool,
                 cmd(tool, second), second, "would overwrite an input file"),
            Case(f"os-second-input-directory-{tool}", f"{t} a directory as second input",
                 tool, [a.replace(second, "adir") for a in cmd(tool, "out.fits")], "adir",
                 "is a directory"),
        ]

# the other outputs and the option files
CASES += [
    Case("out-truth-is-catalogue", "ksb-skymaker --truth the catalogue", "skymaker",
         cmd("skymaker", "out.fits", "--truth", "cat.fits"), "cat.fits",
         "would overwrite an input file"),
    Case("out-truth-is-output", "ksb-skymaker --truth the same file as -o", "skymaker",
         cmd("skymaker", "out.fits", "--truth", "out.fits"), "out.fits",
         "two outputs are the same file"),
    Case("out-psf-out-link-to-output", "ksb-skymaker --psf-out a link to -o", "skymaker",
         cmd("skymaker", "out.fits", "--psf-out", "lnk.fits"), "lnk.fits",
         "two outputs are the same file", setup=link("lnk.fits", "out.fits")),
    Case("out-psf-out-directory", "ksb-skymaker --psf-out a directory", "skymaker",
         cmd("skymaker", "out.fits", "--psf-out", "adir"), "adir", "is a directory"),
    Case("out-truth-device", "ksb-skymaker --truth a device", "skymaker",
         cmd("skymaker", "out.fits", "--truth", "null"), "null", "not a regular file",
         setup=device("null")),
    Case("out-regions-is-image", "ksb-findpeaks --regions the image", "findpeaks",
         cmd("findpeaks", "out.fits", "--regions", "image.fits"), "image.fits",
         "would overwrite an input file"),
    Case("out-regions-link-to-output", "ksb-findpeaks --regions a link to -o", "findpeaks",
         cmd("findpeaks", "out.fits", "--regions", "r.reg"), "r.reg",
         "two outputs are the same file", setup=link("r.reg", "out.fits")),
    Case("out-regions-too-long", "ksb-findpeaks --regions a 300-character name",
         "findpeaks", cmd("findpeaks", "out.fits", "--regions", "r" * 300), "r" * 300,
         "file name too long"),
    Case("out-list-is-output", "ksb-stuff --list the same file as -o", "stuff",
         ["-o", "out.fits", "--list", "out.fits", "--nx", "64", "--ny", "64"], "out.fits",
         "two outputs are the same file"),
    Case("out-list-directory", "ksb-stuff --list a directory", "stuff",
         ["-o", "out.fits", "--list", "adir", "--nx", "64", "--ny", "64"], "adir",
         "is a directory"),
    Case("out-json-is-shapes", "ksb-shear --json the SHAPES file", "shear",
         cmd("shear", "out.fits", "--json", "shapes.fits"), "shapes.fits",
         "would overwrite an input file"),
    Case("out-json-is-output", "ksb-shear --json the same file as -o", "shear",
         cmd("shear", "out.fits", "--json", "out.fits"), "out.fits",
         "two outputs are the same file"),
    Case("out-json-link-to-psf", "ksb-shear --json a link to PSFMODEL", "shear",
         cmd("shear", "out.fits", "--json", "j.json"), "j.json",
         "would overwrite an input file", setup=link("j.json", "psf.fits")),
    Case("out-json-fifo", "ksb-shear --json a named pipe", "shear",
         cmd("shear", "out.fits", "--json", "pipe"), "pipe", "not a regular file",
         setup=fifo("pipe")),
    Case("out-plot-dir-missing", "ksb-psffit --plot into a missing directory", "psffit",
         cmd("psffit", "out.fits", "--plot", "nodir/p"), "nodir/p_rhmag.png",
         "output directory does not exist"),
    Case("out-plot-is-input", "ksb-psffit --plot whose PREFIX_rhmag.png is an input",
         "psffit", cmd("psffit", "out.fits", "--plot", "q"), "q_rhmag.png",
         "would overwrite an input file", setup=link("q_rhmag.png", "image.fits")),
    Case("out-is-mask", "ksb-measure -o its --mask file", "measure",
         cmd("measure", "zeros.fits", "--mask", "zeros.fits"), "zeros.fits",
         "would overwrite an input file \\(--mask\\)"),
    Case("out-is-weight", "ksb-findpeaks -o its --weight file (via a link)", "findpeaks",
         cmd("findpeaks", "w.fits", "--weight", "ones.fits"), "w.fits",
         "would overwrite an input file \\(--weight\\)", setup=link("w.fits", "ones.fits")),
    Case("out-is-flag-map", "ksb-psffit -o its --flag-map file", "psffit",
         cmd("psffit", "flags.fits", "--flag-map", "flags.fits"), "flags.fits",
         "would overwrite an input file \\(--flag-map\\)"),
    Case("out-is-config", "ksb-findpeaks -o its -c config file", "findpeaks",
         cmd("findpeaks", "good.yaml", "-c", "good.yaml"), "good.yaml",
         "would overwrite an input file \\(-c"),
    Case("out-fits-ext-input", "ksb-findpeaks 'image.fits[0]' -o image.fits: the file "
         "of FILE[EXT] is the input", "findpeaks", ["image.fits[0]", "-o", "image.fits"],
         "image.fits", "would overwrite an input file"),
    Case("out-replaces-regular-file", "ksb-findpeaks -o an existing regular file: replaced",
         "findpeaks", cmd("findpeaks", "list.txt"), status=0, check=written("list.txt")),
    Case("os-mask-directory", "ksb-measure --mask a directory", "measure",
         cmd("measure", "out.fits", "--mask", "adir"), "adir", "is a directory"),
    Case("os-weight-missing", "ksb-findpeaks --weight a missing file", "findpeaks",
         cmd("findpeaks", "out.fits", "--weight", "nofile.fits"), "nofile.fits",
         "no such file"),
    Case("os-flag-map-device", "ksb-measure --flag-map /dev/zero", "measure",
         cmd("measure", "out.fits", "--flag-map", "/dev/zero"), "/dev/zero",
         "not a regular file"),
    Case("os-catalogue-directory", "ksb-skymaker a directory as CATALOG", "skymaker",
         ["adir", "-o", "out.fits"], "adir", "is a directory, not a catalogue"),
    Case("os-catalogue-not-ascii", "ksb-skymaker a list that is not ASCII", "skymaker",
         ["latin1.txt", "-o", "out.fits"], "latin1.txt", "cannot read as an ASCII list"),
    Case("os-catalogue-dev-null", "ksb-skymaker /dev/null as CATALOG: refused, not a "
         "stars-only image", "skymaker", ["/dev/null", "-o", "out.fits"], "/dev/null",
         "not a regular file"),
    Case("os-image-not-fits", "ksb-findpeaks a text file as IMAGE", "findpeaks",
         ["list.txt", "-o", "out.fits"], "list.txt",
         "not a readable FITS file"),
    Case("os-image-empty-file", "ksb-measure an empty file as IMAGE", "measure",
         ["empty", "peaks.fits", "-o", "out.fits"], "empty", "not a readable FITS file"),
    Case("os-table-empty-file", "ksb-measure an empty file as PEAKS", "measure",
         ["image.fits", "empty", "-o", "out.fits"], "empty", "not a readable FITS file"),
    Case("os-skytable-grid-file", "skytable a file as GRID", "skytable",
         ["list.txt", "-o", "t.md"], "list.txt", "not a directory"),
    Case("os-skytable-out-directory", "skytable -o a directory", "skytable",
         [".", "-o", "adir"], "adir", "is a directory"),
]


def _fifo_writer(path, text):
    def write():
        with open(path, "w") as fh:
            fh.write(text)
    t = threading.Thread(target=write, daemon=True)
    t.start()
    return t


@pytest.mark.parametrize("case", CASES, ids=[c.id for c in CASES])
def test_hostile_files(case, case_dir):
    play(case, case_dir)


def test_a_config_in_a_pipe_is_read(case_dir):
    """-c <(...) : a named pipe is a config file read once (case os-config-fifo)."""
    os.mkfifo("cfg.pipe")
    writer = _fifo_writer("cfg.pipe", "nu_min: 1e300\n")
    case = Case("os-config-fifo", "ksb-findpeaks -c a named pipe holding YAML: read",
                "findpeaks", cmd("findpeaks", "out.fits", "-c", "cfg.pipe"), "cfg.pipe",
                "nu_min: 1e\\+300 is above the maximum")
    play(case, case_dir)
    writer.join(5)


#: a read-only output directory (as root: without the capability to override it)
READONLY = [(tool, cmd(tool, "ro/out.fits")) for tool in COMMANDS]
SETPRIV = shutil.which("setpriv")


@pytest.mark.parametrize("tool,argv", READONLY, ids=[f"os-readonly-dir-{t}" for t, _ in
                                                      READONLY])
def test_read_only_output_directory(tool, argv, case_dir):
    """os-readonly-dir-TOOL: -o into a directory that may not be written: exit 2
    naming the output and the reason, before the work.  Root may write anywhere,
    so as root the tool runs without CAP_DAC_OVERRIDE (setpriv)."""
    os.mkdir("ro")
    os.chmod("ro", 0o555)
    try:
        if not ROOT:
            play(Case(f"os-readonly-dir-{tool}", "-o into a read-only directory", tool, argv,
                      "ro/out.fits", "cannot write in the output directory"), case_dir)
            return
        if SETPRIV is None:
            pytest.skip("as root this needs setpriv to drop CAP_DAC_OVERRIDE")
        code = f"import sys; from ksb.cli.{tool} import main; sys.exit(main(sys.argv[1:]))"
        p = subprocess.run([SETPRIV, "--bounding-set=-dac_override,-dac_read_search", "--",
                            sys.executable, "-c", code, *argv], cwd=case_dir,
                           capture_output=True, text=True, timeout=120, check=False)
        lines = p.stderr.splitlines()
        assert p.returncode == 2, p.stderr
        assert len(lines) == 1, lines
        assert lines[0].startswith(f"ksb-{tool}: error: ro/out.fits: cannot write in the "
                                   "output directory (Permission denied)"), lines
        assert os.listdir("ro") == []
    finally:
        os.chmod("ro", 0o755)
