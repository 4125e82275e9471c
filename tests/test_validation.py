"""The validation page (make validation), the paper's table-4 numbers and make posdiff."""

import json
import os
import re
from pathlib import Path

import numpy as np
import pytest

from ksb import paper
from ksb.cli import validation
from ksb.detect import FindConfig, findpeaks
from ksb.experiments import posdiff
from ksb.fits import write_image, write_table
from ksb.testing.gaussians import Mixture

SHEAR_COLUMNS = ("g1", "g2", "g1_scalar", "g2_scalar", "weight", "weight_scalar")


def _field(grid, p, k, i, g_meas, n=60, ngal=400, rh=2.0, seed=0):
    """A field whose pasted weighted means are g_meas[estimator] exactly."""
    rng = np.random.default_rng(seed)
    d = os.path.join(grid, f"psf{p}", f"s{k}", i)
    c = os.path.join(grid, "cat", f"s{k}", i)
    os.makedirs(d, exist_ok=True)
    os.makedirs(c, exist_ok=True)
    t = np.zeros(n, dtype=[(name, "f8") for name in SHEAR_COLUMNS])
    w = rng.uniform(1, 3, n)
    for est, (c1, c2, cw) in {"tensor": ("g1", "g2", "weight"),
                              "scalar": ("g1_scalar", "g2_scalar", "weight_scalar")}.items():
        noise = rng.normal(0, 0.05, (n, 2))
        noise -= (noise * w[:, None]).sum(0) / w.sum()
        t[c1], t[c2] = g_meas[est][0] + noise[:, 0], g_meas[est][1] + noise[:, 1]
        t[cw] = w
    write_table(os.path.join(d, "shear.fits"), t)
    with open(os.path.join(d, "shear.json"), "w") as fh:
        fh.write(json.dumps({"nobj": 2 * ngal, "ngal": ngal}) + "\n")
    write_table(os.path.join(d, "psf.fits"), np.zeros(1, dtype=[("x", "f8")]),
                primary=[("RHLOCUS", rh, "")])
    # 100 x 100 px of 0.6"/px: 1 arcmin^2, so ngal is the density
    write_image(os.path.join(d, "image.fits"), np.zeros((100, 100)), [("PIXSCALE", 0.6, "")])
    g_true = paper.SHEARS_SKYMAKER[int(k) - 1]
    write_table(os.path.join(c, "cat.fits"), np.zeros(1, dtype=[("x", "f8")]),
                header=[("G1", g_true[0], ""), ("G2", g_true[1], "")])


def test_paper_table_4_and_its_strong_shear_median():
    assert len(paper.SKY_RELERR) == 16 and all(len(v) == 14 for v in paper.SKY_RELERR.values())
    assert paper.SKY_RELERR[5, "tensor"][:2] == (21.60, 25.20)
    assert paper.strong_median(paper.SKY_RELERR[1, "scalar"]) == pytest.approx(-15.74)
    assert paper.strong_median(paper.SKY_RELERR[1, "tensor"]) == pytest.approx(-2.15)
    assert sorted(paper.SKY_DENSITY) == list(range(1, 9))
    assert paper.SKY_RH_STAR[6] == 3.05


def test_validation_page_sets_every_cell_beside_the_papers(tmp_path, capsys):
    grid = str(tmp_path / "grid")
    # PSF_1, shears 1 and 2: the scalar 10 % low, the tensor as the paper's
    g = {k: paper.SHEARS_SKYMAKER[k - 1] for k in (1, 2)}
    rel_t = {1: (-68.73, 47.70), 2: (-13.98, -16.13)}
    for k in (1, 2):
        meas = {"scalar": tuple(0.9 * v for v in g[k]),
                "tensor": tuple(v * (1 + r / 100) for v, r in zip(g[k], rel_t[k]))}
        for i in ("1", "1r"):
            _field(grid, 1, k, i, meas, ngal=40, rh=1.99, seed=len(i) + k)
    Path(grid, ".started").write_text("0\n")
    Path(grid, "shear_psf.png").write_bytes(b"png")
    out = str(tmp_path / "docs" / "validation-table.md")
    os.makedirs(os.path.dirname(out))
    rc = validation.main([grid, "-o", out, "--psfs", "1", "--shears", "1 2", "--reals", "1 1r",
                          "--nboot", "20", "--commit", "abc1234", "-q"])
    assert rc == 0
    text = Path(out).read_text()
    assert "commit abc1234" in text and "2 images per cell" in text
    acc = next(r for r in text.splitlines() if r.startswith("| PSF_1 |")).split("|")
    assert acc[2].strip() == "40.0 (40)" and acc[3].strip() == "yes"
    assert acc[4].strip() == "1.99 (1.95)" and acc[5].strip() == "yes"
    # strong shears = shear 2 only: scalar -10 vs the paper's median of (-26.20, -20.56)
    assert acc[6].strip() == "-10.0 (-23.4)" and acc[7].strip() == "**no**"
    assert acc[8].strip() == "-15.1 (-15.1)" and acc[9].strip() == "yes"
    rows = {r.split("|")[1].strip(): r for r in text.splitlines() if r.startswith("| PSF_1 ")}
    cells = re.findall(r"(-?\d+\.\d) \+- (\d+\.\d)", rows["PSF_1 tensor"])
    assert [c[0] for c in cells] == ["-68.7", "47.7", "-14.0", "-16.1"]
    assert all(float(e) > 0 for _, e in cells)
    assert "| paper | -52.9 | 7.4 | -26.2 | -20.6 |" in text
    assert os.path.exists(tmp_path / "docs" / "validation" / "shear_psf.png")
    assert "(validation/shear_psf.png)" in text
    assert validation.main([str(tmp_path / "nothing"), "-o", out, "-q"]) == 2


def test_posdiff_variants_on_a_small_field():
    """IMCAT's d is shorter than the iterated centroid's shift, at every magnitude."""
    rng = np.random.default_rng(3)
    n = 160
    img = rng.normal(0, 5.0, (n, n))
    xy = rng.uniform(20, n - 20, (12, 2))
    for k, (x, y) in enumerate(xy):
        img += Mixture([rng.uniform(2e3, 2e4)], [np.eye(2) * rng.uniform(2, 6)], [x, y]) \
            .image((n, n))
    peaks = findpeaks(img, FindConfig(sky=0.0))
    mag, dpos = posdiff.field_dpos(img.astype(np.float32), peaks, FindConfig(sky=0.0))
    assert set(dpos) == {v[0] for v in posdiff.VARIANTS}
    ok = peaks["flags"] == 0
    assert all(len(v) == ok.sum() for v in dpos.values()) and len(mag) == ok.sum()
    good = np.isfinite(dpos["imcat-d"]) & np.isfinite(dpos["iterate"]) & (dpos["iterate"] > 0)
    assert good.sum() >= 8
    assert np.all(dpos["imcat-d"][good] < dpos["iterate"][good])
    t = posdiff.PosDiff(["f"], mag, dpos)
    rows = posdiff.summary(t)
    assert len(rows) == len(posdiff.VARIANTS) * (len(posdiff.MAG_EDGES) + 2)
