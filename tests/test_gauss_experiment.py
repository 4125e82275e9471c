"""The Gaussian experiment (ksb.experiments.gauss, make gauss): checks that can fail.

Exact Gaussian facts first (the rg formula, the sheared + smoothed shape
matrix against an independent shear, rendered moments), then the pieces
the paper's numbers rest on: stamps are isolated, the stars' anisotropy
correction removes their ellipticity, the P*sh/P*sm table interpolates,
noise-free round galaxies give back a small shear to 1 %, the centroid
noise follows linear theory; finally the script writes its outputs.
"""

import numpy as np
import pytest

from ksb import tensors
from ksb.cli import gauss as gauss_cli
from ksb.experiments import gauss as G
from ksb.measure import measure
from ksb.sim.shear import shape_matrix, shear_ellipse
from ksb.sim.stuff import RE_TO_H, StuffConfig
from ksb.testing.gaussians import Mixture, covariance
from ksb.testing.gaussians import shear_matrix as unit_shear


def test_rg_formula_reduces_to_1107_a_for_round_objects():
    a = np.array([1.0, 2.3, 7.5])
    assert np.allclose(G.weight_scale(a * a, 0 * a, a * a), 1.107 * a, rtol=1e-14)


def test_rg_formula_is_the_papers_for_ellipses():
    rng = np.random.default_rng(3)
    a = rng.uniform(1, 5, 50)
    b = a * rng.uniform(0.2, 1, 50)
    pa = rng.uniform(-90, 90, 50)
    q = shape_matrix(a, b / a, pa)
    paper = 1.107 * np.sqrt(2) * a * b / np.sqrt(a * a + b * b)
    assert np.allclose(G.weight_scale(*q), paper, rtol=1e-12)


def test_observed_shape_is_exact_shear_then_psf():
    rng = np.random.default_rng(4)
    n = 40
    a = rng.uniform(0.5, 6, n)
    b = a * rng.uniform(0.1, 1, n)
    pa = rng.uniform(-180, 180, n)
    gal = G.Galaxies(a, b, pa, np.ones(n), np.zeros(n), np.zeros(n), np.zeros(n))
    psf = (4.0, 0.3, 3.2)
    g = (0.21, -0.13)
    got = G.observed_shape(gal, g, psf)
    # independently: the ellipse sheared by ksb.sim.shear, and S Q S^T with the test
    # suite's own unit-determinant shear matrix
    a1, q1, pa1 = shear_ellipse(a, b / a, pa, *g)
    via_ellipse = shape_matrix(a1, q1, pa1)
    s = unit_shear(*g)
    for i in range(n):
        qm = covariance(a[i], b[i], np.radians(pa[i]))  # R diag(a^2, b^2) R^T
        ref = s @ qm @ s.T + np.array([[psf[0], psf[1]], [psf[1], psf[2]]])
        assert np.allclose([got[0][i], got[1][i], got[2][i]], [ref[0, 0], ref[0, 1], ref[1, 1]],
                           rtol=1e-12)
        assert np.allclose([got[0][i], got[1][i], got[2][i]],
                           [via_ellipse[0][i] + psf[0], via_ellipse[1][i] + psf[1],
                            via_ellipse[2][i] + psf[2]], rtol=1e-10, atol=1e-12)


def test_render_is_the_point_sampled_gaussian_with_its_flux_and_moments():
    q = shape_matrix(np.array([4.0, 3.0]), np.array([0.5, 0.8]), np.array([30.0, -70.0]))
    flux = np.array([1000.0, 250.0])
    dx, dy = np.array([0.3, -0.45]), np.array([-0.2, 0.1])
    st = G.render(*q, flux, dx, dy, 20)
    # Mixture.image evaluates N(x; C) with C = Q / 2 at pixel centres
    for i in range(2):
        cov = np.array([[q[0][i], q[1][i]], [q[1][i], q[2][i]]]) / 2
        ref = Mixture([flux[i]], [cov], (20 + dx[i], 20 + dy[i])).image((41, 41))
        assert np.allclose(st[i], ref, rtol=1e-12, atol=1e-15)
        yy, xx = np.mgrid[-20:21, -20:21].astype(float)
        f = st[i].sum()
        assert f == pytest.approx(flux[i], rel=1e-9)
        mx, my = (st[i] * xx).sum() / f, (st[i] * yy).sum() / f
        assert (mx, my) == pytest.approx((dx[i], dy[i]), abs=1e-9)
        cxy = (st[i] * (xx - mx) * (yy - my)).sum() / f
        assert cxy == pytest.approx(cov[0, 1], rel=1e-6)
    # pixel-integrated (oversampled) keeps the flux and adds the pixel's 1/12 variance
    st4 = G.render(*q, flux, dx, dy, 20, oversample=4)
    assert st4[0].sum() == pytest.approx(flux[0], rel=1e-9)
    xx = np.arange(-20, 21)[None, :] - dx[0]
    var = (st4[0] * xx**2).sum() / flux[0]
    assert var == pytest.approx(q[0][0] / 2 + (1 - 1 / 16) / 12, rel=1e-6)


def test_mosaic_stamps_are_isolated_and_measured_in_place():
    cfg = G.GaussConfig(n=1)
    rng = np.random.default_rng(5)
    n = 30
    a = rng.uniform(1.0, 4.0, n)
    q = shape_matrix(a, rng.uniform(0.3, 1, n), rng.uniform(-90, 90, n))
    q = tuple(v + p for v, p in zip(q, G.psf_shape(cfg, False)))
    flux = rng.uniform(1e3, 1e4, n)
    dx, dy = rng.uniform(-0.5, 0.5, (2, n))
    rg = G.weight_scale(*q)
    m = G.measure_gaussians(q, flux, dx, dy, rg, cfg)
    # each object alone on a big empty image gives the same numbers
    for i in (0, 7, 29):
        big = np.zeros((121, 121))
        one = G.render(q[0][i:i + 1], q[1][i:i + 1], q[2][i:i + 1], flux[i:i + 1],
                       dx[i:i + 1], dy[i:i + 1], 60)[0]
        big += one
        t = measure(big, [61.0], [61.0], [rg[i]], cfg.measure_config())
        for col in ("e1", "e2", "psh11", "psh12", "psm22", "snr", "flux"):
            assert m.clean[col][i] == pytest.approx(t[col][0], rel=1e-10, abs=1e-13)
        assert m.dclean[i] == pytest.approx([t["x"][0] - 61.0 - dx[i], t["y"][0] - 61.0 - dy[i]],
                                            abs=1e-9)
    img, x0, y0 = G.mosaic(np.arange(3 * 25, dtype=float).reshape(3, 5, 5))
    assert img[y0, x0].tolist() == [12.0, 37.0, 62.0]


def test_anisotropy_correction_removes_the_stars_ellipticity():
    cfg = G.GaussConfig(n=1)
    psf = G.psf_shape(cfg, True)
    stars = G.star_model(psf, 2.0, 4.0, cfg)
    # a* along x: chi*_2 and q*_2 vanish, chi*_1 is the 10 % anisotropy (weighted)
    assert 0.06 < stars.chi[0] < 0.11
    assert abs(stars.chi[1]) < 1e-12 and abs(stars.q[1]) < 1e-10
    # stars at other sub-pixel positions, corrected with the mean q*
    rng = np.random.default_rng(6)
    ox, oy = rng.uniform(-0.5, 0.5, (2, 25))
    t, _ = G.measure_stars(psf, [stars.rg_star], cfg, offsets=(ox, oy))
    e = np.column_stack([t["e1"], t["e2"]])
    psm = tensors.from_columns(t, "psm")
    corrected = e - np.einsum("nab,b->na", psm, stars.q)
    assert np.abs(corrected).max() < 0.01 * stars.chi[0]
    # the other sign would double it: the test can tell
    assert np.hypot(*(e + np.einsum("nab,b->na", psm, stars.q)).T).min() > 1.5 * stars.chi[0]
    # isotropic PSF: nothing to correct
    iso = G.star_model(G.psf_shape(cfg, False), 2.0, 4.0, cfg)
    assert np.abs(iso.chi).max() < 1e-12 and np.abs(iso.q).max() < 1e-10


def test_star_table_interpolates_to_any_rg_and_matches_closed_forms():
    cfg = G.GaussConfig(n=1)
    psf = G.psf_shape(cfg, True)
    stars = G.star_model(psf, 2.2, 9.0, cfg)
    rg = np.array([2.31, 3.77, 5.05, 8.6])
    direct = []
    for r in rg:
        t, _k = G.measure_stars(psf, [r], cfg)
        tr = (t["psh11"] + t["psh22"]) / (t["psm11"] + t["psm22"])
        direct.append(tr.mean())
    assert np.allclose(stars.ratio_at(rg), direct, rtol=1e-5)
    # continuous closed forms (infinite box): the elliptical star's (P*sm)^-1 P*sh ...
    cov = np.diag([psf[0], psf[2]]) / 2
    for r in rg:
        w = Mixture([1.0], [cov], (0, 0)).weighted(r)
        ref = np.linalg.solve(w["psm"], w["psh"])
        assert np.allclose(stars.tensor_at([r])[0], ref, rtol=2e-4, atol=1e-6)
    # ... and a round Gaussian star's tr P*sh / tr P*sm = 2 a*^2 at every scale
    iso = G.star_model(G.psf_shape(cfg, False), 2.2, 9.0, cfg)
    assert np.allclose(iso.ratio, 2 * cfg.psf_a**2, rtol=1e-4)


def _round_galaxies(n, rng, cfg):
    a = np.exp(rng.normal(np.log(0.2 / cfg.pixscale), 0.5, n))
    return G.Galaxies(a, a.copy(), np.zeros(n), np.full(n, 5e4), np.zeros(n),
                      *rng.uniform(-0.5, 0.5, (2, n)))


def test_noise_free_round_gaussians_recover_a_small_shear_to_1_percent():
    cfg = G.GaussConfig(n=1, nboot=20)
    rng = np.random.default_rng(7)
    gal = _round_galaxies(400, rng, cfg)
    psf = G.psf_shape(cfg, False)
    g = (0.02, -0.015)
    shape = G.observed_shape(gal, g, psf)
    rg = G.weight_scale(*shape)
    stars = G.star_model(psf, rg.min(), rg.max(), cfg)
    m = G.measure_gaussians(shape, gal.flux, gal.dx, gal.dy, rg, cfg)
    est = G.estimate(m.clean, stars, gal.mag)
    assert est.ok.all()
    w, w_s = G.galaxy_weights(est, np.arange(len(gal)), "rg-snr", cfg.knn)
    mean, _ = G.field_mean(est.g, w, cfg.nboot, rng)
    # (the brief asks for 1 %; we see ~1e-4, so hold it to 0.2 %)
    assert np.abs(mean / g - 1).max() < 0.002, mean
    # the scalar estimate, which ignores P^g's anisotropy, is also close for round objects,
    # but the shear's own anisotropy of P^g is what the tensor corrects
    mean_s, _ = G.field_mean(est.g_s, w_s, cfg.nboot, rng)
    assert np.abs(mean_s / g - 1).max() < 0.002, mean_s


def test_centroid_noise_follows_linear_theory():
    cfg = G.GaussConfig(n=1)
    n = 1500
    rng = np.random.default_rng(8)
    a = np.full(n, 1.5)
    gal = G.Galaxies(a, 0.7 * a, np.full(n, 25.0), np.full(n, 3000.0), np.zeros(n),
                     *rng.uniform(-0.5, 0.5, (2, n)))
    shape = G.observed_shape(gal, (0.0, 0.0), G.psf_shape(cfg, False))
    rg = G.weight_scale(*shape)
    m = G.measure_gaussians(shape, gal.flux, gal.dx, gal.dy, rg, cfg,
                            noise_rng=np.random.default_rng(9))
    snr = np.median(m.noisy["snr"])
    assert 15 < snr < 60
    rms = np.sqrt((m.dnoisy ** 2).mean(axis=0))
    exp = G.centroid_noise(shape, gal.flux, rg, cfg.sigma_sky)[0]
    assert rms == pytest.approx(exp, rel=0.08)
    # noise-free: the iteration converges on the true centre
    assert np.abs(m.dclean).max() < 1e-3


def test_stuff_catalogue_has_the_size_asked_and_disks_get_half_light_axes():
    cfg = StuffConfig(nx=256, ny=256)
    cat = G.stuff_catalogue(cfg, 1500, np.random.default_rng(1), (15.0, 28.0))
    assert len(cat) == 1500
    assert (cat["mag"] > 15).all() and (cat["mag"] < 28).all()
    a, b, _pa = G.gaussian_scales(cat, 0.2)
    disk = cat["bt"] == 0
    assert disk.sum() > 100
    assert np.allclose(a[disk], RE_TO_H * cat["disk_h0"][disk] / 0.2, rtol=1e-9)
    assert np.allclose(b[disk] / a[disk], cat["disk_q0"][disk], rtol=1e-9)
    bulge = cat["bt"] == 1
    assert np.allclose(a[bulge], cat["bulge_re0"][bulge] / 0.2, rtol=1e-9)
    # composites lie between their components
    mix = (cat["bt"] > 0.05) & (cat["bt"] < 0.95)
    lo = np.minimum(RE_TO_H * cat["disk_h0"][mix] * np.sqrt(cat["disk_q0"][mix]),
                    cat["bulge_re0"][mix] * np.sqrt(cat["bulge_q0"][mix])) / 0.2
    hi = np.maximum(RE_TO_H * cat["disk_h0"][mix], cat["bulge_re0"][mix]) / 0.2
    assert (np.sqrt(a[mix] * b[mix]) >= lo * (1 - 1e-9)).all() and (a[mix] <= hi + 1e-9).all()


def test_config_is_checked():
    with pytest.raises(ValueError):
        G.GaussConfig(star_correction="median")
    with pytest.raises(ValueError):
        G.GaussConfig(shears=((0.8, 0.7),))


def test_make_gauss_script_writes_its_outputs(tmp_path, capsys):
    out = tmp_path / "gauss"
    rc = gauss_cli.main(["--n", "400", "--nboot", "10", "--outdir", str(out), "-q"])
    assert rc == 0
    for name in ("truevalues", "measuredvalues", "noisevalues", "weightbestfig",
                 "rganisofig", "fits", "centroid"):
        assert (out / f"{name}.csv").stat().st_size > 0
        assert (out / f"{name}.md").read_text().startswith(f"# {name}")
    from astropy.io import ascii
    tv = ascii.read(str(out / "truevalues.csv"), format="csv", comment="#")
    assert len(tv) == 2 * 7 * 2  # PSFs x shears x estimators
    assert set(tv["estimator"]) == {"tensor", "scalar"}
    assert np.all(np.isfinite(tv["g1"])) and np.all(tv["n"] == 400)
    # noise-free tensor within 25 % of the input even for 400 galaxies at g >= 0.1
    big = tv[(tv["psf"] == "iso") & (tv["estimator"] == "tensor") & (tv["g1_true"] >= 0.1)]
    assert np.all(np.abs(big["g1"] / big["g1_true"] - 1) < 0.25)
    mv = ascii.read(str(out / "measuredvalues.csv"), format="csv", comment="#")
    assert {"all", "snr>2", "snr<2"} <= set(mv["sample"])
    text = (out / "summary.md").read_text()
    assert "paper" in text and "ksb gauss_experiment" in text
    pytest.importorskip("matplotlib")
    for name in ("truevalues", "measuredvalues", "noisevalues", "weightbestfig", "rganisofig"):
        assert (out / f"{name}.png").read_bytes()[:4] == b"\x89PNG"
    assert capsys.readouterr().out == ""  # stdout stays clean


def test_make_gauss_script_bad_config_is_one_line(tmp_path, capsys):
    rc = gauss_cli.main(["--n", "10", "--outdir", str(tmp_path / "x"), "--stuff-config",
                                str(tmp_path / "missing.yaml")])
    assert rc == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("gauss_experiment: error:")
    assert not (tmp_path / "x").exists()


def test_same_seed_same_numbers():
    cfg = G.GaussConfig(n=1, nboot=10)
    rng = np.random.default_rng(11)
    n = 200
    a = np.exp(rng.normal(0.0, 0.5, n))
    gal = G.Galaxies(a, a * rng.uniform(0.3, 1, n), rng.uniform(-90, 90, n),
                     10 ** rng.uniform(2, 4, n), np.zeros(n), *rng.uniform(-0.5, 0.5, (2, n)))
    psf = G.psf_shape(cfg, True)
    stars = G.star_model(psf, 2.0, 12.0, cfg)
    one = G.shear_run(gal, (0.1, 0.05), psf, stars, cfg, (0, 3))
    two = G.shear_run(gal, (0.1, 0.05), psf, stars, cfg, (0, 3))
    for k in (0, 1):
        assert np.array_equal(one[k].g, two[k].g, equal_nan=True)
        assert np.array_equal(one[k].snr, two[k].snr, equal_nan=True)
    other = G.shear_run(gal, (0.1, 0.05), psf, stars, cfg, (0, 4))  # another noise draw
    assert not np.array_equal(one[1].snr, other[1].snr)
    assert np.array_equal(one[0].g, other[0].g)  # the noise-free part does not change
