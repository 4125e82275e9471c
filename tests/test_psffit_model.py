"""ksb.psf.model, ksb.psf.fit and ksb.psf.file: q*, the clipped fit, P*sh/P*sm, the file."""

import galsim
import numpy as np
import pytest

from ksb import fits as kfits
from ksb import provenance, tensors
from ksb.errors import InputError
from ksb.measure import MeasureConfig, measure
from ksb.psf import file as psffile
from ksb.psf.fit import fit_q, pshpsm_table, remeasure
from ksb.psf.model import (
    Normalisation,
    PSFModel,
    PshPsmTable,
    anisotropy_correction,
    design_matrix,
    poly_terms,
    q_star,
)
from ksb.selection import SelectionConfig


def _field(order=2, seed=0):
    """A known q*(u, v) polynomial of each component and random star positions."""
    rng = np.random.default_rng(seed)
    terms = poly_terms(order)
    coef = rng.normal(0, 0.3, (len(terms), 2))
    u, v = rng.uniform(-1, 1, (2, 80))
    return terms, coef, u, v, design_matrix(u, v, terms) @ coef


def test_poly_terms_and_design():
    assert poly_terms(2) == [(0, 0), (1, 0), (0, 1), (2, 0), (1, 1), (0, 2)]
    assert len(poly_terms(3)) == 10
    a = design_matrix(np.array([2.0]), np.array([3.0]), poly_terms(2))
    np.testing.assert_allclose(a[0], [1, 2, 3, 4, 6, 9])


def test_fit_recovers_known_field_exactly():
    _terms, coef, u, v, q = _field()
    fit = fit_q(u, v, q, order=2, clip_nsigma=0)
    np.testing.assert_allclose(fit.coef, coef, atol=1e-12)
    assert fit.used.all() and not fit.clipped.any()


def test_exact_fit_with_clipping_rejects_nobody():
    _terms, _coef, u, v, q = _field(seed=11)
    fit = fit_q(u, v, q, order=2, clip_nsigma=1.0)
    assert fit.used.all()


def test_fit_with_noise_recovers_field_within_errors():
    terms, coef, u, v, q = _field(seed=1)
    rng = np.random.default_rng(2)
    sig = 0.01
    fit = fit_q(u, v, q + rng.normal(0, sig, q.shape), order=2, clip_nsigma=0)
    # sigma_q = sqrt(chi^2_min / (N - 1)) estimates the scatter
    np.testing.assert_allclose(fit.sigma, sig, rtol=0.25)
    # the model is right to ~ sigma sqrt(nterm / N) across the field
    uu, vv = np.meshgrid(np.linspace(-1, 1, 9), np.linspace(-1, 1, 9))
    a = design_matrix(uu.ravel(), vv.ravel(), terms)
    assert np.abs(a @ fit.coef - a @ coef).max() < 4 * sig * np.sqrt(6 / 80)


def test_sigma_q_is_the_papers_formula():
    terms, _coef, u, v, q = _field(seed=3)
    rng = np.random.default_rng(4)
    qn = q + rng.normal(0, 0.02, q.shape)
    fit = fit_q(u, v, qn, order=2, clip_nsigma=0)
    res = qn - design_matrix(u, v, terms) @ fit.coef
    np.testing.assert_allclose(fit.sigma, np.sqrt((res**2).sum(0) / (len(u) - 1)))


def test_clipping_removes_planted_outliers():
    _terms, coef, u, v, q = _field(seed=5)
    rng = np.random.default_rng(6)
    qn = q + rng.normal(0, 0.01, q.shape)
    bad = np.array([3, 17, 40, 41, 66])
    qn[bad, 0] += 0.5      # outliers in one component only
    qn[bad[:2], 1] -= 0.4
    plain = fit_q(u, v, qn, order=2, clip_nsigma=0)
    fit = fit_q(u, v, qn, order=2, clip_nsigma=1.0, clip_iter=1)
    assert fit.clipped[bad].all()          # every outlier is rejected
    assert not fit.used[bad].any()
    # the paper's 1-sigma rule also removes some good stars, but keeps most
    assert fit.used.sum() > 0.5 * len(u)
    err_plain = np.abs(plain.coef - coef).max()
    err_clip = np.abs(fit.coef - coef).max()
    assert err_clip < 0.2 * err_plain
    assert err_clip < 0.02


def test_clipping_rejects_on_either_component():
    _terms, _coef, u, v, q = _field(seed=7)
    qn = q.copy()
    qn[10, 1] += 1.0  # only q2 is off
    fit = fit_q(u, v, qn, order=2, clip_nsigma=3.0)
    assert fit.clipped[10]
    assert fit.used.sum() == len(u) - 1


def test_too_few_stars_is_an_input_error():
    _terms, _coef, u, v, q = _field()
    with pytest.raises(InputError, match="order 2 needs at least 6"):
        fit_q(u[:5], v[:5], q[:5], order=2, source="s.fits")
    fit_q(u[:3], v[:3], q[:3], order=1, clip_nsigma=0)  # as many stars as terms
    with pytest.raises(InputError, match="order 1 needs at least 3"):
        fit_q(u[:2], v[:2], q[:2], order=1)
    q_nan = q.copy()
    q_nan[5:] = np.nan  # NaN stars do not count
    with pytest.raises(InputError, match="5 stars"):
        fit_q(u, v, q_nan, order=2)


def test_q_star_inverts_the_smear_response():
    rng = np.random.default_rng(9)
    psm = rng.normal(0.1, 0.02, (20, 2, 2))
    q = rng.normal(0, 0.5, (20, 2))
    chi = np.einsum("nab,nb->na", psm, q)   # a star: chi* = P*sm q*
    np.testing.assert_allclose(q_star(chi, psm), q, rtol=1e-10)
    np.testing.assert_allclose(anisotropy_correction(chi, psm, q), 0.0, atol=1e-12)


def _stamp(obj, n=64):
    return obj.drawImage(nx=n, ny=n, scale=1.0, method="no_pixel").array.astype(float)


@pytest.mark.parametrize("g", [(0.04, -0.03), (-0.06, 0.0), (0.0, 0.05)])
def test_sign_of_the_anisotropy_correction(g):
    """A round galaxy smeared by an anisotropic PSF comes out round after
    chi - P^sm q* with q* = (P*sm)^-1 chi* (the paper's printed
    chi + P^sm q* would double the anisotropy).  Star and galaxy are
    measured with the same weight scale, where KSB's first-order
    correction is nearly exact for Gaussians."""
    psf = galsim.Gaussian(sigma=1.6).shear(g1=g[0], g2=g[1])
    star = _stamp(psf)
    gal = _stamp(galsim.Convolve(galsim.Gaussian(sigma=2.0), psf))
    cfg = MeasureConfig(sky=0.0, sigma_sky=1.0, centroid="iterate")  # 33 is not the centre
    for rg in (2.5, 3.5):
        ms = measure(star, [33.0], [33.0], rg, cfg)
        mg = measure(gal, [33.0], [33.0], rg, cfg)
        q = q_star(np.column_stack([ms["e1"], ms["e2"]]), tensors.from_columns(ms, "psm"))
        e_gal = np.column_stack([mg["e1"], mg["e2"]])
        psm_gal = tensors.from_columns(mg, "psm")
        e_aniso = anisotropy_correction(e_gal, psm_gal, q)
        assert np.abs(e_gal).max() > 0.01
        assert np.abs(e_aniso).max() < 0.01 * np.abs(e_gal).max()


def test_pshpsm_table_statistics():
    ratio = np.array([[1.0, 2.0, 3.0, 100.0], [2.0, 2.0, np.nan, 2.0]])
    good = np.array([[True, True, True, False], [True, False, True, True]])
    t = pshpsm_table([1.0, 2.0], ratio, good)
    np.testing.assert_allclose(t.mean, [2.0, 2.0])
    np.testing.assert_allclose(t.sigma, [1.0, 0.0])
    np.testing.assert_allclose(t.err, [1.0 / np.sqrt(3), 0.0])
    np.testing.assert_array_equal(t.nstar, [3, 2])


def _model(shape=(300, 400)):
    terms = poly_terms(2)
    coef = np.arange(12, dtype=float).reshape(6, 2) / 10
    table = PshPsmTable(rg=np.arange(1.0, 10.0), mean=np.arange(1.0, 10.0) ** 2,
                        sigma=np.full(9, 0.1), err=np.full(9, 0.01),
                        nstar=np.array([5, 5, 5, 5, 0, 5, 5, 5, 5], dtype=np.int32))
    return PSFModel(order=2, terms=terms, coef=coef, norm=Normalisation.for_image(shape),
                    pshpsm=table, image_shape=shape, sigma_q=np.array([0.1, 0.2]),
                    meta={"rh_max": 2.2, "mag_sat": np.nan, "nstars": 20})


def test_normalisation_maps_the_image_onto_the_unit_square():
    norm = Normalisation.for_image((300, 400))
    u, v = norm(np.array([0.5, 400.5]), np.array([0.5, 300.5]))
    np.testing.assert_allclose(u, [-1, 1])
    np.testing.assert_allclose(v, [-1, 1])


def test_model_evaluation_and_interpolation():
    m = _model()
    x, y = np.array([200.5, 10.0]), np.array([150.5, 290.0])
    u, v = m.norm(x, y)
    np.testing.assert_allclose(m.q(x, y), design_matrix(u, v, m.terms) @ m.coef)
    # linear between tabulated scales; scale 5 has no stars and is skipped
    np.testing.assert_allclose(m.pshpsm_at([2.5, 4.5, 0.3, 12.0]),
                               [0.5 * (4 + 9), 16 + 0.25 * (36 - 16), 1.0, 81.0])
    np.testing.assert_array_equal(m.rg_outside([0.3, 1.0, 9.0, 9.5]),
                                  [True, False, False, True])


def test_q_at_scale_interpolates_the_per_scale_polynomials():
    m = _model()
    m.q_scales = np.array([2.0, 4.0, 6.0])
    m.q_coef = np.stack([m.coef * f for f in (1.0, 2.0, np.nan)])  # scale 6 unusable
    x, y = np.array([50.0, 50.0, 50.0, 50.0]), np.array([20.0, 20.0, 20.0, 20.0])
    q1 = m.q(x[:1], y[:1])[0]
    got = m.q_at_scale(x, y, np.array([2.0, 3.0, 1.0, 7.0]))
    np.testing.assert_allclose(got, [q1, 1.5 * q1, q1, 2 * q1])
    with pytest.raises(ValueError):
        _model().q_at_scale(x, y, np.ones(4))


def test_psf_model_file_round_trip(tmp_path):
    m = _model()
    m.q_scales = np.array([2.0, 4.0])
    m.q_coef = np.stack([m.coef, -m.coef])
    stars = np.zeros(3, dtype=[("id", "i8"), ("x", "f8"), ("y", "f8"), ("used", "i2")])
    path = str(tmp_path / "psf.fits")
    psffile.write(path, m, stars)  # KSBTOOL = ksb-psffit: the mark read() wants
    back, st, head = psffile.read(path)
    assert head["ORDER"] == 2 and head["NSTARS"] == 20
    assert back.image_shape == m.image_shape and back.terms == m.terms
    xy = np.random.default_rng(0).uniform(1, 300, (2, 10))
    np.testing.assert_allclose(back.q(*xy), m.q(*xy))
    np.testing.assert_allclose(back.pshpsm_at([1.5, 7.2]), m.pshpsm_at([1.5, 7.2]))
    assert back.meta["rh_max"] == 2.2 and np.isnan(back.meta["mag_sat"])
    np.testing.assert_allclose(back.sigma_q, [0.1, 0.2])
    assert len(st) == 3
    np.testing.assert_array_equal(back.q_scales, [2.0, 4.0])
    np.testing.assert_allclose(back.q_at_scale(*xy, np.full(10, 3.0)), 0.0, atol=1e-12)


def test_reading_something_else_is_an_input_error(tmp_path):
    path = str(tmp_path / "t.fits")
    kfits.write_table(path, np.zeros(2, dtype=[("x", "f8")]))
    with pytest.raises(InputError, match="STARS"):
        psffile.read(path)


def test_config_from_history_survives_fits(tmp_path):
    """The HISTORY that ksb-measure writes reads back (wrapped lines too)."""
    cfg = {"box_factor": 2.5, "sky": None, "sigma_sky": 3.25,
           "mask": "/a/long/path/" + "m" * 100 + ".fits", "scales": [1.0, 2.0],
           "regions": "/data/a dir with spaces/that breaks a wrapped line/at a space.reg"}
    cards = provenance.cards("ksb-measure", ["ksb-measure", "a", "b"], {"IMAGE": "a"}, cfg,
                             previous=["ksb-measure config: box_factor = 9.0"])
    path = str(tmp_path / "h.fits")
    kfits.write_table(path, np.zeros(1, dtype=[("x", "f8")]), header=cards)
    _, head = kfits.read_table(path)
    back = provenance.config_from_history(head["HISTORY"], "ksb-measure")
    assert back == cfg
    assert provenance.config_from_history(head["HISTORY"], "ksb-psffit") == {}


def test_remeasure_is_one_call_over_all_scales():
    n = 96
    img = np.zeros((n, n))
    psf = galsim.Gaussian(sigma=1.5)
    img += psf.withFlux(1e4).drawImage(nx=n, ny=n, scale=1.0).array
    scales = (1.0, 2.0, 3.0)
    ratio, good, shapes = remeasure(img, [48.5, 48.5], [48.5, 48.5], scales,
                                    MeasureConfig(sky=0.0, sigma_sky=1.0),
                                    SelectionConfig(max_dpos=None))
    assert ratio.shape == (3, 2) and good.all()
    np.testing.assert_array_equal(shapes["rg"], np.repeat(scales, 2))
    for k, rg in enumerate(scales):
        one = measure(img, [48.5], [48.5], rg, MeasureConfig(sky=0.0, sigma_sky=1.0))
        np.testing.assert_allclose(ratio[k, 0], (one["psh11"] + one["psh22"])
                                   / (one["psm11"] + one["psm22"]), rtol=1e-12)


def test_linear_interpolation_of_the_trace_ratio_is_accurate_at_galaxy_scales():
    """<tr P*sh / tr P*sm> at rg between the integer scales, linearly
    interpolated, agrees with a direct measurement to 0.5 % for rg >= 2
    (galaxies are larger than the stars, rg ~ 2.5 px here)."""
    n = 96
    psf = galsim.Kolmogorov(fwhm=3.5).shear(g1=0.05)
    img = psf.withFlux(1e5).drawImage(nx=n, ny=n, scale=1.0).array.astype(float)
    cfg = MeasureConfig(sky=0.0, sigma_sky=1.0)
    grid = np.arange(1.0, 10.0)
    ratio, good, _ = remeasure(img, [48.7], [48.3], grid, cfg, SelectionConfig(max_dpos=None))
    m = PSFModel(order=0, terms=[(0, 0)], coef=np.zeros((1, 2)),
                 norm=Normalisation.for_image(img.shape),
                 pshpsm=pshpsm_table(grid, ratio, good), image_shape=img.shape)
    fine = np.arange(2.0, 9.0, 0.25)
    direct = remeasure(img, [48.7], [48.3], fine, cfg, SelectionConfig(max_dpos=None))[0][:, 0]
    np.testing.assert_allclose(m.pshpsm_at(fine), direct, rtol=5e-3)
