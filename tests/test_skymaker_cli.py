"""ksb-skymaker on the command line: inputs, outputs, headers, errors."""

import os

import fitsio
import numpy as np
import pytest

from ksb.cli.skymaker import main
from ksb.fits import read_image, read_table, write_table

FAST = ["--nx", "120", "--ny", "100", "--aureole-radius", "20", "--psf-optics-size", "128",
        "--stars-density", "0", "-q"]

LIST = """# a SkyMaker list: stars, galaxies (200) and a Sersic bulge (210)
100   30.25  40.75  18.5
200   60.00  50.00  20.0  0.3  0.5  0.8  30.0  0.6  0.5  -20.0  0.45
210   90.50  70.25  21.0  0.5  2.0  0.4  0.7  10.0  0.5  0.3  40.0
200   20.00  80.00  22.0  0.0  0.1  1.0  0.0  0.4  0.6  75.0
"""


def catalogue_table():
    """The LIST above as a ksb-stuff-like FITS catalogue (stars as code 100)."""
    rows = [(1, 100, 30.25, 40.75, 18.5, 0, 4, 1, 1, 0, 1, 1, 0),
            (2, 200, 60.0, 50.0, 20.0, 0.3, 4.0, 0.5, 0.8, 30.0, 0.6, 0.5, -20.0),
            (3, 210, 90.5, 70.25, 21.0, 0.5, 2.0, 0.4, 0.7, 10.0, 0.5, 0.3, 40.0),
            (4, 200, 20.0, 80.0, 22.0, 0.0, 4.0, 0.1, 1.0, 0.0, 0.4, 0.6, 75.0)]
    names = ["id", "code", "x", "y", "mag", "bt", "bulge_n", "bulge_re", "bulge_q", "bulge_pa",
             "disk_h", "disk_q", "disk_pa"]
    dt = [(n, "i8" if n in ("id", "code") else "f8") for n in names]
    return np.array(rows, dtype=dt)


@pytest.fixture
def listfile(tmp_path):
    p = tmp_path / "objects.list"
    p.write_text(LIST)
    return str(p)


def run(args):
    return main([str(a) for a in args])


def test_list_and_fits_catalogue_give_the_same_image(tmp_path, listfile):
    fits_cat = str(tmp_path / "cat.fits")
    write_table(fits_cat, catalogue_table())
    a, b = str(tmp_path / "a.fits"), str(tmp_path / "b.fits")
    truth = str(tmp_path / "truth.fits")
    assert run([listfile, "-o", a, "--seed", 3, "--truth", truth, *FAST]) == 0
    assert run([fits_cat, "-o", b, "--seed", 3, *FAST]) == 0
    ia, ha = read_image(a)
    ib, _ = read_image(b)
    assert ia.shape == (100, 120)
    np.testing.assert_array_equal(ia, ib)
    t, _ = read_table(truth)
    assert list(t.dtype.names) == ["id", "x", "y", "mag", "flux", "is_star", "ra", "dec"]
    np.testing.assert_array_equal(t["id"], [1, 2, 3, 4])
    np.testing.assert_array_equal(t["is_star"], [True, False, False, False])
    np.testing.assert_allclose(t["x"], [30.25, 60.0, 90.5, 20.0])
    np.testing.assert_allclose(t["y"], [40.75, 50.0, 70.25, 80.0])
    np.testing.assert_allclose(t["flux"], 10 ** (0.4 * (32.6 - t["mag"])))
    with fitsio.FITS(truth) as f:
        assert f[1].read_header()["TUNIT2"].strip() == "pix"
    for key in ("GAIN", "SATURATE", "MAGZP", "PIXSCALE", "SEEING", "D80DEF", "NARMS",
                "DRIFT", "SKYLEVEL", "SIGSKY", "PSFFWHM"):
        assert key in ha, key
    assert ha["GAIN"] == 36.0 and ha["MAGZP"] == 32.6 and ha["PIXSCALE"] == 0.206
    assert 0.7 < ha["PSFFWHM"] < 0.85      # 0.7" seeing + telescope + pixel
    assert any("ksb-skymaker" in h for h in ha["HISTORY"])
    with fitsio.FITS(a) as f:
        assert f[0].read_header()["BITPIX"] == -32


def test_the_list_is_read_as_skymaker_reads_it(tmp_path, listfile):
    """Noise-free: each object's light sits where the list puts it, with the
    list's flux; the Sersic index of code 210 changes the bulge."""
    out = str(tmp_path / "nf.fits")
    args = [listfile, "-o", out, "--noise", "none", "--no-add-sky", "--saturate", "0", *FAST,
            "--aureole-radius", "0"]
    assert run(args) == 0
    img, _ = read_image(out)
    yy, xx = np.mgrid[:100, :120] + 1.0
    # (the bulge's de Vaucouleurs wings hold ~1 % beyond 25 px)
    for line, (x, y, mag, tol) in ((1, (30.25, 40.75, 18.5, 0.01)),
                                   (2, (60.0, 50.0, 20.0, 0.02))):
        alone = tmp_path / f"alone{line}.list"
        alone.write_text(LIST.splitlines()[line] + "\n")
        assert run([alone, "-o", tmp_path / f"alone{line}.fits", *args[3:]]) == 0
        im, _ = read_image(str(tmp_path / f"alone{line}.fits"))
        near = np.hypot(xx - x, yy - y) < 25
        f = im[near].sum()
        assert f == pytest.approx(10 ** (0.4 * (32.6 - mag)), rel=tol)
        assert (im[near] * xx[near]).sum() / f == pytest.approx(x, abs=0.05)
        assert (im[near] * yy[near]).sum() / f == pytest.approx(y, abs=0.05)
    n4 = str(tmp_path / "n4.fits")
    path4 = str(tmp_path / "n4.list")
    with open(path4, "w") as fh:
        fh.write(LIST.replace("210   90.50  70.25  21.0  0.5  2.0", "210   90.50  70.25  21.0  0.5  4.0"))
    assert run([path4, "-o", n4, *args[3:]]) == 0
    img4, _ = read_image(n4)
    near3 = np.hypot(xx - 90.5, yy - 70.25) < 10
    assert np.abs(img4 - img)[near3].max() > 0.01 * img[near3].max()   # n reached the bulge
    far3 = np.hypot(xx - 90.5, yy - 70.25) > 50
    np.testing.assert_allclose(img4[far3], img[far3], atol=0.02)      # (sigma_sky is 12)


def test_psf_out(tmp_path, listfile):
    out, psf = str(tmp_path / "i.fits"), str(tmp_path / "psf.fits")
    assert run([listfile, "-o", out, "--psf-out", psf, *FAST]) == 0
    p, h = read_image(psf)
    assert p.shape == (49, 49)
    assert p.sum() == pytest.approx(1.0, abs=1e-6)
    yy, xx = np.mgrid[:49, :49]
    assert (p * xx).sum() == pytest.approx(24, abs=0.01)
    assert (p * yy).sum() == pytest.approx(24, abs=0.01)
    assert np.unravel_index(np.argmax(p), p.shape) == (24, 24)
    assert h["PSFCEN"] == 25 and h["SEEING"] == 0.7


def test_config_file_and_command_line(tmp_path, listfile):
    here = os.path.dirname(os.path.abspath(__file__))
    cfg = os.path.join(here, "..", "configs", "psf", "psf5.yaml")
    out = str(tmp_path / "p5.fits")
    assert run([listfile, "-c", cfg, "-o", out, "--psf-jitter", "0.1", *FAST]) == 0
    _, h = read_image(out)
    assert h["D80AST0"] == pytest.approx(0.62354) and h["DRIFT"] == 0.3
    assert h["JITTER"] == 0.1                   # the command line beats the file


@pytest.mark.parametrize("text,problem", [
    ("300 1 2 20 5\n", "300"),
    ("200 1 2 x\n", "not a list of numbers"),
    ("200 10 10 20 1.5\n", "bt"),
    ("200 10 10 20 0.5 -1.0\n", "bulge_re"),
    ("210 10 10 20 0.5 0.2 0.3\n", "bulge_n"),
    ("200 10 10 20 0.0 0.1 1.0 0.0 0.4 1.5\n", "disk_q"),
])
def test_bad_list(tmp_path, capsys, text, problem):
    p = tmp_path / "bad.list"
    p.write_text(text)
    out = tmp_path / "o.fits"
    assert run([p, "-o", out, *FAST]) == 2
    err = capsys.readouterr().err
    assert err.startswith("ksb-skymaker: error:") and problem in err and str(p) in err
    assert len(err.strip().splitlines()) == 1
    assert not out.exists()


def test_bad_inputs(tmp_path, capsys, listfile):
    out = tmp_path / "o.fits"
    assert run([tmp_path / "missing.fits", "-o", out, *FAST]) == 2
    cat = tmp_path / "nocol.fits"
    t = catalogue_table()[["x", "y", "mag", "bt"]]
    write_table(str(cat), np.ascontiguousarray(t))
    assert run([cat, "-o", out, *FAST]) == 2
    assert "bulge_re" in capsys.readouterr().err
    assert run([listfile, "-o", out, "--truth", out, *FAST]) == 2
    assert run([listfile, "-o", out, "--psf-defocus", "0.1,0.2", *FAST]) == 2
    assert run([listfile, "-o", tmp_path / "nodir" / "o.fits", *FAST]) == 2
    assert not out.exists()
    assert run([listfile, "-o", out, "--truth", tmp_path / "nodir" / "t.fits", *FAST]) == 2
    assert not out.exists()            # no image either when the truth cannot be written
    capsys.readouterr()
    assert run(["--help"]) == 0
    assert "arcsec" in capsys.readouterr().out
