"""ksb-psffit and ksb-shear command lines: outputs, provenance, API equality, errors."""

import json
import os

import fitsio
import numpy as np
import pytest

from ksb import provenance, tensors
from ksb.cli import measure as measure_cli
from ksb.cli import psffit as psffit_cli
from ksb.cli import shear as shear_cli
from ksb.fits import read_image, read_table
from ksb.measure import MeasureConfig
from ksb.psf import FitConfig, StarSelectConfig, build
from ksb.psf import file as psffile
from ksb.selection import SelectionConfig
from ksb.shear import ShearConfig, estimate
from ksb.testing import chain
from ksb.testing import galsim_shear_fields as gf


@pytest.fixture(scope="module")
def field(tmp_path_factory):
    d = tmp_path_factory.mktemp("cli")
    spec = gf.FieldSpec(n=512, npairs=60, nstars=36, psf=gf.kolmogorov(g1=0.04, g2=-0.02),
                        g1=0.03, seed=31)
    image, header, truth = gf.render(spec)
    paths = {k: str(d / f"{k}.fits") for k in ("image", "peaks", "shapes")}
    gf.write_field(paths["image"], image, header)
    fitsio.write(paths["peaks"], gf.peaks_from_truth(image, truth, spec.sky), clobber=True)
    st, _ = chain.run_tool(measure_cli.main, [paths["image"], paths["peaks"], "-o",
                                              paths["shapes"], "-q", "--box-factor", "2.9"])
    assert st == 0
    paths["dir"] = str(d)
    return paths


def _psffit(field, out, *args):
    return chain.run_tool(psffit_cli.main, [field["shapes"], field["image"], "-o", out, "-q",
                                            *args])


def test_psffit_writes_the_model(field, tmp_path):
    out = str(tmp_path / "psf.fits")
    status, stdout = _psffit(field, out)
    assert status == 0 and stdout == ""
    with fitsio.FITS(out) as f:
        names = [h.get_extname() for h in f]
    assert names[1:] == ["STARS", "QPOLY", "PSHPSM", "QPOLYRG", "PSFPIX", "PIXSTARS"]
    _model, stars, head = psffile.read(out)
    assert head["ORDER"] == 2 and head["NSTARS"] == (stars["used"] == 1).sum() >= 7
    assert head["RHSRC"] == "auto" and head["IMNAXIS1"] == 512
    for key in ("RHMIN", "RHMAX", "MAGBRI", "MAGFNT", "NCUTBORD", "NCUTDPOS", "E1COR"):
        assert key in head
    pshpsm, _ = read_table(out, ext="PSHPSM")
    np.testing.assert_array_equal(pshpsm["rg"], np.arange(1.0, 10.0))
    assert (pshpsm["nstar"] > 0).all()
    # provenance: the chain's history, and the remeasurement used ksb-measure's box
    hist = head["HISTORY"]
    assert any(h.startswith("ksb-measure argv") for h in hist)
    assert any(h.startswith("ksb-psffit argv") for h in hist)
    assert "ksb-psffit remeasure: box_factor = 2.9" in hist
    assert provenance.config_from_history(hist, "ksb-psffit")["order"] == 2


def test_psffit_cli_equals_api(field, tmp_path):
    out = str(tmp_path / "psf.fits")
    assert _psffit(field, out, "--order", "1", "--clip-nsigma", "1.5")[0] == 0
    shapes, _ = read_table(field["shapes"])
    image, _ = read_image(field["image"])
    model, stars, _locus, _info = build(shapes, image, SelectionConfig(), StarSelectConfig(),
                                      FitConfig(order=1, clip_nsigma=1.5),
                                      MeasureConfig(box_factor=2.9))
    back, stars_file, _head = psffile.read(out)
    for name in stars.dtype.names:
        np.testing.assert_array_equal(stars_file[name], stars[name], err_msg=name)
    np.testing.assert_array_equal(back.coef, model.coef)
    np.testing.assert_array_equal(back.pshpsm.mean, model.pshpsm.mean)


def test_psffit_plots(field, tmp_path):
    pytest.importorskip("matplotlib")
    out = str(tmp_path / "psf.fits")
    prefix = str(tmp_path / "diag")
    assert _psffit(field, out, "--plot", prefix)[0] == 0
    for suffix in ("_rhmag.png", "_whiskers.png", "_psfpix.png"):
        with open(prefix + suffix, "rb") as fh:
            assert fh.read(8) == b"\x89PNG\r\n\x1a\n"


def test_psffit_config_file(field, tmp_path):
    cfg = tmp_path / "k.yaml"
    cfg.write_text("psffit:\n  order: 1\n  scales: [2, 4]\nshear:\n  knn: 5\n")
    out = str(tmp_path / "psf.fits")
    assert _psffit(field, out, "-c", str(cfg))[0] == 0
    model, _, head = psffile.read(out)
    assert head["ORDER"] == 1
    np.testing.assert_array_equal(model.pshpsm.rg, [2.0, 4.0])


def _fails(capsys, main, argv, out, match):
    status = main(argv)
    err = capsys.readouterr().err
    assert status == 2, err
    assert len(err.strip().splitlines()) == 1 and match in err, err
    assert not os.path.exists(out)


def test_psffit_bad_input(field, tmp_path, capsys):
    out = str(tmp_path / "psf.fits")
    _fails(capsys, psffit_cli.main, ["nope.fits", field["image"], "-o", out], out,
           "nope.fits: no such file")
    text = tmp_path / "x.fits"
    text.write_text("not fits")
    _fails(capsys, psffit_cli.main, [str(text), field["image"], "-o", out], out,
           "not a readable FITS")
    _fails(capsys, psffit_cli.main, [field["peaks"], field["image"], "-o", out], out,
           "table has no column")
    empty = str(tmp_path / "empty.fits")
    shapes, _ = read_table(field["shapes"])
    fitsio.write(empty, shapes[:0], clobber=True)
    _fails(capsys, psffit_cli.main, [empty, field["image"], "-o", out], out,
           "table is empty")
    _fails(capsys, psffit_cli.main, [field["shapes"], field["image"], "-o", out,
                                     "--order", "6"], out, "order 6 needs")
    _fails(capsys, psffit_cli.main, [field["shapes"], field["shapes"], "-o", out], out,
           "holds no 2-D image")
    _fails(capsys, psffit_cli.main, [field["shapes"], field["image"], "-o", out,
                                     "--rh-min", "3", "--rh-max", "2"], out,
           "--rh-min: 3 must be below rh_max")


@pytest.fixture(scope="module")
def psf(field):
    out = os.path.join(field["dir"], "psf.fits")
    assert _psffit(field, out)[0] == 0
    return out


def _shear(field, psf, out, *args):
    return chain.run_tool(shear_cli.main, [field["shapes"], psf, "-o", out, "-q", *args])


def test_shear_outputs_table_header_and_one_json_line(field, psf, tmp_path):
    out = str(tmp_path / "shear.fits")
    status, stdout = _shear(field, psf, out)
    assert status == 0
    lines = stdout.splitlines()
    assert len(lines) == 1
    summary = json.loads(lines[0])
    table, head = read_table(out)
    assert summary["ngal"] == head["NGAL"] == len(table) > 50
    for key in ("G1", "G2", "G1ERR", "G2ERR", "G1S", "G2S", "G1SERR", "G2SERR"):
        assert summary[key.lower()] == pytest.approx(head[key], rel=1e-12)
    for col in ("id", "x", "y", "rg", "snr", "mag", "rh", "e1_aniso", "e2_aniso", "pg11",
                "pg12", "pg21", "pg22", "pg", "g1", "g2", "g1_scalar", "g2_scalar", "weight",
                "weight_scalar"):
        assert col in table.dtype.names
    assert set(summary["cuts"]) >= {"border", "negeig", "negflux", "dpos", "neighbour",
                                    "locus", "pg"}
    assert head["NCUTLOCU"] == summary["cuts"]["locus"]
    w = table["weight"]
    assert summary["g1"] == pytest.approx((table["g1"] * w).sum() / w.sum())
    assert any(h.startswith("ksb-psffit argv") for h in head["HISTORY"])


def test_shear_cli_equals_api(field, psf, tmp_path):
    out = str(tmp_path / "shear.fits")
    status, stdout = _shear(field, psf, out, "--knn", "10", "--seed", "3", "--nboot", "50")
    assert status == 0
    shapes, _ = read_table(field["shapes"])
    model, _, _ = psffile.read(psf)
    table, fs, counts = estimate(shapes, model, SelectionConfig(),
                                 ShearConfig(knn=10, seed=3, nboot=50))
    back, _ = read_table(out)
    for name in table.dtype.names:
        np.testing.assert_array_equal(back[name], table[name], err_msg=name)
    summary = json.loads(stdout)
    assert summary["g1err"] == fs.g_err[0] and summary["cuts"] == counts


def test_shear_seed_reproducible(field, psf, tmp_path):
    a = json.loads(_shear(field, psf, str(tmp_path / "a.fits"), "--seed", "5")[1])
    b = json.loads(_shear(field, psf, str(tmp_path / "b.fits"), "--seed", "5")[1])
    c = json.loads(_shear(field, psf, str(tmp_path / "c.fits"), "--seed", "6")[1])
    assert a == b
    assert a["g1"] == c["g1"] and a["g1err"] != c["g1err"]
    ta, _ = read_table(str(tmp_path / "a.fits"))
    tb, _ = read_table(str(tmp_path / "b.fits"))
    assert ta.dtype == tb.dtype
    for name in ta.dtype.names:  # per column: NaN equals NaN
        np.testing.assert_array_equal(ta[name], tb[name], err_msg=name)


def test_shear_no_galaxy_is_a_valid_empty_result(field, psf, tmp_path):
    out = str(tmp_path / "shear.fits")
    status, stdout = _shear(field, psf, out, "--rh-min", "1000")
    assert status == 0
    summary = json.loads(stdout)
    assert summary["ngal"] == 0 and summary["g1"] is None
    table, head = read_table(out)
    assert len(table) == 0 and head["NGAL"] == 0


def test_shear_bad_input(field, psf, tmp_path, capsys):
    out = str(tmp_path / "shear.fits")
    _fails(capsys, shear_cli.main, [field["shapes"], field["shapes"], "-o", out], out,
           "no extension 'STARS'")
    _fails(capsys, shear_cli.main, [field["peaks"], psf, "-o", out], out,
           "table has no column")
    _fails(capsys, shear_cli.main, [field["shapes"], psf, "-o", out, "--snr-axis", "cubic"],
           out, "cubic")
    _fails(capsys, shear_cli.main, [field["shapes"], psf, "-o", psf], psf + "x",
           "overwrite an input")


def test_help_documents_conventions(capsys):
    assert psffit_cli.main(["--help"]) == 0
    text = capsys.readouterr().out
    assert "q* = (P*sm)^-1 chi*" in text and "1-based" in text and "--clip-nsigma" in text
    assert shear_cli.main(["--help"]) == 0
    text = " ".join(capsys.readouterr().out.split())
    assert "robust" in text and "log10(S/N)" in text and "--seed" in text
    assert "chi^aniso = chi - P^sm q*" in text


def test_shear_q_scale_rg(field, psf, tmp_path):
    out = str(tmp_path / "s.fits")
    status, _stdout = _shear(field, psf, out, "--q-scale", "rg")
    assert status == 0
    table, _ = read_table(out)
    model, _, _ = psffile.read(psf)
    np.testing.assert_allclose(np.column_stack([table["q1"], table["q2"]]),
                               model.q_at_scale(table["x"], table["y"], table["rg"]))


def test_galaxies_without_snr_are_cut_not_fatal(field, psf):
    shapes, _ = read_table(field["shapes"])
    model, _, _ = psffile.read(psf)
    full, _, counts0 = estimate(shapes, model, SelectionConfig())
    shapes["snr"][np.isin(shapes["id"], full["id"][:5])] = np.nan
    table, fs, counts = estimate(shapes, model, SelectionConfig())
    assert counts["nosnr"] == 5 and counts0["nosnr"] == 0
    assert len(table) == len(full) - 5 and np.isfinite(fs.g).all()


def test_shear_pg_smooth_rg(field, psf, tmp_path):
    """--pg-smooth rg: the table's P^g is the rg-neighbour median of the raw
    P^g, and its g columns are (P^g)^-1 chi^aniso with that P^g."""
    raw_out, sm_out = str(tmp_path / "raw.fits"), str(tmp_path / "sm.fits")
    assert _shear(field, psf, raw_out)[0] == 0
    assert _shear(field, psf, sm_out, "--pg-smooth", "rg", "--pg-knn", "10")[0] == 0
    raw, _ = read_table(raw_out)
    sm, _ = read_table(sm_out)
    assert len(sm) == len(raw) and len(sm) > 20
    pg_raw = tensors.from_columns(raw, "pg")
    from ksb.shear import smooth_pg
    want = smooth_pg(raw["rg"], pg_raw, 10)
    np.testing.assert_allclose(sm["pg11"], want[:, 0, 0], rtol=1e-12)
    np.testing.assert_allclose(sm["pg12"], want[:, 0, 1], rtol=1e-12, atol=1e-15)
    g = np.linalg.solve(want, np.column_stack([sm["e1_aniso"], sm["e2_aniso"]])[..., None])
    np.testing.assert_allclose(sm["g1"], g[:, 0, 0], rtol=1e-9)
    assert np.std(sm["pg11"]) < np.std(raw["pg11"])
