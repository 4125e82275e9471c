"""The Make chain of the paper's experiment, end to end, its resumption, and
a failing field.

Runs ``make table`` on a small grid (640^2 fields, PSF_1, two shears, one
image each) into a temporary directory; then the same grid again, this
time interrupted (Ctrl-C to make's process group) after the first field,
and resumed: the tables must be identical (every step is seeded and
written atomically, so an interrupted run leaves no half-written file).
Then a field that fails: the grid goes on, the table is made from the
other field and says which failed, where and why; once the field is
repaired, make table gives the complete table again.
"""

import csv
import json
import os
import shutil
import signal
import subprocess
import time

import pytest

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
ARGS = ["NPIX=640", "PSFS=1", "SHEARS=1 3", "N=1"]


def _default_sigint():
    # a test run started in the background of a shell inherits SIGINT ignored,
    # and make keeps ignoring it: give make the Ctrl-C a user's make has
    signal.signal(signal.SIGINT, signal.SIG_DFL)


def _make(grid, *extra, **kw):
    cmd = ["make", "--no-print-directory", "-C", ROOT, "table", f"GRID={grid}", *ARGS, *extra]
    return subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                            start_new_session=True, preexec_fn=_default_sigint, **kw)


@pytest.fixture(scope="module")
def reference(chain_reference):
    """The grid made in one go, and make's output (conftest.py: shared with the
    hostile-input tests of the chain)."""
    return chain_reference


@pytest.mark.slow
def test_make_table_and_resume(reference, tmp_path):
    ref, out = reference
    table = (ref / "table.md").read_text()
    assert "PSF_1 scalar" in table and "PSF_1 tensor" in table
    assert "left out" not in table
    for name in ("table.csv", "cells.csv", "shear_psf.png", "angles.png"):
        assert (ref / name).is_file(), name
    assert not (ref / "failures.csv").exists()
    assert "grid: 2/2 fields done" in out  # progress on stderr

    # interrupted after the first field, then resumed
    run = tmp_path / "run"
    p = _make(run)
    t0 = time.time()
    while not list(run.glob("psf1/s*/1/shear.json")):
        assert p.poll() is None, "make finished before it could be interrupted"
        assert time.time() - t0 < 600
        time.sleep(0.2)
    os.killpg(p.pid, signal.SIGINT)
    p.communicate(timeout=120)
    assert p.returncode != 0
    assert not (run / "table.md").exists()
    assert not [f for f in run.rglob("*.tmp")], "a half-written file was left behind"
    p = _make(run)
    out, _ = p.communicate(timeout=900)
    assert p.returncode == 0, out[-3000:]
    assert (run / "table.md").read_text() == table


@pytest.mark.slow
def test_a_failing_field_is_left_out_and_reported(reference, tmp_path):
    ref, _ = reference
    grid = tmp_path / "grid"
    shutil.copytree(ref, grid)  # times kept: up to date
    for name in ("table.md", "table.csv", "cells.csv"):
        os.remove(grid / name)
    bad = grid / "psf1" / "s3" / "1"
    time.sleep(1.1)  # a newer image: its chain is made again
    (bad / "image.fits").write_bytes(b"not a FITS file" * 100)
    p = _make(grid)
    out, _ = p.communicate(timeout=600)
    assert p.returncode == 0, out[-3000:]  # the grid went on; the table was made
    assert "ksb-findpeaks: error:" in out
    rec = json.loads((bad / "failed.json").read_text())
    assert rec["step"] == "ksb-findpeaks" and rec["status"] == 2
    assert str(bad / "image.fits") in rec["error"]
    table = (grid / "table.md").read_text()
    assert "1 of 2 fields left out: 1 failed at ksb-findpeaks" in table
    assert "psf1/s3/1" in table and "n/a" in table
    with open(grid / "failures.csv") as fh:
        rows = list(csv.DictReader(fh))
    assert [(r["field"], r["state"], r["step"]) for r in rows] == \
        [("psf1/s3/1", "failed", "ksb-findpeaks")]
    # the other field's cell is the reference's (the bootstrap draws cells in order)
    with open(grid / "cells.csv") as fh, open(ref / "cells.csv") as fr:
        assert list(csv.reader(fh)) == [r for r in csv.reader(fr) if r[1] in ("shear", "1")]

    # repaired: the field is made again, and the table is the complete one
    os.remove(bad / "image.fits")
    p = _make(grid)
    out, _ = p.communicate(timeout=600)
    assert p.returncode == 0, out[-3000:]
    assert not (bad / "failed.json").exists() and not (grid / "failures.csv").exists()
    for name in ("table.md", "table.csv", "cells.csv"):
        assert (grid / name).read_bytes() == (ref / name).read_bytes(), name
