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
from ksb.experiments.skytable import build
from ksb.fits import write_image, write_table
from ksb.paper import SHEARS_SKYMAKER


def make_field(grid, p, k, i, g_true, g_meas, n=50, seed=0):
    """One field dir and its catalogue: weighted mean of the estimates = g_meas.

    With g_meas = {"metacal": (g1, g2)} the field is the calibrated estimate's
    (shear_metacal.fits, .json); else the paper's tensor and scalar (shear.*).
    """
    rng = np.random.default_rng(seed)
    d = os.path.join(grid, f"psf{p}", f"s{k}", i)
    c = os.path.join(grid, "cat", f"s{k}", i)
    os.makedirs(d, exist_ok=True)
    os.makedirs(c, exist_ok=True)
    calibrated = "metacal" in g_meas
    columns = {"metacal": ("g1", "g2", "weight")} if calibrated else \
        {"tensor": ("g1", "g2", "weight"), "scalar": ("g1_scalar", "g2_scalar", "weight_scalar")}
    t = np.zeros(n, dtype=[(name, "f8") for cols in columns.values() for name in cols])
    w = rng.uniform(1, 3, n)
    for est, (c1, c2, cw) in columns.items():
        noise = rng.normal(0, 0.2, (n, 2))
        noise -= (noise * w[:, None]).sum(0) / w.sum()  # weighted mean exactly zero
        t[c1], t[c2] = g_meas[est][0] + noise[:, 0], g_meas[est][1] + noise[:, 1]
        t[cw] = w
    base = "shear_metacal" if calibrated else "shear"
    write_table(os.path.join(d, f"{base}.fits"), t)
    with open(os.path.join(d, f"{base}.json"), "w") as fh:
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


def calibrated_grid(path, offsets):
    """Shears 2 and 3 of PSF_1, image I measured high by offsets[I] (relative) in both."""
    g = str(path)
    for k, gt in ((2, (0.03, 0.05)), (3, (0.25, 0.2))):
        for i, d in offsets.items():
            make_field(g, 1, k, i, gt, {"metacal": (gt[0] * (1 + d), gt[1] * (1 + d))},
                       n=400, seed=k)  # the same weights in every image: equal sums
    return g


def test_the_calibrated_median_resamples_images_not_galaxies(tmp_path):
    """All the cells share their galaxies, so their shape noise is common:
    image 1 high by 2 % and image 2 low by 2 % in every cell give a median of
    0, and a median that is +2, 0 or -2 % as the images are drawn (1, 1),
    (1, 2) or (2, 2): an error of 2 / sqrt(2) %.  A bootstrap of the galaxies
    per cell would not see it; here it would be their scatter (0.2 per galaxy)."""
    g = calibrated_grid(tmp_path / "grid", {"1": 0.02, "2": -0.02})
    t = build(g, ["1"], ["2", "3"], ["1", "2"], nboot=2000, seed=3, tag="metacal")
    med, err = t.medians["1"]
    assert abs(med) < 1e-9
    assert err == pytest.approx(2 / np.sqrt(2), rel=0.05)
    out = os.path.join(g, "table_metacal.md")
    assert skytable.main([g, "-o", out, "--tag", "metacal", "--psfs", "1", "--shears", "2 3",
                          "--reals", "1 2", "--nboot", "10", "-q"]) == 0
    assert "both components, per cent: PSF_1 +0.00 +- 1." in Path(out).read_text()


def test_a_ring_twin_is_drawn_with_its_image(tmp_path):
    """Twins that cancel (+2 and -2 %, +1 and -1 %): every draw of the pairs gives
    a median of 0; drawn one by one they would scatter."""
    g = calibrated_grid(tmp_path / "grid", {"1": 0.02, "1r": -0.02, "2": 0.01, "2r": -0.01})
    t = build(g, ["1"], ["2", "3"], ["1", "2", "1r", "2r"], nboot=200, tag="metacal")
    assert t.medians["1"][1] < 1e-9
    assert abs(t.medians["1"][0]) < 1e-9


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
