"""The Make chain of the paper's experiment, end to end, and its resumption.

Runs ``make table`` on a small grid (640^2 fields, PSF_1, two shears, one
image each) into a temporary directory; then the same grid again, this
time interrupted (Ctrl-C to make's process group) after the first field,
and resumed: the tables must be identical (every step is seeded and
written atomically, so an interrupted run leaves no half-written file).
"""

import os
import signal
import subprocess
import time

import pytest

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
ARGS = ["NPIX=640", "PSFS=1", "SHEARS=1 3", "N=1"]


def _make(grid, *extra, **kw):
    cmd = ["make", "--no-print-directory", "-C", ROOT, "table", f"GRID={grid}", *ARGS, *extra]
    return subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                            start_new_session=True, **kw)


@pytest.mark.slow
def test_make_table_and_resume(tmp_path):
    ref = tmp_path / "ref"
    p = _make(ref)
    out, _ = p.communicate(timeout=900)
    assert p.returncode == 0, out[-3000:]
    table = (ref / "table.md").read_text()
    assert "PSF_1 scalar" in table and "PSF_1 tensor" in table
    for name in ("table.csv", "cells.csv", "shear_psf.png", "angles.png"):
        assert (ref / name).is_file(), name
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
