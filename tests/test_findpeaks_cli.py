"""ksb-findpeaks on the command line: files, errors, provenance, regions."""

import numpy as np
import pytest

from ksb import flags as F
from ksb.cli.findpeaks import main
from ksb.cli.measure import main as measure_main
from ksb.detect import FindConfig, findpeaks
from ksb.fits import read_table, write_image
from ksb.testing.galsim_fields import gaussian_grid, random_field


@pytest.fixture(scope="module")
def image(tmp_path_factory):
    img, _truth = random_field(n=256, n_gal=60, n_star=10, seed=21, mag_range=(18.0, 24.0),
                              star_mag_range=(17.0, 21.0))
    path = tmp_path_factory.mktemp("fp") / "field.fits"
    write_image(str(path), img.astype(np.float32), header=[("SATURATE", 6.0e4, "ADU"),
                                                           ("GAIN", 2.0, "e-/ADU")])
    return path, img.astype(np.float32).astype(float)


def test_cli_output_equals_the_api(image, tmp_path):
    path, img = image
    out = tmp_path / "peaks.fits"
    assert main([str(path), "-o", str(out), "-q"]) == 0
    table, header = read_table(str(out))
    api = findpeaks(img, FindConfig(saturate=6.0e4))
    assert table.dtype.names == api.dtype.names
    assert len(table) == len(api) > 20
    for name in api.dtype.names:
        assert np.array_equal(table[name], api[name]), name
    assert header["SATURATE"] == 6.0e4
    assert header["NLEVELS"] == 19
    # sky noise 13 plus the confusion of faint galaxies in 16 mesh cells
    assert header["SIGSKY"] == pytest.approx(13.0, rel=0.08)
    assert header["PIXCONV"].strip() == "FITS"
    assert header["TUNIT2"].strip() == "pix"
    hist = " ".join(header["HISTORY"])
    assert "ksb-findpeaks" in hist and "nu_min = 4.0" in hist and str(path) in hist


def test_options_config_and_regions(image, tmp_path):
    path, _ = image
    cfg = tmp_path / "chain.yaml"
    cfg.write_text("findpeaks:\n  nu_min: 10\n  rf_max: 10\nmeasure:\n  box_factor: 4\n")
    out, reg = tmp_path / "p.fits", tmp_path / "p.reg"
    assert main([str(path), "-o", str(out), "-c", str(cfg), "--regions", str(reg), "-q"]) == 0
    t, h = read_table(str(out))
    assert (t["nu"] >= 10).all() and h["NLEVELS"] == 15
    assert main([str(path), "-o", str(out), "-c", str(cfg), "--nu-min", "20", "-q"]) == 0
    t20, _ = read_table(str(out))
    assert (t20["nu"] >= 20).all() and len(t20) < len(t)  # command line beats the file
    lines = reg.read_text().splitlines()
    assert lines[0].startswith("# Region file format: DS9")
    assert lines[2] == "image"
    circles = [ln for ln in lines if ln.startswith("circle(")]
    assert len(circles) == len(t)
    first = circles[0]
    x, y, r = (float(v) for v in first[7:first.index(")")].split(","))
    assert (x, y, r) == pytest.approx((t["x"][0], t["y"][0], t["rg"][0]), abs=1e-3)
    assert f"text={{{t['id'][0]}}}" in first


def test_empty_image_gives_an_empty_table(tmp_path):
    path = tmp_path / "flat.fits"
    write_image(str(path), np.full((64, 64), 500.0))
    out = tmp_path / "p.fits"
    assert main([str(path), "-o", str(out), "-q"]) == 0
    t, _ = read_table(str(out))
    assert len(t) == 0 and "rg" in t.dtype.names


@pytest.mark.parametrize("case", ["nan", "missing", "cube", "mask", "zero_sigma", "rf",
                                  "regions_dir", "bad_choice", "config_key"])
def test_bad_input_one_line_exit_2_no_output(case, tmp_path, capsys):
    img = tmp_path / "img.fits"
    write_image(str(img), np.random.default_rng(0).normal(100, 5, (40, 40)))
    out = tmp_path / "out.fits"
    args = [str(img), "-o", str(out)]
    if case == "nan":
        write_image(str(img), np.full((40, 40), np.nan))
    elif case == "missing":
        args[0] = str(tmp_path / "nope.fits")
    elif case == "cube":
        import fitsio
        fitsio.write(str(img), np.zeros((3, 4, 5), np.float32), clobber=True)
    elif case == "mask":
        write_image(str(tmp_path / "m.fits"), np.zeros((40, 41)))
        args += ["--mask", str(tmp_path / "m.fits")]
    elif case == "zero_sigma":
        args += ["--sigma-sky", "0"]
    elif case == "rf":
        args += ["--rf-min", "5", "--rf-max", "4"]
    elif case == "regions_dir":
        args += ["--regions", str(tmp_path / "no" / "where.reg")]
    elif case == "bad_choice":
        args += ["--noise", "pink"]
    elif case == "config_key":
        (tmp_path / "c.yaml").write_text("findpeaks:\n  nu_mni: 3\n")
        args += ["-c", str(tmp_path / "c.yaml")]
    assert main(args) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("ksb-findpeaks: error: ")
    assert not out.exists()


def test_help_documents_the_conventions(capsys):
    assert main(["--help"]) == 0
    text = " ".join(capsys.readouterr().out.split())
    for needle in ("1.107 a", "1-based", "1.2032 rf", "0.66 rf", "--rg-scale", "--newton",
                   "--nu-min", "default: 4.0",
                   "DET_SATURATED", "--regions", "sigma_d"):
        assert needle in text, needle


def test_flags_in_table(tmp_path):
    img, _ = gaussian_grid(128, 2.0, 5000.0, 32, seed=1, sky=100.0, noise=3.0)
    img[60:70, 60:70] = np.nan
    path = tmp_path / "holes.fits"
    write_image(str(path), img)
    out = tmp_path / "p.fits"
    assert main([str(path), "-o", str(out), "-q"]) == 0
    t, h = read_table(str(out))
    assert h["NBADPIX"] == 100
    assert (t["flags"] & F.DET_MASKED).any()


def test_peaks_feed_ksb_measure(tmp_path):
    """The chain: bright isolated stars from ksb-findpeaks, measured by
    ksb-measure with the rg column; the weighted centroid agrees with the
    peak-finder position to < 0.1 px (the paper's dpos cut, step 3)."""
    img, pos = gaussian_grid(256, 1.45, 2e4, 40, seed=2, sky=200.0, noise=10.0,
                             method="auto")
    path = tmp_path / "stars.fits"
    write_image(str(path), img)
    peaks, shapes = tmp_path / "peaks.fits", tmp_path / "shapes.fits"
    assert main([str(path), "-o", str(peaks), "-q", "--nu-min", "10"]) == 0
    assert measure_main([str(path), str(peaks), "-o", str(shapes), "-q"]) == 0
    s, _ = read_table(str(shapes))
    p, _ = read_table(str(peaks))
    assert len(s) == len(p) == len(pos)
    assert np.allclose(s["rg"], p["rg"])
    assert np.all(s["dpos"] < 0.1)
    assert np.abs(s["e1"]).max() < 0.05 and np.abs(s["e2"]).max() < 0.05
