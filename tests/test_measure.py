"""ksb.measure on images: symmetries, sky, noise, flags, edges, chunking."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from ksb import flags as F
from ksb.measure import MeasureConfig, measure
from ksb.testing.gaussians import Mixture, covariance

TENSORS = ["psm11", "psm12", "psm21", "psm22", "psh11", "psh12", "psh21", "psh22"]


def _random_object(rng, n):
    comps = rng.integers(1, 4)
    covs = [covariance(rng.uniform(1.3, 4.0), rng.uniform(1.0, 2.5), rng.uniform(0, np.pi))
            for _ in range(comps)]
    centre = n / 2 - 0.5 + rng.uniform(-0.5, 0.5, 2)
    return Mixture(rng.uniform(1e3, 5e3, comps), covs, centre)


def _one(img, x, y, rg, **kw):
    cfg = MeasureConfig(**{"sky": 0.0, "sigma_sky": 1.0, "tol": 1e-10, **kw})
    return measure(img, [x], [y], rg, cfg)[0]


@settings(max_examples=25, deadline=None)
@given(seed=st.integers(0, 2**31), noise=st.sampled_from([0.0, 3.0]))
def test_symmetries(seed, noise):
    """rot90: chi -> -chi; mirror x: e2 -> -e2; flux scale and integer shifts: no change."""
    rng = np.random.default_rng(seed)
    n = 48
    img = _random_object(rng, n).image((n, n)) + rng.normal(0, noise, (n, n))
    c = (n + 1) / 2.0  # FITS centre of the stamp
    x0, y0 = c + rng.uniform(-0.5, 0.5), c + rng.uniform(-0.5, 0.5)
    rg = rng.uniform(1.8, 3.5)
    base = _one(img, x0, y0, rg)
    if base["flags"]:
        return  # a noise-dominated draw: nothing to compare
    tol = dict(rtol=1e-8, atol=1e-10)

    # np.rot90: new[i, j] = old[j, n - 1 - i], i.e. FITS (x, y) -> (y, n + 1 - x),
    # a rotation by 90 degrees: spin-2 quantities change sign
    rot = np.rot90(img)
    xr, yr = y0, n + 1 - x0
    r = _one(rot, xr, yr, rg)
    np.testing.assert_allclose([r["e1"], r["e2"]], [-base["e1"], -base["e2"]], **tol)
    np.testing.assert_allclose([r[k] for k in TENSORS], [base[k] for k in TENSORS], **tol)
    assert r["x"] == pytest.approx(base["y"], abs=1e-8)
    assert r["y"] == pytest.approx(n + 1 - base["x"], abs=1e-8)

    # mirror in x: e1 unchanged, e2 flips; off-diagonal tensor elements flip
    m = _one(img[:, ::-1], n + 1 - x0, y0, rg)
    np.testing.assert_allclose([m["e1"], m["e2"]], [base["e1"], -base["e2"]], **tol)
    sign = {"psm12": -1, "psm21": -1, "psh12": -1, "psh21": -1}
    np.testing.assert_allclose([m[k] for k in TENSORS],
                               [sign.get(k, 1) * base[k] for k in TENSORS], **tol)

    # flux scale: shapes unchanged, snr scales
    s = _one(7.5 * img, x0, y0, rg, sigma_sky=1.0)
    np.testing.assert_allclose([s[k] for k in ["e1", "e2", *TENSORS, "x", "y", "rh"]],
                               [base[k] for k in ["e1", "e2", *TENSORS, "x", "y", "rh"]], **tol)
    assert s["snr"] == pytest.approx(7.5 * base["snr"], rel=1e-10)

    # integer shift inside a larger frame
    big = np.zeros((n + 20, n + 20))
    big[7:7 + n, 11:11 + n] = img
    t = _one(big, x0 + 11, y0 + 7, rg)
    np.testing.assert_allclose([t[k] for k in ["e1", "e2", *TENSORS]],
                               [base[k] for k in ["e1", "e2", *TENSORS]], **tol)
    assert t["x"] == pytest.approx(base["x"] + 11, abs=1e-8)


def _field(rng, n=256, nobj=25, sky=0.0, noise=5.0, grad=0.0):
    yy, xx = np.mgrid[0:n, 0:n].astype(float)
    img = np.full((n, n), sky) + grad * (xx - n / 2) + rng.normal(0, noise, (n, n))
    g = np.linspace(24, n - 25, 5)
    px, py = np.meshgrid(g, g)
    px = px.ravel() + rng.uniform(-0.5, 0.5, nobj)
    py = py.ravel() + rng.uniform(-0.5, 0.5, nobj)
    objs = []
    for x, y in zip(px, py):
        o = Mixture([rng.uniform(2e3, 2e4)], [covariance(rng.uniform(1.5, 3.0),
                    rng.uniform(1.2, 1.5), rng.uniform(0, np.pi))], [x, y])
        img += o.image((n, n))
        objs.append(o)
    return img, px + 1, py + 1, objs  # FITS positions


def test_sky_level_and_noise_are_estimated():
    """Annulus sky and median sigma on a field with sky, noise and a gradient."""
    rng = np.random.default_rng(1)
    img, x, y, _ = _field(rng, sky=1000.0, noise=5.0, grad=0.05)
    out = measure(img, x, y, 2.5, MeasureConfig())
    truth = 1000.0 + 0.05 * (x - 1 - 128)
    assert np.all(np.abs(out["sky"] - truth) < 1.5)       # per object: ~0.3 sigma
    assert abs(np.mean(out["sky"] - truth)) < 0.3
    assert out["sigsky"][0] == pytest.approx(5.0, rel=0.05)
    assert np.all(out["flags"] == 0)


def test_constant_sky_changes_nothing():
    """Adding a constant: the annulus sky follows it exactly, shapes do not move."""
    rng = np.random.default_rng(2)
    img, x, y, _ = _field(rng, sky=0.0, noise=2.0)
    a = measure(img, x, y, 2.5, MeasureConfig())
    b = measure(img + 500.0, x, y, 2.5, MeasureConfig())
    np.testing.assert_allclose(b["sky"] - a["sky"], 500.0, atol=1e-8)
    for name in ["e1", "e2", "x", "y", "psh11", "psm12", "snr", "flux", "rh"]:
        np.testing.assert_allclose(b[name], a[name], rtol=1e-7, atol=1e-8)
    # and agrees with the true (zero) sky to within the sky noise
    c = measure(img, x, y, 2.5, MeasureConfig(sky=0.0))
    assert np.median(np.abs(c["e1"] - a["e1"])) < 0.005


def test_batched_chunks_equal_one_by_one():
    """Many objects measured in one call (several chunks) equal one-by-one results."""
    rng = np.random.default_rng(3)
    img, x, y, _ = _field(rng, noise=0.0)
    cfg = MeasureConfig(sky=0.0, sigma_sky=1.0, chunk_pixels=5000, tol=1e-10)
    out = measure(img, x, y, 3.0, cfg)
    for k in range(len(x)):
        one = measure(img, x[k:k + 1], y[k:k + 1], 3.0, cfg)[0]
        for name in ["e1", "e2", "psh11", "psm22", "x", "snr", "rh", "flux"]:
            assert out[name][k] == pytest.approx(one[name], rel=1e-12, abs=1e-14)


@pytest.mark.parametrize("centroid", ["imcat", "iterate"])
def test_one_stamp_size_for_all_equals_a_stamp_per_size(centroid):
    """stamp_half (one batch, every object in the largest stamp) measures the same
    numbers as the batches per stamp size: the weight and box are each object's."""
    rng = np.random.default_rng(4)
    img, x, y, _ = _field(rng, noise=2.0)
    rg = rng.uniform(1.2, 4.0, len(x))
    cfg = MeasureConfig(sky=0.0, sigma_sky=2.0, centroid=centroid)
    a = measure(img, x, y, rg, cfg)
    b = measure(img, x, y, rg, cfg, stamp_half=20)
    assert len(np.unique(np.ceil(cfg.box_factor * rg))) > 3     # several sizes
    np.testing.assert_array_equal(a["flags"], b["flags"])
    for name in a.dtype.names:
        if a.dtype[name].kind == "f":
            np.testing.assert_allclose(b[name], a[name], rtol=1e-12, atol=1e-13, err_msg=name)


def test_centroid_noise_matches_the_prediction():
    """Centroid rms on noisy copies of a Gaussian equals its linear-noise prediction.

    For a round Gaussian of variance s^2 and weight rg, the weighted centroid
    has rms  rg / (sqrt(2) S/N (1 - s_e^2 / rg^2)),  s_e^2 = s^2 rg^2 / (s^2 + rg^2),
    with S/N of Erben et al. (2001), eq. (17); and S/N is linear in the flux.
    """
    rng = np.random.default_rng(4)
    n, sig, rg = 48, 2.0, 2.0 * 1.566
    clean = Mixture([1.0], [np.eye(2) * sig**2], [23.3, 23.6]).image((n, n))
    se2 = sig**2 * rg**2 / (sig**2 + rg**2)
    snrs = []
    for flux in [400.0, 1000.0, 4000.0]:
        imgs = clean * flux + rng.normal(0, 1.0, (300, n, n))
        mosaic = np.concatenate(list(imgs), axis=1)  # 300 copies measured in one call
        xs = 24.3 + n * np.arange(300)
        out = measure(mosaic, xs, np.full(300, 24.6), rg,
                      MeasureConfig(sky=0.0, sigma_sky=1.0, centroid="iterate"))
        snr = np.median(out["snr"])
        predicted = rg / (np.sqrt(2) * snr * (1 - se2 / rg**2))
        assert np.std(out["x"] - xs) == pytest.approx(predicted, rel=0.15)
        assert np.std(out["y"] - 24.6) == pytest.approx(predicted, rel=0.15)
        assert np.all(out["flags"] == 0)
        snrs.append(snr)
    assert snrs[1] / snrs[0] == pytest.approx(1000 / 400, rel=0.03)


def test_flags_edge_nan_saturated_negative_nonconverged():
    n = 96
    img = np.zeros((n, n))
    objs = {"edge": (3.0, 50.0), "nan": (30.0, 30.0), "sat": (70.0, 30.0),
            "neg": (30.0, 70.0), "ok": (70.0, 70.0)}
    for name, (x, y) in objs.items():
        flux = {"neg": -5e3, "sat": 2e4}.get(name, 5e3)
        img += Mixture([flux], [np.eye(2) * 4.0], [x, y]).image((n, n))
    img[31, 31] = np.nan
    xs = np.array([v[0] for v in objs.values()]) + 1
    ys = np.array([v[1] for v in objs.values()]) + 1
    sat_level = 0.5 * 2e4 / (2 * np.pi * 4.0)  # half the 'sat' object's peak
    out = measure(img, xs, ys, 2.0, MeasureConfig(sky=0.0, sigma_sky=1.0, saturate=sat_level))
    fl = dict(zip(objs, out["flags"]))
    assert fl["edge"] & F.EDGE
    assert fl["nan"] & F.MASKED and not fl["nan"] & F.EDGE
    assert fl["sat"] & F.SATURATED
    assert fl["neg"] & F.NEGFLUX
    assert fl["ok"] == 0
    assert np.isfinite(out["e1"][list(objs).index("nan")])  # NaN pixels skipped, not fatal
    # an iteration cap of 1 from a displaced start: NOCONVERGE, row kept
    nc = measure(img, [xs[4] + 1.5], [ys[4]], 2.0,
                 MeasureConfig(sky=0.0, sigma_sky=1.0, max_iter=1, centroid="iterate"))[0]
    assert nc["flags"] & F.NOCONVERGE
    # a start far from any light wanders or fails, never crashes
    w = measure(img, [48.0], [48.0], 1.0, MeasureConfig(sky=0.0, sigma_sky=1.0,
                                                        max_shift=1.0, centroid="iterate"))[0]
    assert w["flags"] != 0


def test_rows_are_never_dropped_and_bad_positions_flagged():
    img = np.random.default_rng(5).normal(0, 1, (64, 64))
    x = np.array([10.0, np.nan, -500.0, 32.0, 1e9])
    y = np.array([10.0, 5.0, 20.0, 32.0, 3.0])
    out = measure(img, x, y, np.array([2.0, 2.0, 2.0, 0.0, 2.0]), MeasureConfig())
    assert len(out) == 5
    assert list(out["id"]) == [1, 2, 3, 4, 5]
    assert np.all(out["flags"][1:] != 0)
    assert np.isnan(out["e1"][1]) and np.isnan(out["e1"][3])
    assert len(measure(img, [], [], 2.0)) == 0


def test_mask_array_marks_bad_pixels():
    img = Mixture([5e3], [np.eye(2) * 4.0], [30.0, 30.0]).image((64, 64))
    mask = np.zeros(img.shape, bool)
    mask[30, 33] = True
    out = measure(img, [31.0], [31.0], 2.0, MeasureConfig(sky=0.0, sigma_sky=1.0), mask=mask)
    assert out["flags"][0] & F.MASKED


def test_half_light_radius_and_flux_of_a_gaussian():
    """rh of a round Gaussian is sigma sqrt(2 ln 2); flux within 3 rg ~ total."""
    sig = 2.5
    obj = Mixture([1e4], [np.eye(2) * sig**2], [40.2, 39.7])
    img = obj.image((80, 80))
    out = measure(img, [41.2], [40.7], 2.0 * sig, MeasureConfig(sky=0.0, sigma_sky=1.0))[0]
    assert out["rh"] == pytest.approx(sig * np.sqrt(2 * np.log(2)), rel=0.02)
    assert out["flux"] == pytest.approx(1e4 * (1 - np.exp(-0.5 * (6.0) ** 2)), rel=1e-3)
    assert out["mag"] == pytest.approx(30.0 - 2.5 * np.log10(out["flux"]))


@pytest.mark.parametrize("dx, dy", [(0.3, -0.2), (-0.05, 0.08), (0.0, 0.0)])
def test_imcat_offset_is_the_first_moment_over_the_aperture_flux(dx, dy):
    """centroid='imcat': moments about the PEAKS position, dpos = IMCAT getshapes' |d|.

    A Gaussian of variance s^2 displaced by delta from the input position x0,
    weight exp(-r^2 / 2 rg^2) about x0: sum W I (x - x0) = sum W I * delta k with
    k = rg^2 / (s^2 + rg^2) and sum W I = F k exp(-delta^2 / 2 (s^2 + rg^2)), so
    d = delta k^2 exp(-delta^2 / 2 (s^2 + rg^2)) over the aperture flux F; the
    iterated centroid finds delta itself.
    """
    n, s2, rg, flux = 64, 4.0, 3.0, 5e4
    x0, y0 = 32.4, 31.7  # FITS
    img = Mixture([flux], [np.eye(2) * s2], [x0 - 1 + dx, y0 - 1 + dy]).image((n, n))
    out = _one(img, x0, y0, rg)
    k = rg**2 / (s2 + rg**2)
    delta = np.hypot(dx, dy)
    expected = delta * k**2 * np.exp(-0.5 * delta**2 / (s2 + rg**2))
    assert out["dpos"] == pytest.approx(expected, rel=1e-3, abs=1e-6)
    # x, y = x0 + d: d points from the PEAKS position towards the light
    scale = expected / delta if delta else 0.0
    assert (out["x"], out["y"]) == (pytest.approx(x0 + dx * scale, abs=1e-4),
                                    pytest.approx(y0 + dy * scale, abs=1e-4))
    assert np.hypot(out["x"] - x0, out["y"] - y0) == pytest.approx(out["dpos"], abs=1e-12)
    assert out["niter"] == 0
    assert out["flux"] == pytest.approx(flux, rel=1e-4)
    it = _one(img, x0, y0, rg, centroid="iterate")
    assert it["dpos"] == pytest.approx(delta, abs=1e-5)
    assert (it["x"], it["y"]) == (pytest.approx(x0 + dx, abs=1e-5),
                                  pytest.approx(y0 + dy, abs=1e-5))
