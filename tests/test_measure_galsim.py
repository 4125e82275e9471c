"""ksb-measure against GalSim-rendered galaxies and PSFs (GalSim: test-only oracle).

Noise-free, pixel-integrated, sheared galaxies convolved with a round PSF;
each is corrected with P^g = P^sh - P^sm (P*sm)^-1 P*sh measured on the PSF
star at the same rg (Hoekstra et al. 1998), and g = (P^g)^-1 chi.  The weight
scale follows the paper's relation for a Gaussian, rg = 1.566 sigma, with
sigma the adaptive-moment size of the observed object.
"""

import numpy as np
import pytest

from ksb.measure import MeasureConfig, measure

galsim = pytest.importorskip("galsim")

SCALE = 0.206  # arcsec / pixel, the paper's
SHEARS = [(0.03, -0.02), (-0.02, 0.04)]
OFFSET = (0.2, -0.3)
PSFS = {
    "gaussian": galsim.Gaussian(fwhm=0.7),
    "kolmogorov": galsim.Kolmogorov(fwhm=0.7),
    "moffat": galsim.Moffat(beta=3.0, fwhm=0.7),
}


def _draw(prof, n):
    return prof.drawImage(nx=n, ny=n, scale=SCALE, offset=OFFSET).array.astype(float)


def _measure(img, rg, box_factor):
    n = img.shape[0]
    x, y = (n + 1) / 2 + OFFSET[0], (n + 1) / 2 + OFFSET[1]
    cfg = MeasureConfig(sky=0.0, sigma_sky=1.0, tol=1e-10, box_factor=box_factor)
    out = measure(img, [x], [y], rg, cfg)[0]
    assert out["flags"] == 0
    return out


def _tensor(o, name):
    return np.array([[o[name + "11"], o[name + "12"]], [o[name + "21"], o[name + "22"]]])


def recovered_m(gal, psf, box_factor=3.0, n=96):
    """m per shear component: g_meas / g_true - 1 for each of SHEARS."""
    star = _draw(psf, n)
    out = []
    for g1, g2 in SHEARS:
        img = _draw(galsim.Convolve(gal.shear(g1=g1, g2=g2), psf), n)
        sigma = galsim.hsm.FindAdaptiveMom(galsim.Image(img)).moments_sigma
        rg = 1.566 * sigma
        o, s = _measure(img, rg, box_factor), _measure(star, rg, box_factor)
        pg = _tensor(o, "psh") - _tensor(o, "psm") @ np.linalg.solve(_tensor(s, "psm"),
                                                                        _tensor(s, "psh"))
        g = np.linalg.solve(pg, [o["e1"], o["e2"]])
        out += [g[0] / g1 - 1, g[1] / g2 - 1]
    return np.array(out)


@pytest.mark.parametrize("psf", PSFS)
@pytest.mark.parametrize("ratio", [1.0, 1.5, 2.0])
def test_gaussian_galaxies_recover_the_shear(psf, ratio):
    """Gaussian galaxies at least as large as the PSF: |m| < 5 % (measured: < 3.6 %)."""
    hlr = ratio * PSFS[psf].calculateHLR()
    m = recovered_m(galsim.Gaussian(half_light_radius=hlr), PSFS[psf])
    print(f"gaussian galaxy, {psf} PSF, size ratio {ratio}: m = {np.round(m, 4)}")
    assert np.all(np.abs(m) < 0.05)
    if psf == "gaussian":  # KSB is nearly exact for Gaussians (non-linear terms only)
        assert np.all(np.abs(m) < 0.005)


# m measured with this code (box 3 rg, Kolmogorov 0.7" PSF, 0.206"/px), per
# (g1, g2) of both SHEARS; held to +-0.004 so that a change shows.  The square
# 3 rg box truncates the de Vaucouleurs wings: m ~ -7.5 % along x/y but -3 % on
# the diagonals; with a 5 rg box both are ~ -2 % (second table).
EXPECTED = {
    ("exponential", 1.0): [-0.0268, -0.0232, -0.0268, -0.0224],
    ("exponential", 1.5): [-0.0209, -0.0160, -0.0194, -0.0151],
    ("exponential", 2.0): [-0.0173, -0.0117, -0.0161, -0.0108],
    ("devaucouleurs", 1.0): [-0.0711, -0.0321, -0.0750, -0.0314],
    ("devaucouleurs", 1.5): [-0.0748, -0.0303, -0.0777, -0.0296],
    ("devaucouleurs", 2.0): [-0.0806, -0.0291, -0.0748, -0.0284],
}
EXPECTED_BOX5 = {
    ("devaucouleurs", 1.0): [-0.0246, -0.0246, -0.0240, -0.0240],
    ("devaucouleurs", 2.0): [-0.0188, -0.0188, -0.0182, -0.0182],
}


def _galaxy(kind, hlr):
    if kind == "exponential":
        return galsim.Exponential(half_light_radius=hlr)
    return galsim.DeVaucouleurs(half_light_radius=hlr)


@pytest.mark.parametrize("kind,ratio", list(EXPECTED))
def test_exponential_and_devaucouleurs_bias_is_stable(kind, ratio):
    psf = PSFS["kolmogorov"]
    m = recovered_m(_galaxy(kind, ratio * psf.calculateHLR()), psf)
    print(f"{kind} galaxy, Kolmogorov PSF, size ratio {ratio}: m = {np.round(m, 4)}")
    np.testing.assert_allclose(m, EXPECTED[(kind, ratio)], atol=0.004)


@pytest.mark.parametrize("kind,ratio", list(EXPECTED_BOX5))
def test_a_wider_box_removes_the_truncation_bias(kind, ratio):
    psf = PSFS["kolmogorov"]
    m = recovered_m(_galaxy(kind, ratio * psf.calculateHLR()), psf, box_factor=5.0, n=128)
    print(f"{kind} galaxy, box 5 rg, size ratio {ratio}: m = {np.round(m, 4)}")
    np.testing.assert_allclose(m, EXPECTED_BOX5[(kind, ratio)], atol=0.004)
    assert abs(m[0] - m[1]) < 0.002  # isotropic response once the box is wide


def test_adaptive_moments_fixed_point():
    """Measured with rg = GalSim's adaptive sigma, a round object has Q / M00 =
    sigma^2 / 2 (the adaptive-moments fixed point), and the same centroid."""
    gal = galsim.Convolve(galsim.Exponential(half_light_radius=0.5), PSFS["kolmogorov"])
    img = _draw(gal, 96)
    mom = galsim.hsm.FindAdaptiveMom(galsim.Image(img), strict=True)
    o = _measure(img, mom.moments_sigma, box_factor=6.0)
    assert o["a2"] == pytest.approx(mom.moments_sigma**2 / 2, rel=2e-3)
    assert o["b2"] == pytest.approx(mom.moments_sigma**2 / 2, rel=2e-3)
    # GalSim's centroid is in its own image coordinates (1-based like ours)
    assert o["x"] == pytest.approx(mom.moments_centroid.x, abs=1e-3)
    assert o["y"] == pytest.approx(mom.moments_centroid.y, abs=1e-3)
