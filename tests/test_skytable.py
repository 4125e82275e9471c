"""make table's skytable and make demo's report on a small hand-made grid.

The grid's fields carry per-galaxy shears built so that the pasted weighted
mean is known exactly, and its catalogues the true shear in their header
(as ksb-stuff writes it), so the relative errors of the table are known in
advance.  Then the ways a grid can be wrong, each a one-line error.
"""

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from ksb.cli import report, skytable
from ksb.fits import write_image, write_table
from ksb.paper import SHEARS_SKYMAKER

SHEAR_COLUMNS = ("g1", "g2", "g1_scalar", "g2_scalar", "weight", "weight_scalar")


def make_field(grid, p, k, i, g_true, g_meas, n=50, seed=0):
    """One field dir and its catalogue: weighted mean of the estimates = g_meas."""
    rng = np.random.default_rng(seed)
    d = os.path.join(grid, f"psf{p}", f"s{k}", i)
    c = os.path.join(grid, "cat", f"s{k}", i)
    os.makedirs(d, exist_ok=True)
    os.makedirs(c, exist_ok=True)
    t = np.zeros(n, dtype=[(name, "f8") for name in SHEAR_COLUMNS])
    w = rng.uniform(1, 3, n)
    for est, (c1, c2, cw) in {"tensor": ("g1", "g2", "weight"),
                              "scalar": ("g1_scalar", "g2_scalar", "weight_scalar")}.items():
        noise = rng.normal(0, 0.2, (n, 2))
        noise -= (noise * w[:, None]).sum(0) / w.sum()  # weighted mean exactly zero
        t[c1], t[c2] = g_meas[est][0] + noise[:, 0], g_meas[est][1] + noise[:, 1]
        t[cw] = w
    write_table(os.path.join(d, "shear.fits"), t)
    with open(os.path.join(d, "shear.json"), "w") as fh:
        fh.write(json.dumps({"nobj": 2 * n, "ngal": n, "g1": 0.0, "g2": 0.0, "g1err": 0.0,
                             "g2err": 0.0, "g1s": 0.0, "g2s": 0.0, "g1serr": 0.0,
                             "g2serr": 0.0}) + "\n")
    write_table(os.path.join(d, "psf.fits"), np.zeros(1, dtype=[("x", "f8")]),
                primary=[("RHLOCUS", 2.0, "")])
    write_image(os.path.join(d, "image.fits"), np.zeros((60, 60)), [("PIXSCALE", 0.2, "")])
    write_table(os.path.join(c, "cat.fits"), np.zeros(1, dtype=[("x", "f8")]),
                header=[("G1", g_true[0], ""), ("G2", g_true[1], "")])


MEAS = {"tensor": (0.0330, 0.0450), "scalar": (0.0270, 0.0550)}


@pytest.fixture
def grid(tmp_path):
    g = str(tmp_path / "grid")
    for i in ("1", "2"):
        make_field(g, 1, 2, i, (0.03, 0.05), MEAS, seed=int(i))
    return g


def test_table_reads_the_true_shear_from_the_catalogues(grid, capsys):
    out = os.path.join(grid, "table.md")
    rc = skytable.main([grid, "-o", out, "--psfs", "1", "--shears", "2", "--reals", "1 2",
                        "--nboot", "10", "-q"])
    assert rc == 0
    text = Path(out).read_text()
    rows = {r.split("|")[1].strip(): [v.strip() for v in r.split("|")[2:-1]]
            for r in text.splitlines() if r.startswith("| PSF_")}
    # (0.033 - 0.03) / 0.03 = +10 %, (0.045 - 0.05) / 0.05 = -10 %
    assert rows["PSF_1 tensor"][:2] == ["10.00", "-10.00"]
    assert rows["PSF_1 scalar"][:2] == ["-10.00", "10.00"]
    assert "g1 0.03 | g2 0.05" in text
    cells = Path(grid, "cells.csv").read_text().splitlines()
    assert cells[1].startswith("1,2,0.03,0.05,scalar,0.027000,0.055000,")
    assert os.path.exists(os.path.join(grid, "table.csv"))
    assert capsys.readouterr().out.startswith("|  | g1 0.03")  # the table on stdout


def test_a_field_without_galaxies_pastes_as_nothing(grid, tmp_path):
    """A third image whose cuts kept no galaxy (a SHEAR table of zero rows, which
    fitsio cannot read: exit 1 before) adds nothing to its cell's shears."""
    ref = os.path.join(grid, "ref.md")
    args = ["--psfs", "1", "--shears", "2", "--nboot", "10", "-q"]
    assert skytable.main([grid, "-o", ref, "--reals", "1 2", *args]) == 0
    with np.errstate(invalid="ignore"):      # the mean of no galaxies
        make_field(grid, 1, 2, "3", (0.03, 0.05), MEAS, n=0)
    out = os.path.join(grid, "table.md")
    assert skytable.main([grid, "-o", out, "--reals", "1 2 3", *args]) == 0
    def shears(path):    # the relative errors (the density counts the third image)
        return [r.split("|")[1:4] for r in Path(path).read_text().splitlines()
                if r.startswith("| PSF_")]
    assert shears(out) == shears(ref) and len(shears(out)) == 2


def test_table_errors_are_one_line(grid, capsys):
    out = os.path.join(grid, "table.md")
    args = ["--psfs", "1", "--shears", "2", "--nboot", "10"]
    # a realisation that is not in the grid
    assert skytable.main([grid, "-o", out, *args, "--reals", "1 3"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("skytable: error: ") and "cat.fits" in err[0]
    # two realisations of one shear with different catalogue shears
    make_field(grid, 1, 2, "2", (0.03, 0.06), MEAS)
    assert skytable.main([grid, "-o", out, *args, "--reals", "1 2"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "differs" in err[0]
    # a field without its shear table
    make_field(grid, 1, 2, "2", (0.03, 0.05), MEAS)
    os.remove(os.path.join(grid, "psf1", "s2", "2", "shear.fits"))
    assert skytable.main([grid, "-o", out, *args, "--reals", "1 2"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].endswith("shear.fits: no such file (is the grid complete? "
                                             "make grid)")
    assert not os.path.exists(out)


def test_report_reads_the_catalogue_shear(grid, capsys):
    field = os.path.join(grid, "psf1", "s2", "1")
    cat = os.path.join(grid, "cat", "s2", "1", "cat.fits")
    assert report.main([field, cat]) == 0
    text = capsys.readouterr().out
    assert "input       g = (+0.0300, +0.0500)" in text
    assert "relative error (-100.0 %, -100.0 %)" in text  # shear.json says g = 0
    assert report.main([field, os.path.join(field, "shear.fits")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "no G1/G2 header cards" in err[0]


def test_paper_shear_for_the_makefile():
    for k, g in enumerate(SHEARS_SKYMAKER, start=1):
        out = subprocess.run([sys.executable, "-m", "ksb.paper", "shear", str(k)],
                             capture_output=True, text=True, check=True).stdout
        assert tuple(float(v) for v in out.split()) == g
    bad = subprocess.run([sys.executable, "-m", "ksb.paper", "shear", "8"], capture_output=True,
                         text=True)
    assert bad.returncode == 2 and bad.stderr.count("\n") == 1
