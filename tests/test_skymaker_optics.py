"""ksb.sim.optics and ksb.sim.psf: pupil, d80 aberrations, OTF, PSF images.

GalSim is the independent oracle: its OpticalPSF of the same pupil and
aberrations (d80 converted to Noll Zernike waves), convolved with its
Kolmogorov (and a Box / thin Gaussian for the tracking errors), must give
the same FWHM and adaptive-moment size within 1 % and ellipticity within
0.002.
"""

from dataclasses import replace

import galsim
import numpy as np
import pytest
from scipy.special import erf

from ksb.sim.optics import D80_CONSTANT, TERMS, OpticalOTF, Pupil, term_polynomials
from ksb.sim.psf import Aberrations, PSFConfig, PSFModel
from ksb.testing.galsim_optics import LAM, galsim_psf

PIX = 0.206
PUPIL = Pupil()


def measure(arr, fine=None):
    """(FWHM, adaptive sigma, e1, e2) of a pixelised PSF image.

    The FWHM is taken (as GalSim advises) on ``fine``, the same PSF sampled
    without the pixel at a quarter of the pixel scale, about its adaptive
    centroid (GalSim's PSF keeps coma's tilt, ours is centred).
    """
    img = galsim.Image(np.ascontiguousarray(arr), scale=PIX)
    mom = galsim.hsm.FindAdaptiveMom(img)
    fwhm = np.nan
    if fine is not None:
        fimg = galsim.Image(np.ascontiguousarray(fine), scale=PIX / 4)
        fwhm = fimg.calculateFWHM(center=galsim.hsm.FindAdaptiveMom(fimg).moments_centroid)
    return fwhm, mom.moments_sigma, mom.observed_shape.e1, mom.observed_shape.e2


def test_d80_constants_give_the_geometric_d80():
    """Ray-trace each term alone on a clear pupil: the 80 % encircled-energy
    diameter of the spot (about its centroid) equals the d80 asked for."""
    rng = np.random.default_rng(3)
    r = np.sqrt(rng.uniform(0, 1, 200_000))
    t = rng.uniform(0, 2 * np.pi, r.size)
    x, y = r * np.cos(t), r * np.sin(t)
    for term, (_, px, py) in term_polynomials(x, y).items():
        # transverse ray aberration (radians) = lambda/(2 pi) grad_u phi = c d80 grad_rho poly
        sx, sy = D80_CONSTANT[term] * px, D80_CONSTANT[term] * py
        d = np.hypot(sx - sx.mean(), sy - sy.mean())
        assert 2 * np.quantile(d, 0.8) == pytest.approx(1.0, abs=0.03), term


def test_pupil_area_and_arms():
    du = 0.004
    g = (np.arange(1200) - 600 + 0.5) * du
    u, v = np.meshgrid(g, g)
    area = PUPIL.transmission(u, v, du).sum() * du * du
    clear = np.pi / 4 * (3.5 ** 2 - 1.0 ** 2) - 4 * 0.02 * (3.5 - 1.0) / 2
    assert area == pytest.approx(clear, rel=2e-4)
    # arms at 30, 120, 210, 300 deg: points 1.2 m out along them are dark,
    # points between them are clear
    for ang, dark in ((30, True), (120, True), (300, True), (75, False), (165, False)):
        c, s = 1.2 * np.cos(np.radians(ang)), 1.2 * np.sin(np.radians(ang))
        assert PUPIL.transmission(c, s, 1e-3) == pytest.approx(0.0 if dark else 1.0), ang
    # one arm with three: a half-line, so the opposite direction stays clear
    one = Pupil(arms=3, arm_angle=0.0)
    assert one.transmission(1.2, 0.0, 1e-3) == pytest.approx(0.0)
    assert one.transmission(-1.2, 0.0, 1e-3) == pytest.approx(1.0)


def test_otf_normalised_hermitian_and_untilted():
    d80 = {"coma_x": 0.3, "coma_y": -0.2, "tri_0": 0.4, "defocus": 0.2}
    otf = OpticalOTF(PUPIL, d80, LAM, 0.01, 0.5)
    t, nb = otf.table, otf.nb
    assert t[nb, nb] == pytest.approx(1.0)
    np.testing.assert_allclose(t[::-1, ::-1], np.conj(t), atol=1e-12)
    # the PSF centroid is (lambda / 2 pi) grad Im OTF at 0: zero once the tilt is removed
    slope_x = (t[nb, nb + 1].imag - t[nb, nb - 1].imag) / 2
    slope_y = (t[nb + 1, nb].imag - t[nb - 1, nb].imag) / 2
    # coma_x 0.3" alone tilts the wavefront by ~0.06 rad per 1 cm cell; what is
    # left is the cubic term of sin(b . grad phi), ~1e-4
    assert abs(slope_x) < 1e-3 and abs(slope_y) < 1e-3
    # the spline interpolates the table at its nodes
    assert otf(np.array(0.03), np.array(-0.02)) == pytest.approx(t[nb - 2, nb + 3], abs=1e-12)


def test_psf_image_centred_and_normalised():
    cfg = PSFConfig(d80=Aberrations(coma_x=(0.4,), tri_30=(0.3,)))
    img = PSFModel(cfg, PIX, (512, 512)).image(129)
    assert img.sum() == pytest.approx(1.0, abs=1e-12)
    yy, xx = np.mgrid[:129, :129]
    # unweighted centroid on a stamp that holds the light: at the centre pixel
    assert (img * xx).sum() == pytest.approx(64, abs=0.02)
    assert (img * yy).sum() == pytest.approx(64, abs=0.02)
    with pytest.raises(ValueError):
        PSFModel(cfg, PIX, (512, 512)).image(64)


CASES = [
    ({}, {}),
    ({"defocus": 0.05, "coma_x": 0.26}, {"jitter": 0.05, "drift_angle": 97.0}),
    ({"defocus": 0.3, "ast_0": 0.4, "ast_45": 0.5},
     {"drift": 0.3, "drift_angle": 31, "jitter": 0.2}),
    ({"defocus": 0.07, "tri_0": 0.122},
     {"drift": 0.5, "drift_angle": -20, "jitter": 0.11, "jitter_axis": "orthogonal"}),
    ({"defocus": 0.3, "coma_y": 0.31, "tri_0": 0.5, "tri_30": -0.5}, {}),
    ({"defocus": 0.05, "spherical": 0.3, "quad_0": 0.4, "quad_22": 0.4}, {}),
]


@pytest.mark.parametrize("d80,track", CASES)
def test_psf_matches_galsim(d80, track):
    n = 65
    cfg = PSFConfig(d80=Aberrations(**{t: (v,) for t, v in d80.items()}), **track)
    mine = PSFModel(cfg, PIX, (2048, 2048)).image(n)
    fine = PSFModel(replace(cfg, pixel=False), PIX / 4, (2048, 2048)).image(4 * n + 1)
    gs = galsim_psf(d80, **track)
    ref = gs.drawImage(nx=n, ny=n, scale=PIX).array
    ref_fine = gs.drawImage(nx=4 * n + 1, ny=4 * n + 1, scale=PIX / 4, method="no_pixel").array
    f1, s1, e1a, e2a = measure(mine, fine)
    f2, s2, e1b, e2b = measure(ref, ref_fine)
    assert f1 == pytest.approx(f2, rel=0.01)
    assert s1 == pytest.approx(s2, rel=0.01)
    assert e1a == pytest.approx(e1b, abs=0.002)
    assert e2a == pytest.approx(e2b, abs=0.002)


def test_gaussian_mode_is_the_pixel_integrated_gaussian():
    a, b, ang = 2.4, 1.6, 30.0
    n = 49
    cfg = PSFConfig(model="gaussian", gauss_a=a, gauss_b=b, gauss_angle=ang)
    img = PSFModel(cfg, PIX, (100, 100), alias=1).image(n)
    default = PSFModel(cfg, PIX, (100, 100))
    # the same profile by brute force: 20x20 sub-samples per pixel
    sub = 40
    o = (np.arange(sub) + 0.5) / sub - 0.5
    y, x = np.mgrid[:n, :n] - n // 2
    xs = x[..., None, None] + o[None, None, None, :]
    ys = y[..., None, None] + o[None, None, :, None]
    c, s = np.cos(np.radians(ang)), np.sin(np.radians(ang))
    xp, yp = xs * c + ys * s, -xs * s + ys * c
    ref = np.exp(-(xp / a) ** 2 - (yp / b) ** 2).mean(axis=(2, 3))
    ref /= np.pi * a * b
    # (the reference itself is good to ~3e-5 of the peak: midpoint rule)
    np.testing.assert_allclose(img, ref, atol=5e-5 * ref.max())
    # without folding the aliases (the default here, the OTF being 4e-4 at
    # Nyquist) the error stays below 2e-4 of the peak
    assert default.alias == 0
    np.testing.assert_allclose(default.image(n), ref, atol=2e-4 * ref.max())
    # and without the pixel: samples of the Gaussian itself (1-D check on the axis)
    # (folding the aliases in makes these exact)
    img0 = PSFModel(PSFConfig(model="gaussian", gauss_a=a, gauss_b=a, pixel=False),
                    PIX, (100, 100), alias=1).image(n)
    line = np.exp(-(np.arange(n) - n // 2) ** 2 / a ** 2) / (np.pi * a * a)
    np.testing.assert_allclose(img0[n // 2], line, atol=1e-14)
    # pixel integration of a circular Gaussian is a product of erf differences
    sig = a / np.sqrt(2)
    edges = (np.arange(n + 1) - n // 2 - 0.5) / (np.sqrt(2) * sig)
    prof = np.diff(erf(edges)) / 2
    img1 = PSFModel(PSFConfig(model="gaussian", gauss_a=a, gauss_b=a), PIX,
                    (100, 100), alias=1).image(n)
    np.testing.assert_allclose(img1, np.outer(prof, prof), atol=1e-14)


def test_varying_psf_interpolates_between_nodes():
    cfg = PSFConfig(d80=Aberrations(ast_0=(0.0, 0.8, 0.0), defocus=(0.3,)), grid=3,
                    seeing=0.5, optics_size=128)
    m = PSFModel(cfg, PIX, (1001, 1001))
    assert m.nnodes == 9
    w = m.weights([0, 500, 250, 1000], [0, 500, 500, 1000])
    np.testing.assert_allclose(w.sum(axis=1), 1)
    assert w[0, 0] == 1 and w[1, 4] == 1 and w[3, 8] == 1
    assert w[2, 3] == pytest.approx(0.5) and w[2, 4] == pytest.approx(0.5)
    e = [measure(m.image(49, node=k))[2] for k in (3, 4, 5)]
    assert e[0] < -0.05 and abs(e[1]) < 1e-3 and e[2] > 0.05   # ast_0 changes sign with x
    assert e[0] == pytest.approx(-e[2], abs=1e-3)
    assert TERMS[0] == "defocus"


def spin_moments(a):
    """Gaussian-weighted |z|^2 z, z^3 and z^4 about the adaptive centroid."""
    mom = galsim.hsm.FindAdaptiveMom(galsim.Image(np.ascontiguousarray(a), scale=PIX))
    yy, xx = np.mgrid[:a.shape[0], :a.shape[1]]
    z = (xx - mom.moments_centroid.x + 1) + 1j * (yy - mom.moments_centroid.y + 1)
    w = a * np.exp(-np.abs(z) ** 2 / (2 * mom.moments_sigma ** 2))
    return np.array([(w * z * np.abs(z) ** 2).sum(), (w * z ** 3).sum(),
                     (w * z ** 4).sum()]) / w.sum()


@pytest.mark.parametrize("d80", [{"coma_x": 0.3}, {"coma_y": 0.3}, {"tri_0": 0.4},
                                 {"tri_30": 0.4}, {"quad_0": 0.6}, {"quad_22": 0.6}])
def test_odd_and_fourfold_terms_point_as_in_galsim(d80):
    """Directions: coma (spin 1), triangular (spin 3), quadratic (spin 4)
    patterns agree with GalSim's for the Noll terms they convert to
    (SkyMaker drops QUA00_D80; here quad_0 and quad_22 both act)."""
    cfg = PSFConfig(d80=Aberrations(**{t: (v,) for t, v in d80.items()}))
    mine = spin_moments(PSFModel(cfg, PIX, (100, 100)).image(65))
    ref = spin_moments(galsim_psf(d80).drawImage(nx=65, ny=65, scale=PIX).array)
    np.testing.assert_allclose(mine, ref, atol=2e-3)
    base = spin_moments(PSFModel(PSFConfig(), PIX, (100, 100)).image(65))
    assert np.abs(mine - base).max() > 5e-3     # the term did something


def test_kolmogorov_constant_is_frieds():
    from scipy.special import gamma

    from ksb.sim.psf import KOLMO
    assert KOLMO == (24.0 * gamma(1.2) / 5.0) ** (5.0 / 6.0)
