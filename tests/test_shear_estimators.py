"""ksb.shear: P^g, the tensor and scalar estimators, kNN weights, means, bootstrap."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from ksb.shear import (
    ShearConfig,
    bootstrap_error,
    bootstrap_means,
    field_shear,
    knn_weights,
    pre_seeing_polarisability,
    scalar_estimate,
    scalar_pg,
    tensor_estimate,
    weight_space,
    weighted_mean,
)


def _random_tensors(n, seed):
    rng = np.random.default_rng(seed)
    psh = np.eye(2) * 1.6 + rng.normal(0, 0.1, (n, 2, 2))
    psm = np.eye(2) * 0.12 + rng.normal(0, 0.01, (n, 2, 2))
    ratio = rng.uniform(8, 12, n)
    return rng, psh, psm, ratio


def test_pre_seeing_polarisability():
    _rng, psh, psm, ratio = _random_tensors(30, 0)
    pg = pre_seeing_polarisability(psh, psm, ratio)
    for k in range(30):
        np.testing.assert_allclose(pg[k], psh[k] - psm[k] * ratio[k])
    np.testing.assert_allclose(scalar_pg(pg), 0.5 * np.trace(pg, axis1=1, axis2=2))


def test_tensor_estimate_inverts_the_response():
    rng, psh, psm, ratio = _random_tensors(30, 1)
    pg = pre_seeing_polarisability(psh, psm, ratio)
    g = rng.normal(0, 0.05, (30, 2))
    e_aniso = np.einsum("nab,nb->na", pg, g)   # chi^aniso = P^g g (chi0 = 0)
    np.testing.assert_allclose(tensor_estimate(pg, e_aniso), g, rtol=1e-10, atol=1e-14)
    # the scalar estimate divides by tr(P^g)/2: exact for a multiple of the identity
    iso = np.eye(2)[None] * np.array([0.5, 0.7])[:, None, None]
    np.testing.assert_allclose(scalar_estimate(iso, np.ones((2, 2))),
                               tensor_estimate(iso, np.ones((2, 2))))


def test_knn_weights_by_definition():
    rng = np.random.default_rng(2)
    pts = rng.normal(size=(200, 2))
    g = rng.normal(0, 0.3, (200, 2))
    k = 20
    w = knn_weights(pts, g, k)
    d = np.hypot(*(pts[:, None, :] - pts[None, :, :]).transpose(2, 0, 1))
    nearest = np.argsort(d, axis=1)[:, :k]      # the galaxy itself first
    expect = 1.0 / (g[nearest] ** 2).sum(axis=2).mean(axis=1)
    np.testing.assert_allclose(w, expect)
    # k = 1: each galaxy is its own nearest neighbour
    np.testing.assert_allclose(knn_weights(pts, g, 1), 1.0 / (g**2).sum(axis=1))
    # fewer galaxies than k: all of them
    np.testing.assert_allclose(knn_weights(pts[:5], g[:5], 20),
                               1.0 / (g[:5] ** 2).sum(axis=1).mean())


def test_noisier_regions_get_lower_weights():
    rng = np.random.default_rng(3)
    rg = rng.uniform(2, 6, 2000)
    snr = 10 ** rng.uniform(0.5, 2.5, 2000)
    sigma = 0.3 + 2.0 / snr                     # noise falls with S/N
    g = rng.normal(0, 1, (2000, 2)) * sigma[:, None]
    w = knn_weights(weight_space(rg, snr), g, 20)
    expect = 1.0 / (2 * sigma**2)
    # the weights follow 1 / sigma_g^2 to within the noise of 20 neighbours
    assert np.corrcoef(np.log(w), np.log(expect))[0, 1] > 0.8
    assert np.median(w / expect) == pytest.approx(1.0, rel=0.15)


@settings(max_examples=20, deadline=None)
@given(a=st.floats(0.1, 10), b=st.floats(0.1, 10))
def test_weight_space_is_scale_free(a, b):
    """Axes are divided by their robust spread and S/N enters as a log, so
    rescaling rg (rebinning) or S/N (another noise convention) changes no
    weight (the paper's caveat about arbitrary parameter spaces)."""
    rng = np.random.default_rng(4)
    rg = rng.uniform(2, 6, 300)
    snr = 10 ** rng.uniform(0.5, 2.5, 300)
    g = rng.normal(0, 0.3, (300, 2))
    w0 = knn_weights(weight_space(rg, snr), g, 20)
    w1 = knn_weights(weight_space(a * rg, b * snr), g, 20)
    np.testing.assert_allclose(w1, w0, rtol=1e-9)


def test_linear_snr_axis_and_bad_axis():
    p = weight_space(np.array([1.0, 2.0, 3.0]), np.array([10.0, 20.0, 30.0]), "linear")
    assert p.shape == (3, 2)
    with pytest.raises(ValueError):
        weight_space(np.ones(3), np.ones(3), "cubic")
    with pytest.raises(ValueError):
        weight_space(np.ones(3), np.ones(3), "linear", "minmax")


def test_the_papers_weight_space_is_rg_and_snr_as_they_are():
    """knn_scale 'none' (the default): the paper's distance on rg (pix) and S/N.

    Rescaling rg then changes the neighbours, as the paper notes for
    rebinned data; the spread-scaled space does not (test above).
    """
    rg = np.array([1.5, 2.0, 3.5])
    snr = np.array([8.0, 20.0, 150.0])
    np.testing.assert_array_equal(weight_space(rg, snr, "linear", "none"),
                                  np.column_stack([rg, snr]))
    np.testing.assert_allclose(weight_space(rg, snr, "log", "none")[:, 1], np.log10(snr))
    cfg = ShearConfig()
    assert (cfg.knn_scale, cfg.snr_axis, cfg.pg_min, cfg.pg_smooth) == \
        ("none", "linear", None, "none")
    rng = np.random.default_rng(4)
    rg = rng.uniform(2, 6, 300)
    snr = rng.uniform(3, 30, 300)
    g = rng.normal(0, 0.3, (300, 2))
    w0 = knn_weights(weight_space(rg, snr, "linear", "none"), g, 20)
    w1 = knn_weights(weight_space(5 * rg, snr, "linear", "none"), g, 20)
    assert not np.allclose(w0, w1)


def test_weighted_mean_is_eq_weightmean():
    g = np.array([[0.1, 0.0], [0.3, -0.2], [0.0, 0.4]])
    w = np.array([1.0, 2.0, 3.0])
    np.testing.assert_allclose(weighted_mean(g, w), [(0.1 + 0.6) / 6, (-0.4 + 1.2) / 6])


def test_bootstrap_equals_a_plain_loop_with_the_same_draws():
    rng = np.random.default_rng(5)
    g = rng.normal(0, 0.3, (50, 2))
    w = rng.uniform(0.5, 2, 50)
    ws = rng.uniform(0.5, 2, 50)
    means = bootstrap_means([(g, w), (g * 2, ws)], nboot=30,
                            rng=np.random.default_rng(7), chunk_entries=200)
    draws = np.random.default_rng(7)
    # chunks of 200 // 50 = 4 resamplings draw the same stream as this
    idx = np.concatenate([draws.integers(0, 50, size=(min(4, 30 - b), 50))
                          for b in range(0, 30, 4)])
    for b in range(30):
        i = idx[b]
        np.testing.assert_allclose(means[0][b], (g[i] * w[i, None]).sum(0) / w[i].sum())
        np.testing.assert_allclose(means[1][b], (2 * g[i] * ws[i, None]).sum(0) / ws[i].sum())


def test_bootstrap_error_of_a_mean():
    rng = np.random.default_rng(6)
    n = 400
    g = rng.normal(0, 0.3, (n, 2))
    means = bootstrap_means([(g, np.ones(n))], nboot=400, rng=np.random.default_rng(1))[0]
    err = bootstrap_error(means)
    np.testing.assert_allclose(err, 0.3 / np.sqrt(n), rtol=0.15)
    # the paper's definition: sqrt of the mean squared deviation of the resampled means
    np.testing.assert_allclose(err, means.std(axis=0, ddof=0))


def test_field_shear_is_seeded():
    rng = np.random.default_rng(8)
    rg, snr = rng.uniform(2, 6, 300), 10 ** rng.uniform(0.5, 2, 300)
    g = rng.normal(0.02, 0.3, (300, 2))
    a = field_shear(rg, snr, g, g * 1.1)
    b = field_shear(rg, snr, g, g * 1.1)
    np.testing.assert_array_equal(a.g_err, b.g_err)
    from ksb.shear import ShearConfig
    c = field_shear(rg, snr, g, g * 1.1, ShearConfig(seed=1))
    assert not np.array_equal(a.g_err, c.g_err)
    np.testing.assert_array_equal(a.g, c.g)
    assert a.ngal == 300 and len(a.w) == 300
    # the weighted mean of the tensor estimate uses the tensor weights
    np.testing.assert_allclose(a.g, (g * a.w[:, None]).sum(0) / a.w.sum())


def test_field_shear_of_nothing():
    fs = field_shear(np.zeros(0), np.zeros(0), np.zeros((0, 2)), np.zeros((0, 2)))
    assert fs.ngal == 0 and np.isnan(fs.g).all()


def test_smoothed_pg_removes_the_noise_bias_of_the_tensor_inverse():
    """Noisy P^g measurements (true P^g a function of rg): averaging (P^g)^-1 chi
    per galaxy overestimates g (the inverse of a noisy matrix is biased
    high); with P^g smoothed over neighbours in rg (paper sect. 4.1) the bias
    goes, and the smoothed P^g is close to the true one."""
    from ksb.shear import smooth_pg

    rng = np.random.default_rng(11)
    n, g = 40000, np.array([0.05, -0.03])
    rg = rng.uniform(2.0, 5.0, n)
    p_true = (0.25 + 0.1 * rg)[:, None, None] * np.eye(2)[None]
    chi = np.einsum("nij,j->ni", p_true, g) + rng.normal(0, 0.25, (n, 2))
    noise = rng.normal(0, 0.08, (n, 2, 2))
    p_meas = p_true + 0.5 * (noise + noise.transpose(0, 2, 1))
    raw = tensor_estimate(p_meas, chi).mean(axis=0)
    smooth = tensor_estimate(smooth_pg(rg, p_meas, 20), chi).mean(axis=0)
    err = 0.25 / 0.6 / np.sqrt(n) * 3
    assert np.all(raw / g - 1 > 0.03)                 # the raw inverse is biased high
    assert np.all(np.abs(smooth - g) < err + 0.01 * np.abs(g))
    assert np.abs(smooth_pg(rg, p_meas, 20) - p_true).max() < 0.1
