"""The KSB moments core against closed forms, finite differences and its reference."""

import itertools

import numpy as np
import pytest

from ksb import tensors
from ksb.measure import MeasureConfig, measure
from ksb.moments import ksb_from_moments, reference_ksb, weighted_moments
from ksb.testing.gaussians import Mixture, covariance

N = 128  # stamp side


def _measure_stamp(obj, rg, box_factor=6.0, **kw):
    """Measure one noise-free stamp with a fixed zero sky; start off-centre."""
    img = obj.image((N, N))
    cfg = MeasureConfig(sky=0.0, sigma_sky=1.0, box_factor=box_factor, tol=1e-9,
                        **{"centroid": "iterate", **kw})
    x0, y0 = obj.centre + 1.0 + np.array([0.4, -0.3])  # FITS, deliberately off
    return measure(img, [x0], [y0], rg, cfg)[0]


# --- closed forms ----------------------------------------------------------------

GRID = list(itertools.product(
    [3.0, 4.0, 5.5],              # major-axis sigma (pix)
    [0.42, 0.7, 1.0],             # axis ratio (minor sigma >= 1.25 px: well sampled)
    [0.0, 0.6, 2.0],              # orientation (rad)
    [(0.0, 0.0), (0.37, -0.21), (0.5, 0.5)],  # sub-pixel offset
))


@pytest.mark.parametrize("sig,q,theta,off", GRID)
def test_gaussian_closed_form(sig, q, theta, off):
    """Point-sampled elliptical Gaussians: chi, Q, P^sh, P^sm, snr, centroid.

    With a wide box the pixel sums of a Gaussian integrand equal the
    integrals to ~1e-9 (Euler-Maclaurin), so the tolerances are tight.
    """
    centre = np.array([N / 2 - 0.5 + off[0], N / 2 - 0.5 + off[1]])
    obj = Mixture([1e4], [covariance(sig, sig * q, theta)], centre)
    rg = max(1.5, 1.3 * np.sqrt(sig * sig * q))
    got = _measure_stamp(obj, rg)
    want = obj.weighted(rg)
    assert got["flags"] == 0
    assert abs(got["x"] - 1 - centre[0]) < 1e-6
    assert abs(got["y"] - 1 - centre[1]) < 1e-6
    assert got["e1"] == pytest.approx(want["e"][0], abs=1e-7)
    assert got["e2"] == pytest.approx(want["e"][1], abs=1e-7)
    psh = tensors.from_columns(got, "psh")
    psm = tensors.from_columns(got, "psm")
    np.testing.assert_allclose(psh, want["psh"], atol=1e-6)
    np.testing.assert_allclose(psm, want["psm"], atol=1e-7)
    qn = want["q"] / want["m00"]
    ev = np.linalg.eigvalsh(qn)
    assert got["a2"] == pytest.approx(ev[1], rel=1e-6)
    assert got["b2"] == pytest.approx(ev[0], rel=1e-6)
    # S/N with sigma_sky = 1: sum I W / sqrt(sum W^2), sum W^2 = pi rg^2
    assert got["snr"] == pytest.approx(want["m00"] / np.sqrt(np.pi * rg * rg), rel=1e-6)


def test_round_gaussian_textbook_values():
    """A round Gaussian with a matched weight: P^sh = 1, P^sm = 1 / (4 rg^2)."""
    rg = 2.5
    obj = Mixture([1e3], [np.eye(2) * rg**2], [N / 2, N / 2])
    got = _measure_stamp(obj, rg)
    assert got["psh11"] == pytest.approx(1.0, abs=1e-8)
    assert got["psh22"] == pytest.approx(1.0, abs=1e-8)
    assert got["psm11"] == pytest.approx(1 / (4 * rg * rg), rel=1e-7)
    assert abs(got["psh12"]) < 1e-10 and abs(got["psm12"]) < 1e-10


def test_mixture_closed_form():
    """A non-Gaussian profile (three Gaussians, different shapes)."""
    obj = Mixture([3e3, 5e3, 2e3],
                  [covariance(1.6, 1.3, 0.3), covariance(3.0, 1.5, 1.1),
                   covariance(6.0, 5.0, -0.4)],
                  [N / 2 + 0.2, N / 2 - 0.35])
    rg = 3.0
    got = _measure_stamp(obj, rg, box_factor=10.0)
    want = obj.weighted(rg)
    assert got["e1"] == pytest.approx(want["e"][0], abs=1e-7)
    assert got["e2"] == pytest.approx(want["e"][1], abs=1e-7)
    np.testing.assert_allclose([got["psh11"], got["psh12"], got["psh21"], got["psh22"]],
                               want["psh"].ravel(), atol=1e-6)
    np.testing.assert_allclose([got["psm11"], got["psm12"], got["psm21"], got["psm22"]],
                               want["psm"].ravel(), atol=1e-7)


# --- definitions by finite differences ---------------------------------------------

def _chi(obj, rg, box_factor=6.0):
    got = _measure_stamp(obj, rg, box_factor)
    return np.array([got["e1"], got["e2"]]), got


PROFILES = {
    "gaussian": Mixture([1e4], [covariance(2.6, 1.7, 0.5)], [N / 2 + 0.3, N / 2 - 0.1]),
    "mixture": Mixture([4e3, 6e3], [covariance(1.5, 1.3, 0.2), covariance(4.0, 2.2, 1.0)],
                       [N / 2 - 0.2, N / 2 + 0.4]),
}


@pytest.mark.parametrize("name", PROFILES)
@pytest.mark.parametrize("box_factor", [3.0, 6.0])
def test_psh_is_the_shear_response(name, box_factor):
    """(chi(+dg) - chi(-dg)) / 2dg equals P^sh, per tensor element.

    With the paper's 3 rg box the response includes the box truncation,
    which P^sh (computed from the same truncated sums) describes only
    approximately; the infinite-box case must agree tightly.
    """
    obj, rg, dg = PROFILES[name], 2.8, 1e-3
    chi0, got = _chi(obj, rg, box_factor)
    psh = tensors.from_columns(got, "psh")
    fd = np.zeros((2, 2))
    for b, (g1, g2) in enumerate([(dg, 0.0), (0.0, dg)]):
        plus, _ = _chi(obj.sheared(g1, g2), rg, box_factor)
        minus, _ = _chi(obj.sheared(-g1, -g2), rg, box_factor)
        fd[:, b] = (plus - minus) / (2 * dg)
    tol = 2e-4 if box_factor > 5 else 2e-2
    np.testing.assert_allclose(psh, fd, atol=tol)


@pytest.mark.parametrize("name", PROFILES)
def test_psm_is_the_smear_response(name):
    """A small anisotropic kernel K changes chi by P^sm p, p = (K11 - K22, 2 K12)."""
    obj, rg, eps = PROFILES[name], 2.8, 1e-3
    chi0, got = _chi(obj, rg)
    psm = tensors.from_columns(got, "psm")
    fd = np.zeros((2, 2))
    for b, k in enumerate([np.diag([eps, -eps]), np.array([[0.0, eps], [eps, 0.0]])]):
        p = np.array([k[0, 0] - k[1, 1], 2 * k[0, 1]])[b]  # = 2 eps
        plus, _ = _chi(obj.smeared(k), rg)
        minus, _ = _chi(obj.smeared(-k), rg)
        fd[:, b] = (plus - minus) / (2 * p)
    np.testing.assert_allclose(psm, fd, atol=2e-6)


def test_psm_response_to_a_real_kernel():
    """Same with a genuine (positive, isotropic + anisotropic) smearing kernel.

    Two kernels with equal isotropic part and opposite anisotropy: the
    difference of chi is P^sm (p+ - p-) to first order in the kernel size.
    """
    obj, rg = PROFILES["mixture"], 2.8
    _, got = _chi(obj, rg)
    psm = tensors.from_columns(got, "psm")
    k0, a = 0.04, 0.01  # kernel sigma 0.2 px, anisotropy 25 %
    for b, aniso in enumerate([np.diag([a, -a]), np.array([[0.0, a], [a, 0.0]])]):
        plus, _ = _chi(obj.smeared(k0 * np.eye(2) + aniso), rg)
        minus, _ = _chi(obj.smeared(k0 * np.eye(2) - aniso), rg)
        p = 2 * a * 2  # p+ - p- for the component b
        np.testing.assert_allclose((plus - minus) / p, psm[:, b], rtol=0.02, atol=1e-5)


# --- the fast kernel against the readable reference -----------------------------------

def test_fast_moments_match_reference_sums():
    """Batched separable moments == direct per-pixel KSB sums (default box)."""
    rng = np.random.default_rng(3)
    n = 31
    stamps = rng.normal(0, 1, (6, n, n))
    obj = Mixture([2e3], [covariance(2.5, 1.5, 0.7)], [15.3, 14.6]).image((n, n))
    stamps += obj
    xc = 15.0 + rng.uniform(-0.5, 0.5, 6)
    yc = 15.0 + rng.uniform(-0.5, 0.5, 6)
    rg = rng.uniform(1.5, 3.5, 6)
    ar = np.arange(n)[None, :]
    m = weighted_moments(stamps, ar - xc[:, None], ar - yc[:, None], rg, 3.0 * rg)
    fast = ksb_from_moments(m, rg)
    for i in range(6):
        ref = reference_ksb(stamps[i], xc[i], yc[i], rg[i], 3.0)
        np.testing.assert_allclose(fast["e"][i], ref["e"], rtol=1e-10, atol=1e-12)
        np.testing.assert_allclose(fast["psh"][i], ref["psh"], rtol=1e-10, atol=1e-12)
        np.testing.assert_allclose(fast["psm"][i], ref["psm"], rtol=1e-10, atol=1e-12)
        assert fast["m00"][i] == pytest.approx(ref["m00"], rel=1e-12)
