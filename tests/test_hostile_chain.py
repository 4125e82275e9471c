"""Hostile input, class 7 of issue 12: faults of the Make chain.

* ``make table`` killed with SIGKILL (make and every tool of its process
  group, nothing unwinds) at several points -- when the first catalogue is
  there, in the middle of a tool's write inside a field, after the first
  field is finished -- then run again: the products are the uninterrupted
  run's, bit for bit, and no temporary file is left anywhere.
* Two ``make table`` of the same grid at once: both succeed (no fixed
  temporary name, every product renamed into place, a stale temporary file
  told from a live one by its process), and the products are the
  reference's.

The reference is the grid made in one go (conftest.py's chain_reference,
shared with test_make_chain.py).
"""

import os
import re
import signal
import subprocess
import time

import fitsio
import numpy as np
import pytest
from conftest import CHAIN_ARGS, ROOT

from ksb import outputs

FIELDS = ("psf1/s1/1", "psf1/s3/1")
PRODUCTS = ("image.fits", "peaks.fits", "shapes.fits", "psf.fits", "shear.fits", "shear.json")


def _make(grid, *extra):
    cmd = ["make", "--no-print-directory", "-C", ROOT, "table", f"GRID={grid}", *CHAIN_ARGS,
           *extra]
    return subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                            start_new_session=True)


def _kill_when(p, ready, timeout=600):
    """SIGKILL make's whole process group as soon as ``ready()``; True if it was
    killed, False if make finished first."""
    t0 = time.time()
    while p.poll() is None:
        if ready():
            os.killpg(p.pid, signal.SIGKILL)
            p.communicate(timeout=60)
            return True
        assert time.time() - t0 < timeout, "make took too long"
        time.sleep(0.002)
    p.communicate(timeout=60)
    return False


TEMP = re.compile(r"^\..*\.[0-9a-f]{8}-(?P<pid>\d+)-\w{8}\.tmp$")


def _text(path):
    with open(path) as fh:
        return fh.read()


def _temps(grid):
    return [os.path.join(r, f) for r, _, files in os.walk(grid) for f in files
            if f.endswith(".tmp")]


def _fits_equal(a, b):
    with fitsio.FITS(a) as fa, fitsio.FITS(b) as fb:
        assert len(fa) == len(fb), (a, b)
        for ha, hb in zip(fa, fb):
            da, db = ha.read(), hb.read()
            if da is None or db is None:
                assert da is None and db is None
                continue
            if da.dtype.names:
                assert da.dtype.names == db.dtype.names
                for n in da.dtype.names:
                    np.testing.assert_array_equal(da[n], db[n], err_msg=f"{a} {n}")
            else:
                np.testing.assert_array_equal(da, db, err_msg=a)


def _same_products(grid, ref, fields=FIELDS, tables=True):
    for f in fields:
        for name in PRODUCTS:
            a, b = os.path.join(grid, f, name), os.path.join(ref, f, name)
            assert os.path.exists(a), a
            if name.endswith(".json"):
                assert _text(a) == _text(b), a
            else:
                _fits_equal(a, b)
        assert not os.path.exists(os.path.join(grid, f, "failed.json"))
    for k in sorted({f.split("/")[1] for f in fields}):
        _fits_equal(os.path.join(grid, "cat", k, "1", "cat.fits"),
                    os.path.join(ref, "cat", k, "1", "cat.fits"))
    if tables:
        for name in ("table.md", "table.csv", "cells.csv"):
            assert _text(os.path.join(grid, name)) == _text(os.path.join(ref, name)), name
    assert not _temps(grid), f"temporary files left: {_temps(grid)}"


@pytest.mark.slow
def test_kill_9_at_several_points_then_rerun(chain_reference, tmp_path):
    """chain-kill-9: SIGKILL to make's process group (1) when the first catalogue is
    written, (2) in the middle of a tool's write in a field (a .NAME.HOST-PID-X.tmp
    file there), (3) when the first field is finished; after each the grid is made
    again from where it stopped.  The end: the reference's products, bit for bit, and
    no temporary file (the reruns removed the killed runs' own)."""
    ref, _ = chain_reference
    grid = str(tmp_path / "grid")
    field_dirs = [os.path.join(grid, f) for f in FIELDS]

    def first_catalogue():
        return os.path.exists(os.path.join(grid, "cat", "s1", "1", "cat.fits"))

    def writing_in_a_field():
        """A temporary file of a live tool in a field: a write under way (not the
        stale one the first kill may have left)."""
        for d in field_dirs:
            try:
                names = os.listdir(d)
            except FileNotFoundError:
                continue
            for n in names:
                m = TEMP.match(n)
                # a zombie of an earlier kill is not a live writer
                if m and outputs._alive(int(m["pid"])):
                    return True
        return False

    def first_field_done():
        return any(os.path.exists(os.path.join(d, "shear.json")) for d in field_dirs)

    killed = []
    for point in (first_catalogue, writing_in_a_field, first_field_done):
        killed.append(_kill_when(_make(grid), point))
    assert killed[0] and killed[1], f"the kills missed their points: {killed}"
    assert not os.path.exists(os.path.join(grid, "table.md"))
    p = _make(grid)
    out, _ = p.communicate(timeout=900)
    assert p.returncode == 0, out[-3000:]
    _same_products(grid, ref)


@pytest.mark.slow
def test_two_makes_of_one_grid_at_once(chain_reference, tmp_path):
    """chain-concurrent: two make table of the same (one-field) grid started together:
    both finish with status 0, the field is the reference's, no temporary file, no
    failure recorded."""
    ref, _ = chain_reference
    grid = str(tmp_path / "grid")
    procs = [_make(grid, "SHEARS=1") for _ in range(2)]
    outs = [p.communicate(timeout=900)[0] for p in procs]
    for p, out in zip(procs, outs):
        assert p.returncode == 0, out[-3000:]
    _same_products(grid, ref, fields=FIELDS[:1], tables=False)
    assert os.path.exists(os.path.join(grid, "table.md"))
