"""The Mexican-hat filter W_d, its noise sigma_d and the FFT scale space."""

import numpy as np
import pytest
from scipy import integrate, optimize, special

from ksb import scalespace as ss


def test_levels_follow_imcat():
    rf = ss.levels(0.5, 20.0, 0.2)
    # IMCAT: nlevels = ceil(ln(rf2/rf1)/dlnrf), rf = rf1 exp(level dlnrf)
    assert len(rf) == 19
    assert rf[0] == 0.5
    assert rf[-1] == pytest.approx(0.5 * np.exp(18 * 0.2))
    assert np.allclose(np.diff(np.log(rf)), 0.2)
    with pytest.raises(ValueError):
        ss.levels(2.0, 1.0, 0.2)


@pytest.mark.parametrize("rf", [0.7, 1.0, 2.5, 8.0])
@pytest.mark.parametrize("ratio", [2.0, 1.5])
def test_wd_is_compensated_and_sigma_d_closed_form(rf, ratio):
    """int W_d = 0, and int W_d^2 = (1 + 1/rf^2 - 4/(1 + rf^2)) / (4 pi r_g^2).

    The paper's printed prefactor 1/(2 sqrt(pi) r_g) would differ by a factor
    sqrt(pi) r_g / 2, i.e. be wrong for every r_g != 2/sqrt(pi).
    """
    lim = 12 * ratio * rf
    total, _ = integrate.quad(lambda r: 2 * np.pi * r * ss.w_d(r, rf, ratio), 0, lim,
                              limit=200)
    sq, _ = integrate.quad(lambda r: 2 * np.pi * r * ss.w_d(r, rf, ratio) ** 2, 0, lim,
                           limit=200)
    assert abs(total) < 1e-10
    assert np.sqrt(sq) == pytest.approx(ss.sigma_d_continuum(rf, ratio), rel=1e-8)
    paper = np.sqrt((1 + 1 / ratio**2 - 4 / (1 + ratio**2)) / (2 * np.sqrt(np.pi) * rf))
    assert abs(paper / np.sqrt(sq) - 1) > 0.05 or abs(rf - 2 / np.sqrt(np.pi)) < 0.05


@pytest.mark.parametrize("rf", [0.8, 3.0])
def test_transfer_is_the_fourier_transform_of_wd(rf):
    """T(k) = int W_d(r) exp(-i k.x) d^2x (Hankel transform, k in rad/pix)."""
    for k in (0.0, 0.2, 0.7, 1.5):
        val, _ = integrate.quad(lambda r, k=k: 2 * np.pi * r * special.j0(k * r)
                                * ss.w_d(r, rf), 0, 30 * rf, limit=400)
        assert val == pytest.approx(ss.transfer(k * k, rf), abs=1e-9)


@pytest.mark.parametrize("rf", [1.0, 1.7, 5.0, 15.0])
def test_discrete_sigma_d_matches_closed_form(rf):
    assert ss.sigma_d_discrete(rf, (512, 384)) == pytest.approx(ss.sigma_d_continuum(rf),
                                                                rel=5e-4)


def _sampled_kernel_1d(r, half=40):
    n = np.arange(-half, half + 1)
    g = np.exp(-0.5 * n**2 / r**2)
    return g / g.sum()


@pytest.mark.parametrize("rf", [0.3, 0.5, 0.61, 1.0])
def test_filter_is_the_sampled_mexican_hat(rf):
    """The DFT filter is W_d with both Gaussians sampled at the pixels and
    normalised: its rms (sigma_d / sigma_sky) and its kernel match the
    explicit sampled kernel; the kernel has no side lobes beyond the
    negative ring (a Nyquist-truncated filter would ring)."""
    a, b = _sampled_kernel_1d(rf), _sampled_kernel_1d(2 * rf)
    kernel = np.outer(a, a) - np.outer(b, b)
    assert ss.sigma_d_discrete(rf, (256, 256)) == pytest.approx(np.sqrt((kernel**2).sum()),
                                                                rel=1e-9)
    delta = np.zeros((128, 128))
    delta[64, 64] = 1.0
    out, _ = ss.ScaleSpace(delta, dtype=np.float64).smooth(rf)
    h = 40
    assert np.allclose(out[64 - h:64 + h + 1, 64 - h:64 + h + 1], kernel, atol=1e-12)
    # outside the core the response is never positive (no ringing)
    yy, xx = np.mgrid[0:128, 0:128]
    far = np.hypot(xx - 64, yy - 64) > 2.5 * rf + 1
    assert out[far].max() < 1e-12


def test_discrete_sigma_d_is_the_rms_of_smoothed_white_noise():
    rng = np.random.default_rng(3)
    noise = rng.normal(0.0, 2.0, (512, 512))
    space = ss.ScaleSpace(noise, dtype=np.float64)
    for rf in (0.5, 0.75, 1.2, 2.5):  # pixel-scale filters: the closed form is off here
        s, _ = space.smooth(rf)
        expect = 2.0 * ss.sigma_d_discrete(rf, noise.shape)
        assert s.std() == pytest.approx(expect, rel=0.02)


def test_smoothing_a_gaussian_is_analytic_on_every_grid():
    """A Gaussian of sigma s smoothed by W_d(rf) is the difference of two
    Gaussians of variance s^2 + rf^2 and s^2 + 4 rf^2: check the coarse
    (cropped-spectrum) grids against it at their sample positions.  For
    sub-pixel rf, where sampled and continuous Gaussians differ, compare
    with the direct convolution by the sampled kernel instead."""
    from scipy import ndimage

    n, s, flux = 384, 3.0, 1000.0
    x0, y0 = 190.3, 171.8
    yy, xx = np.mgrid[0:n, 0:n]
    img = flux / (2 * np.pi * s * s) * np.exp(-((xx - x0) ** 2 + (yy - y0) ** 2) / (2 * s * s))
    space = ss.ScaleSpace(img, dtype=np.float64)
    seen_coarse = False
    for rf in ss.levels(0.5, 20.0, 0.2):
        out, (hy, hx) = space.smooth(rf)
        if rf < 0.9:
            expect = 0
            for sign, r in ((1, rf), (-1, 2 * rf)):
                k = _sampled_kernel_1d(r)
                expect = expect + sign * ndimage.correlate1d(
                    ndimage.correlate1d(img, k, axis=0, mode="wrap"), k, axis=1, mode="wrap")
        else:
            gy = np.arange(out.shape[0])[:, None] * hy
            gx = np.arange(out.shape[1])[None, :] * hx
            r2 = (gx - x0) ** 2 + (gy - y0) ** 2
            v1, v2 = s * s + rf * rf, s * s + 4 * rf * rf
            expect = flux / (2 * np.pi) * (np.exp(-r2 / (2 * v1)) / v1
                                           - np.exp(-r2 / (2 * v2)) / v2)
        peak = np.abs(expect).max()
        # periodic wrap of the large filters is the only difference
        assert np.abs(out - expect).max() < 1e-5 * peak + (2e-3 * peak if rf > 10 else 0)
        seen_coarse |= out.shape != img.shape
    assert seen_coarse


def test_float32_scale_space_agrees_with_float64():
    rng = np.random.default_rng(1)
    img = rng.normal(size=(256, 320)) * 10 + 1e4 * (rng.uniform(size=(256, 320)) > 0.999)
    a = ss.ScaleSpace(img, dtype=np.float32)
    b = ss.ScaleSpace(img, dtype=np.float64)
    for rf in (0.5, 2.0, 9.0):
        sa, _ = a.smooth(rf)
        sb, _ = b.smooth(rf)
        assert sa.dtype == np.float32
        assert np.abs(sa - sb).max() < 1e-5 * np.abs(sb).max() + 1e-3


@pytest.mark.parametrize("ratio", [2.0, 1.6, 3.0])
def test_gaussian_optimum_maximises_nu(ratio):
    """nu(rf) for a Gaussian of sigma 1 ~ rf (1/(1+rf^2) - 1/(1+ratio^2 rf^2))."""
    def minus_nu(r):
        fs = 1 / (1 + r * r) - 1 / (1 + ratio**2 * r * r)
        return -fs / ss.sigma_d_continuum(r, ratio)

    best = optimize.minimize_scalar(minus_nu, bounds=(0.1, 10), method="bounded",
                                    options={"xatol": 1e-10}).x
    assert best**2 == pytest.approx(ss.gaussian_optimum(ratio), rel=1e-6)


def test_rg_and_flux_constants():
    u = ss.gaussian_optimum()
    assert u == pytest.approx((5 + np.sqrt(73)) / 8)
    # stored values; the measured rg and flux of rendered Gaussians are in
    # test_findpeaks_detect.py
    assert ss.rg_per_rf() == pytest.approx(1.2032, abs=1e-4)
    assert ss.flux_per_fs() == pytest.approx(15.41, rel=0.01)  # IMCAT's empirical FFACTOR
