"""ksb.detect: hierarchical peak finding on GalSim-rendered fields."""

import itertools

import numpy as np
import pytest
from scipy import ndimage

from ksb import flags as F
from ksb import scalespace as ss
from ksb.detect import FindConfig, detect, findpeaks, link_peaks, local_maxima, newton_step
from ksb.errors import ConfigError, InputError
from ksb.testing.galsim_fields import FWHM, draw, gaussian_grid, match, psf, random_field

NOISELESS = FindConfig(sigma_sky=1e-3, sky=0.0)


# -- pieces ------------------------------------------------------------------

def test_local_maxima_matches_maximum_filter_reference():
    rng = np.random.default_rng(0)
    s = ndimage.gaussian_filter(rng.normal(size=(120, 90)), 1.0).astype(np.float32)
    thr = 0.1
    j, i = local_maxima(s, thr)
    # reference: strict maximum of its 3x3 neighbourhood (the centre excluded)
    fp = np.ones((3, 3), bool)
    fp[1, 1] = False
    neigh = ndimage.maximum_filter(s, footprint=fp, mode="constant", cval=np.inf)
    ref = (s > neigh) & (s > thr)
    rj, ri = np.nonzero(ref)
    assert len(rj) > 20
    assert set(zip(j.tolist(), i.tolist())) == set(zip(rj.tolist(), ri.tolist()))
    # exact ties (an object centred between pixels, a plateau): one peak
    flat = np.zeros((10, 10))
    flat[4:6, 4:6] = 1.0
    assert len(local_maxima(flat, 0.5)[0]) == 1
    flat[4, 6] = 1.0
    flat[7, 2] = 0.8
    assert len(local_maxima(flat, 0.5)[0]) == 2
    # the valid-region limit excludes padding
    jj, ii = local_maxima(s, thr, ny_valid=60, nx_valid=45)
    assert jj.max() < 60 and ii.max() < 45


@pytest.mark.parametrize("e, beta", [(0.0, 0.0), (0.4, 45.0), (0.4, 20.0)])
def test_newton_step_finds_a_gaussian_peak(e, beta):
    """The sub-pixel peak of a (possibly elongated, tilted) smooth peak.

    Along a diagonal the paper's per-axis step alone would be off by
    ~I_xy/I_xx times the offset; the full 2-D step is not.
    """
    import galsim

    rng = np.random.default_rng(1)
    errs = []
    for _ in range(30):
        x0, y0 = 20 + rng.uniform(-0.5, 0.5), 20 + rng.uniform(-0.5, 0.5)
        img = np.zeros((41, 41))
        draw(img, galsim.Gaussian(sigma=2.5).shear(e=e, beta=beta * galsim.degrees), x0, y0,
             method="no_pixel")
        j, i = np.unravel_index(np.argmax(img), img.shape)
        dy, dx, value = newton_step(img, np.array([j]), np.array([i]))
        errs.append(np.hypot(i + dx[0] - x0, j + dy[0] - y0))
        assert value[0] >= img[j, i]
    assert max(errs) < 0.01


def test_link_takes_the_nearest_and_each_trajectory_once():
    prev = np.array([[10.0, 10.0], [20.0, 10.0]])
    new = np.array([[10.4, 10.0], [10.1, 10.0], [20.0, 11.5], [50.0, 50.0]])
    out = link_peaks(prev, new, dmax=1.0)
    # new[1] is nearer prev[0] than new[0]; new[2] is too far from prev[1]
    assert out.tolist() == [-1, 0, -1, -1]
    assert link_peaks(prev, new, dmax=2.0).tolist() == [-1, 0, 1, -1]
    assert link_peaks(np.zeros((0, 2)), new, 1.0).tolist() == [-1] * 4


# -- scale and position -------------------------------------------------------

@pytest.mark.parametrize("sigma", [1.0, 2.0, 3.5, 6.0])
def test_rg_is_ksb_rg_of_a_circular_gaussian(sigma):
    """rg = 1.107 a for I ~ exp(-r^2/a^2) (Erben et al. sect. 4), a = sqrt(2) sigma."""
    spacing = int(max(40, 14 * sigma))
    img, pos = gaussian_grid(384, sigma, 1000.0, spacing, seed=2)
    p = findpeaks(img, NOISELESS)
    _det, found = match(p["x"], p["y"], pos[:, 0], pos[:, 1], 0.5)
    assert found.all() and len(p) == len(pos)  # one object per Gaussian, nothing else
    ratio = p["rg"] / (1.107 * np.sqrt(2) * sigma)
    assert np.median(ratio) == pytest.approx(1.0, abs=0.012)
    assert ratio.std() < 0.01
    # flux estimate is calibrated on Gaussians
    assert np.median(p["flux"]) == pytest.approx(1000.0, rel=0.02)


def test_rg_scale_imcat_and_the_papers_newton_step():
    """--rg-scale imcat writes IMCAT's rg = 0.66 rf; --newton imcat moves only x, y.

    On isolated round Gaussians (sigma 2 px) the paper's per-axis step on the
    smoothed values is off by ~0.02 px (a parabola through a Gaussian peak),
    the 2-D step on ln I by ~0.004 px; the objects, rf and nu do not depend
    on the step.
    """
    img, pos = gaussian_grid(384, 2.0, 1000.0, 40, seed=2)
    ksb = findpeaks(img, NOISELESS)
    imcat = findpeaks(img, FindConfig(sigma_sky=1e-3, sky=0.0, rg_scale="imcat",
                                      newton="imcat"))
    np.testing.assert_allclose(imcat["rg"], ss.IMCAT_RG_PER_RF * imcat["rf"])
    np.testing.assert_allclose(imcat["rf"], ksb["rf"], rtol=1e-12)
    np.testing.assert_allclose(imcat["nu"], ksb["nu"], rtol=1e-12)
    err = {}
    for name, p in (("ksb", ksb), ("imcat", imcat)):
        det, found = match(p["x"], p["y"], pos[:, 0], pos[:, 1], 0.5)
        assert found.all() and len(p) == len(pos)
        err[name] = np.hypot(p["x"] - pos[det, 0], p["y"] - pos[det, 1])
    assert err["ksb"].max() < 0.015 and np.median(err["ksb"]) < 0.006
    assert err["imcat"].max() < 0.035 and np.median(err["imcat"]) > np.median(err["ksb"])


def test_newton_step_imcat_is_the_per_axis_step():
    """method='imcat': delta_x = -I_x/I_xx, delta_y = -I_y/I_yy from 3x3 differences.

    Exact for a separable parabola; the cross term of a tilted peak is
    ignored (the reason for the default 2-D step).
    """
    yy, xx = np.mgrid[0:7, 0:7].astype(float)
    para = 100 - 2.0 * (xx - 3.3) ** 2 - 0.5 * (yy - 2.8) ** 2
    dy, dx, _ = newton_step(para, np.array([3]), np.array([3]), method="imcat")
    assert (dx[0], dy[0]) == (pytest.approx(0.3), pytest.approx(-0.2))
    tilted = para - 0.8 * (xx - 3.3) * (yy - 2.8)
    dy, dx, _ = newton_step(tilted, np.array([3]), np.array([3]), method="imcat")
    assert abs(dx[0] - 0.3) > 0.01
    dy, dx, _ = newton_step(tilted, np.array([3]), np.array([3]))
    assert (dx[0], dy[0]) == (pytest.approx(0.3, abs=0.01), pytest.approx(-0.2, abs=0.01))


def test_rg_with_pixel_response_uses_the_pixelised_size():
    sigma = 1.5
    img, _pos = gaussian_grid(256, sigma, 1000.0, 40, seed=3, method="auto")
    p = findpeaks(img, NOISELESS)
    eff = np.sqrt(sigma**2 + 1 / 12)  # Gaussian convolved with the pixel
    assert np.median(p["rg"]) == pytest.approx(1.107 * np.sqrt(2) * eff, rel=0.012)


def test_rg_of_stars_at_the_papers_seeing():
    """Moffat and Kolmogorov stars of 0.7" FWHM at 0.206"/px: rg between the
    equivalent Gaussian's and ~1.3 of it (their wings are broader); printed
    for the record."""
    g_rg = 1.107 * np.sqrt(2) * np.sqrt((FWHM / 2.3548) ** 2 + 1 / 12)
    out = {}
    for kind in ("gaussian", "kolmogorov", "moffat"):
        img = np.zeros((192, 192))
        for k, (x0, y0) in enumerate([(48.3, 47.6), (143.1, 48.8), (47.9, 143.4),
                                      (144.5, 144.2)]):
            draw(img, psf(kind).withFlux(1e4), x0, y0)
        # sigma 1 (nu ~ 1e3): GalSim's stamp edges leave ~1e-6 steps
        p = findpeaks(img, FindConfig(sigma_sky=1.0, sky=0.0))
        assert len(p) == 4
        out[kind] = np.median(p["rg"])
    print({k: round(v, 3) for k, v in out.items()}, "Gaussian-equivalent", round(g_rg, 3))
    assert out["gaussian"] == pytest.approx(g_rg, rel=0.012)
    assert g_rg < out["kolmogorov"] < 1.15 * g_rg
    assert out["kolmogorov"] < out["moffat"] < 1.25 * g_rg


def test_rg_grows_with_galaxy_size():
    import galsim

    rgs = []
    for hlr in (0.8, 1.5, 3.0, 6.0):
        img = np.zeros((256, 256))
        obj = galsim.Convolve(galsim.Exponential(half_light_radius=hlr, flux=5e4), psf())
        for x0, y0 in [(64.2, 64.7), (191.6, 64.1), (64.9, 191.3), (191.1, 191.8)]:
            draw(img, obj, x0, y0)
        p = findpeaks(img, NOISELESS)
        _, found = match(p["x"], p["y"], np.array([65.2, 192.6, 65.9, 192.1]),
                         np.array([65.7, 65.1, 192.3, 192.8]), 0.5)
        assert found.all()
        rgs.append(np.median(p["rg"]))
    assert np.all(np.diff(rgs) > 0.15 * np.array(rgs[:-1])), rgs


def test_position_rms_vs_snr():
    """Bright isolated stars: rms < 0.1 px (the paper's cut); it grows as S/N
    falls, roughly as 1/(S/N)."""
    sigma_sky = 10.0
    rms = {}
    for flux in (3e4, 3e3):
        img, pos = gaussian_grid(512, FWHM / 2.3548, flux, 32, seed=4, sky=200.0,
                                 noise=sigma_sky, method="auto")
        p = findpeaks(img)
        det, found = match(p["x"], p["y"], pos[:, 0], pos[:, 1], 2.0)
        assert found.mean() == 1.0
        ok = det >= 0
        d = np.hypot(p["x"][ok] - pos[det[ok], 0], p["y"][ok] - pos[det[ok], 1])
        rms[flux] = np.sqrt(np.mean(d**2))
    assert rms[3e4] < 0.05
    assert rms[3e3] < 0.1
    assert 4 < rms[3e3] / rms[3e4] < 20


# -- fields -------------------------------------------------------------------

@pytest.fixture(scope="module")
def field():
    img, truth = random_field(n=512, n_gal=300, n_star=30, seed=5, mag_range=(18.0, 25.5),
                              star_mag_range=(17.0, 24.0))
    return img, truth


def test_completeness_vs_magnitude(field):
    img, truth = field
    p = findpeaks(img)
    _, found = match(p["x"], p["y"], truth["x"], truth["y"], 2.0)
    bright = truth["mag"] < 21.0
    faint = truth["mag"] > 24.5
    assert found[bright].mean() > 0.9
    assert found[faint].mean() < 0.1
    # completeness falls with magnitude
    edges = [18, 21, 22, 23, 24, 25.5]
    comp = [found[(truth["mag"] >= a) & (truth["mag"] < b)].mean()
            for a, b in itertools.pairwise(edges)]
    assert all(c1 >= c2 - 0.05 for c1, c2 in itertools.pairwise(comp)), comp
    assert np.all(p["nu"] >= 4.0)
    assert np.all(np.diff(p["nu"]) <= 0)  # sorted by decreasing nu
    assert (p["id"] == np.arange(1, len(p) + 1)).all()


def test_constant_sky_changes_nothing(field):
    img, _ = field
    a = findpeaks(img)
    b = findpeaks(img + 5000.0)
    assert len(a) == len(b)
    for c in ("xpeak", "ypeak", "flags"):
        assert (a[c] == b[c]).all()
    for c in ("x", "y", "rg", "nu"):
        assert np.allclose(a[c], b[c], rtol=1e-4, atol=1e-4)


def _expected_noise_peaks(shape, rf_min, rf_max, nu, ratio=2.0, nt=120):
    """Expected number of maxima above nu of the scale-space field nu(x, ln rf)
    of white noise: the Euler characteristic density of a unit-variance
    3-D Gaussian field, (nu^2 - 1) exp(-nu^2/2) / (2 pi)^2, times its volume
    in the metric Cov(d nu) (Lipschitz-Killing curvature L3), computed from
    the filter's spectrum.  Accurate for a continuous field; sampling it on
    pixels and discrete levels can only lower the maxima found."""
    ny, nx = shape
    k2y = (2 * np.pi * np.fft.fftfreq(ny))[:, None] ** 2
    k2x = (2 * np.pi * np.fft.fftfreq(nx))[None, :] ** 2
    k2 = k2y + k2x
    ts = np.linspace(np.log(rf_min), np.log(rf_max), nt)
    vol = []
    for t in ts:
        r = np.exp(t)
        tk = ss.transfer(k2, r, ratio)
        dtk = -k2 * r * r * np.exp(-0.5 * k2 * r * r) + k2 * (ratio * r) ** 2 * np.exp(
            -0.5 * k2 * (ratio * r) ** 2)
        var = np.sum(tk**2)
        dn = dtk / np.sqrt(var) - 0.5 * tk * np.sum(2 * tk * dtk) / var**1.5
        vol.append(np.sqrt(np.sum(k2x * tk**2) / var * np.sum(k2y * tk**2) / var
                           * np.sum(dn**2)))
    return ny * nx * np.trapezoid(vol, ts) * (nu**2 - 1) * np.exp(-nu**2 / 2) / (2 * np.pi) ** 2


def test_pure_noise_false_detections_follow_the_threshold():
    rng = np.random.default_rng(6)
    cfg = FindConfig(rf_min=1.0, nu_min=3.5)
    nus = []
    for _ in range(4):
        img = 300.0 + rng.normal(0.0, 7.0, (512, 512))
        nus.append(findpeaks(img, cfg)["nu"])
    nus = np.concatenate(nus)
    levels = ss.levels(1.0, 20.0, 0.2)
    expect = {u: 4 * _expected_noise_peaks((64, 64), levels[0], levels[-1], u) * 64
              for u in (3.5, 4.0)}
    got = {u: int((nus >= u).sum()) for u in (3.5, 4.0)}
    print("noise peaks found", got, "continuum expectation", expect)
    # a 10% error in sigma_d would change these counts by a factor > 2
    for u in (3.5, 4.0):
        assert 0.3 * expect[u] < got[u] < 1.0 * expect[u]


def test_noise_measured_handles_correlated_noise():
    rng = np.random.default_rng(7)
    white = rng.normal(0, 5.0, (384, 384))
    corr = ndimage.gaussian_filter(white, 0.8, mode="wrap")
    n_white = len(findpeaks(white))
    n_corr_white = len(findpeaks(corr))
    n_corr_meas = len(findpeaks(corr, FindConfig(noise="measured")))
    assert n_corr_white > 20 * max(n_white, 1)  # sigma_d from per-pixel sigma is far off
    assert n_corr_meas < 3 * max(n_white, 5)


def test_nan_holes_and_saturated_stars_are_flagged():
    img, _truth = random_field(n=384, n_gal=80, n_star=0, seed=8)
    # two saturated stars with bleed columns, and a NaN hole
    star = psf().withFlux(3e6)
    for x0, y0 in [(100.3, 250.6), (290.7, 120.2)]:
        draw(img, star, x0, y0)
    sat = 40000.0
    img = np.minimum(img, sat)
    img[240:262, 99:102] = sat
    hole = (slice(300, 340), slice(200, 260))
    img[hole] = np.nan
    img[20, 7] = np.inf  # a hot pixel gone wrong
    det = detect(img, FindConfig(saturate=sat))
    p = det.peaks
    assert det.nsaturated > 0 and det.nbad == 40 * 60 + 1
    for x0, y0 in [(101.3, 251.6), (291.7, 121.2)]:
        near = np.hypot(p["x"] - x0, p["y"] - y0) < 3
        assert near.any()
        assert (p["flags"][near] & F.DET_SATURATED).all()
    # nothing found inside the hole; objects at its rim flagged
    inside = ((p["x"] > 205) & (p["x"] < 256) & (p["y"] > 305) & (p["y"] < 336))
    assert not inside.any()
    x0, x1, y0, y1 = 200.5, 260.5, 300.5, 340.5  # 1-based pixel edges of the hole
    dx = np.maximum(np.maximum(x0 - p["x"], p["x"] - x1), 0)
    dy = np.maximum(np.maximum(y0 - p["y"], p["y"] - y1), 0)
    dist = np.hypot(dx, dy)
    masked = (p["flags"] & F.DET_MASKED) != 0
    assert masked[dist < 0.5 * p["rf"]].all()
    assert not masked[(dist > 2 * p["rf"] + 2) & (np.hypot(p["x"] - 8, p["y"] - 21) > 50)].any()
    # without the saturation level nothing is flagged saturated
    assert not (findpeaks(img)["flags"] & F.DET_SATURATED).any()


def test_bleed_trail_makes_no_rows_of_false_peaks():
    """A saturated column 60000 ADU on a 1000 ADU sky: peaks on it are
    flagged, and nothing is found next to it (a filter cut off at the
    Nyquist frequency would ring there at tens of sigma)."""
    rng = np.random.default_rng(12)
    img = 1000.0 + rng.normal(0, 10.0, (384, 384))
    img[100:180, 190:193] = 60000.0
    p = findpeaks(img, FindConfig(saturate=60000.0))
    near = (np.abs(p["x"] - 192) < 15) & (p["y"] > 90) & (p["y"] < 190)
    assert ((p["flags"][near] & F.DET_SATURATED) != 0).all()
    assert near.sum() <= 3
    assert len(p) < 30  # ~ the pure-noise count of a 384^2 image


def test_edge_flag():
    img, _pos = gaussian_grid(200, 2.0, 3000.0, 40, seed=9, sky=100.0, noise=5.0)
    yy, xx = np.mgrid[0:200, 0:200]
    img += 3000 / (2 * np.pi * 4) * np.exp(-((xx - 2.0) ** 2 + (yy - 100.0) ** 2) / 8)
    p = findpeaks(img)
    edge = np.hypot(p["x"] - 3.0, p["y"] - 101.0) < 2
    assert edge.sum() == 1
    assert p["flags"][edge][0] & F.DET_EDGE
    dist = np.minimum.reduce([p["x"] - 0.5, p["y"] - 0.5, 200.5 - p["x"], 200.5 - p["y"]])
    flagged = (p["flags"] & F.DET_EDGE) != 0
    assert not flagged[dist > 2 * p["rf"] + 1].any()
    assert flagged[dist < 2 * p["rf"] - 1].all()


def test_empty_and_bad_images():
    # a constant image: no noise, nothing to find, not an error
    det = detect(np.full((64, 80), 123.0))
    assert len(det.peaks) == 0 and det.peaks.dtype.names[:3] == ("id", "x", "y")
    # pure sky noise, a strict threshold: an empty table
    rng = np.random.default_rng(10)
    assert len(findpeaks(rng.normal(100, 3, (128, 128)), FindConfig(nu_min=8))) == 0
    with pytest.raises(InputError, match="no finite"):
        detect(np.full((32, 32), np.nan))
    with pytest.raises(InputError, match="2-D"):
        detect(np.zeros((3, 4, 5)))
    with pytest.raises(InputError, match="noise is zero"):
        img = np.zeros((256, 256))
        img[100:103, 100:103] = 1.0  # noise-free: every mesh cell has sigma 0
        detect(img)
    with pytest.raises(ConfigError, match="sigma_sky: 0 is below the minimum 1e-30"):
        FindConfig(sigma_sky=0.0)
    with pytest.raises(ConfigError, match="rf_max: 1 must exceed rf_min"):
        FindConfig(rf_min=2.0, rf_max=1.0)
    with pytest.raises(InputError, match="mask shape"):
        detect(np.zeros((8, 8)), mask=np.zeros((8, 9), bool))


def test_awkward_image_shape_is_padded_not_wrapped():
    """397 x 383 (not FFT-friendly): zero padding to a fast size, and every
    object found once, at its place, nothing in the padding."""
    img, pos = gaussian_grid(400, 2.0, 3000.0, 40, seed=13, sky=100.0, noise=5.0)
    img = img[:397, :383]
    inside = (pos[:, 0] < 383 - 10) & (pos[:, 1] < 397 - 10)
    p = findpeaks(img, FindConfig(nu_min=10))
    det, found = match(p["x"], p["y"], pos[inside, 0], pos[inside, 1], 0.3)
    assert found.all() and (det >= 0).sum() == inside.sum()
    assert p["x"].max() < 383.5 and p["y"].max() < 397.5


def test_tiny_image_does_not_crash():
    rng = np.random.default_rng(11)
    img = rng.normal(0, 1, (7, 9))
    img[3, 4] += 50
    p = findpeaks(img, FindConfig(sigma_sky=1.0))
    assert len(p) <= 1
