"""The pixel PSF model (ksb.psf.pixel): exact pieces, a fit to a known PSF, the file."""

import galsim
import numpy as np
import pytest

from ksb.measure import MeasureConfig, measure
from ksb.psf import pixel as px
from ksb.psf.model import Normalisation
from ksb.testing import galsim_shear_fields as gf


def test_shift_stamps_is_exact_for_band_limited_images():
    n = 33
    true = galsim.Gaussian(sigma=2.0)
    centred = true.drawImage(nx=n, ny=n, scale=1.0, method="no_pixel").array
    shifted = true.drawImage(nx=n, ny=n, scale=1.0, method="no_pixel",
                             offset=galsim.PositionD(0.3, -0.45)).array
    back = px.shift_stamps(shifted[None], np.array([0.3]), np.array([-0.45]))[0]
    assert np.abs(back - centred).max() < 1e-6 * centred.max()


def test_wing_fit_recovers_a_power_law():
    n = 25
    off = np.arange(n) - n // 2
    r = np.hypot(off[:, None], off[None, :])
    img = 3e-3 * np.maximum(r, 0.5) ** -3.6
    a, alpha = px.wing_fit(img)
    assert alpha == pytest.approx(3.6, abs=0.05)
    assert a == pytest.approx(3e-3, rel=0.1)
    # the wings continue the model outside its square, zero inside
    w = px.wing_image(img, 41)
    assert w[20, 20] == 0.0 and w[20, 40] == pytest.approx(3e-3 * 20 ** -3.6, rel=0.15)


def test_weighted_shape_of_a_sheared_gaussian():
    img = galsim.Gaussian(sigma=2.0).shear(g1=0.1).drawImage(
        nx=41, ny=41, scale=1.0, method="no_pixel", offset=galsim.PositionD(0.3, 0.2)).array
    sw = 3.0
    e, t = px.weighted_shape(img[None], sw)
    # a Gaussian of covariance C under a Gaussian weight: covariance (C^-1 + 1/sw^2)^-1
    cov = 4.0 * np.linalg.matrix_power(galsim.Shear(g1=0.1).getMatrix(), 2)
    eff = np.linalg.inv(np.linalg.inv(cov) + np.eye(2) / sw**2)
    assert e[0, 0] == pytest.approx((eff[0, 0] - eff[1, 1]) / np.trace(eff), abs=1e-5)
    assert abs(e[0, 1]) < 1e-6
    assert t[0] == pytest.approx(np.trace(eff), rel=1e-4)


@pytest.fixture(scope="module")
def field():
    psf = gf.kolmogorov(g1=0.04, g2=-0.02)
    spec = gf.FieldSpec(n=640, npairs=40, nstars=70, psf=psf, seed=4, star_mag=(17.5, 20.5))
    image, _, truth = gf.render(spec)
    st = truth[truth["is_star"]]
    shapes = measure(image, st["x"], st["y"], 2.0, MeasureConfig())
    return image, shapes, psf, spec


def test_fit_to_a_known_psf(field):
    """On reserved stars and against the true PSF: ellipticity and size of the model."""
    image, shapes, psf, spec = field
    norm = Normalisation.for_image(image.shape)
    model, pf = px.fit(image, shapes["x"], shapes["y"], norm, px.PixelConfig(side=25, order=1),
                       rh=float(np.median(shapes["rh"])), rng=np.random.default_rng(0))
    assert model.meta["nreserve"] == round(0.2 * (pf.role != px.UNUSED).sum())
    assert model.meta["nfit"] >= 40
    x, y = shapes["x"][pf.role == px.RESERVED], shapes["y"][pf.role == px.RESERVED]
    img = model.image(x, y)
    np.testing.assert_allclose(img.sum(axis=(1, 2)), 1.0, rtol=1e-12)
    truth = psf.drawImage(nx=25, ny=25, scale=spec.pixscale).array
    truth /= truth.sum()
    sw = model.meta["weight_sigma"]
    et, tt = px.weighted_shape(truth[None], sw)
    em, tm = px.weighted_shape(img, sw)
    de = em - et
    dt = tm / tt - 1
    print(f"pixel model - truth: de = {de.mean(0)}, dT/T = {dt.mean():.2e}; reserved stars "
          f"<de> = ({model.meta['de1']:.1e}, {model.meta['de2']:.1e}) +- {model.meta['ede1']:.1e}")
    assert np.abs(de.mean(0)).max() < 1e-3
    assert abs(dt.mean()) < 3e-3
    # centred: the model's weighted centroid on the middle pixel
    n = img.shape[-1]
    off = np.arange(n) - n // 2
    w = np.exp(-0.5 * (off[:, None] ** 2 + off[None, :] ** 2) / sw**2)
    assert abs((img[0] * w * off[None, :]).sum() / (img[0] * w).sum()) < 0.02
    # the reserved stars' residuals are consistent with the model (noise)
    assert abs(model.meta["de1"]) < 4 * model.meta["ede1"] + 1e-4


def test_the_model_is_centred_everywhere_whatever_the_stars_start_from(field):
    """A shift of the model that varies across the field, with the same shift of
    the stars' registered centres, fits the stars as well as none: the fit
    alone cannot fix it.  Started from centres off by up to 0.3 pixel at the
    corners, the model must still be centred at every position and the stars
    registered at their measured centroids (without the constraint the model
    kept the start's -0.15 pixel at the corners)."""
    image, shapes, _, _ = field
    norm = Normalisation.for_image(image.shape)
    u, v = norm(shapes["x"], shapes["y"])
    x = shapes["x"] + 0.15 * (u**2 + v**2)
    y = shapes["y"] - 0.1 * u * v
    model, pf = px.fit(image, x, y, norm, px.PixelConfig(side=25, order=2),
                       rh=float(np.median(shapes["rh"])), rng=np.random.default_rng(0))
    n = image.shape[0]
    img = model.image(np.array([40.0, n / 2, n - 40, 40, n - 40]),
                      np.array([40.0, n / 2, n - 40, n - 40, 40]))
    off = np.arange(img.shape[-1]) - img.shape[-1] // 2
    sw = model.meta["weight_sigma"]
    w = np.exp(-0.5 * (off[:, None] ** 2 + off[None, :] ** 2) / sw**2)
    cx = (img * w * off[None, :]).sum(axis=(1, 2)) / (img * w).sum(axis=(1, 2))
    cy = (img * w * off[:, None]).sum(axis=(1, 2)) / (img * w).sum(axis=(1, 2))
    assert np.abs(cx).max() < 1e-3 and np.abs(cy).max() < 1e-3
    # the registered centres, against the stars' measured centroids (noise 4 ADU)
    ex = pf.dx - (shapes["x"] - 1 - np.rint(x - 1))
    ey = pf.dy - (shapes["y"] - 1 - np.rint(y - 1))
    fitted = pf.role == px.FITTED
    assert abs(np.median(ex[fitted])) < 3e-3 and abs(np.median(ey[fitted])) < 3e-3
    assert np.percentile(np.hypot(ex, ey)[fitted], 75) < 0.02


def test_a_field_with_almost_no_noise_is_fitted_as_well_as_a_noisy_one():
    """Noise 0.05 ADU with the galaxies' light all around: without the
    model-accuracy floor of the pixel variances the wings outweighed the core
    by hundreds, some stars' fitted fluxes came out 30-50 % low, and the model
    was off by 1e-2 in ellipticity and 8e-2 in size; the issue asks 3e-4 and
    1e-3 everywhere."""
    psf = gf.kolmogorov()
    spec = gf.FieldSpec(n=640, npairs=80, nstars=60, psf=psf, seed=5001, noise=0.05, cell=30,
                        gal_mag=(20.5, 24.0), bulge_fraction=0.3)
    image, _, truth = gf.render(spec)
    st = truth[truth["is_star"]]
    shapes = measure(image, st["x"], st["y"], 2.0, MeasureConfig())
    model, pf = px.fit(image, shapes["x"], shapes["y"], Normalisation.for_image(image.shape),
                       px.PixelConfig(), gain=1.0, rh=float(np.median(shapes["rh"])),
                       rng=np.random.default_rng(0))
    g = np.linspace(40, 600, 4)
    x, y = np.meshgrid(g, g)
    sw = model.meta["weight_sigma"]
    e, t = px.weighted_shape(model.image(x.ravel(), y.ravel()), sw)
    true = psf.drawImage(nx=model.side, ny=model.side, scale=spec.pixscale).array
    et, tt = px.weighted_shape(true[None] / true.sum(), sw)
    assert np.abs(e - et).max() < 3e-4
    assert np.abs(t / tt - 1).max() < 1e-3
    # the fluxes within the model's square: the light outside it is ~1 %
    assert np.all(np.abs(pf.flux[pf.role == px.FITTED] / st["flux"][pf.role == px.FITTED] - 1)
                  < 0.03)


def test_star_image_draws_the_stars_where_they_are(field):
    """The fitted stars drawn by the model (core moved to each fitted centre,
    wings continued) remove the stars' light from the image: within 3 pixels
    of each centre the residual is < 1 % of the peak, and a wrong sub-pixel
    centre (the shift's sign turned) leaves ten times more."""
    image, shapes, _, spec = field
    model, pf = px.fit(image, shapes["x"], shapes["y"], Normalisation.for_image(image.shape),
                       px.PixelConfig(), rh=float(np.median(shapes["rh"])),
                       rng=np.random.default_rng(0))
    use = pf.role == px.FITTED
    x, y = shapes["x"][use], shapes["y"][use]
    args = (image.shape, model, x, y, pf.flux[use])
    drawn = px.star_image(*args, pf.dx[use], pf.dy[use])
    wrong = px.star_image(*args, -pf.dx[use], -pf.dy[use])
    ix, iy = np.rint(x - 1).astype(int), np.rint(y - 1).astype(int)
    off = np.arange(-3, 4)
    yy, xx = iy[:, None, None] + off[None, :, None], ix[:, None, None] + off[None, None, :]
    data = image[yy, xx] - spec.sky
    peak = data.max(axis=(1, 2))
    res = np.abs(data - drawn[yy, xx]).max(axis=(1, 2)) / peak
    res_wrong = np.abs(data - wrong[yy, xx]).max(axis=(1, 2)) / peak
    bright = pf.flux[use] > np.median(pf.flux[use])      # above the noise
    assert np.median(res[bright]) < 0.01
    assert np.median(res_wrong[bright]) > 10 * np.median(res[bright])
    # nothing is drawn where there is no star
    assert drawn[:5, :5].max() < 1e-3 * peak.min()


def test_too_few_stars_is_an_input_error(field):
    image, shapes, _, _ = field
    with pytest.raises(px.InputError, match="clean stars"):
        px.fit(image, shapes["x"][:4], shapes["y"][:4], Normalisation.for_image(image.shape),
               px.PixelConfig(order=2))


def test_fit_pixels_is_weighted_least_squares_and_survives_empty_pixels():
    """Each pixel's polynomial is its weighted least-squares fit; a pixel no star
    weights, or fewer stars than terms, gets the minimum-norm solution, not an error."""
    rng = np.random.default_rng(3)
    n, t, p = 30, 6, 5
    a = np.column_stack([np.ones(n), rng.uniform(-1, 1, (n, t - 1))])
    r = rng.normal(size=(n, p))
    w = rng.uniform(0.5, 2.0, (n, p))
    w[:, 3] = 0.0                       # clipped in every star
    w[4:, 4] = 0.0                      # 4 stars for 6 terms
    c = px._fit_pixels(r, w, a)
    assert c.shape == (t, p) and np.isfinite(c).all()
    for k in range(3):
        sw = np.sqrt(w[:, k])
        ref = np.linalg.lstsq(a * sw[:, None], r[:, k] * sw, rcond=None)[0]
        np.testing.assert_allclose(c[:, k], ref, rtol=1e-8, atol=1e-10)
    np.testing.assert_array_equal(c[:, 3], 0.0)
    sw = np.sqrt(w[:4, 4])
    ref = np.linalg.lstsq(a[:4] * sw[:, None], r[:4, 4] * sw, rcond=None)[0]  # minimum norm
    np.testing.assert_allclose(c[:, 4], ref, rtol=1e-6, atol=1e-8)


def test_clip_pixels_cuts_outliers_not_the_models_misfit():
    """A pixel that deviates in one star (a neighbour, a cosmic ray) loses its weight
    there; one that deviates in most stars is the model's misfit and keeps it."""
    res = np.zeros((10, 3, 3))
    res[2, 0, 0] = 9.0                  # one star's outlier
    res[:, 1, 1] = 8.0                  # every star: the model is wrong there
    res[:6, 2, 2] = 7.0                 # 6 of 8 fitted stars
    fitted = np.ones(10, bool)
    fitted[8:] = False
    w = px._clip_pixels(res, fitted, 5.0, nmin=3)
    assert w[2, 0, 0] == 0 and w[:, 0, 0].sum() == 9
    np.testing.assert_array_equal(w[:, 1, 1], 1.0)
    np.testing.assert_array_equal(w[:, 2, 2], 1.0)
    w = px._clip_pixels(res[:, :1, :1], fitted, 5.0, nmin=8)    # 7 of 8 left < nmin
    np.testing.assert_array_equal(w, 1.0)


def test_fit_survives_a_clip_that_would_empty_pixels(field):
    """A pixel clip far below the noise (as the bright cores of an aberrated PSF are
    clipped by a model that does not yet fit them) used to leave pixels without stars
    (a singular system: exit 1 on 3 of the 560 fields of the paper's grid); the model
    is now as good as with the default clip."""
    image, shapes, psf, spec = field
    norm = Normalisation.for_image(image.shape)
    model, pf = px.fit(image, shapes["x"], shapes["y"], norm,
                       px.PixelConfig(side=25, order=1, pixel_clip=0.05),
                       rh=float(np.median(shapes["rh"])), rng=np.random.default_rng(0))
    truth = psf.drawImage(nx=25, ny=25, scale=spec.pixscale).array
    truth /= truth.sum()
    x, y = shapes["x"][pf.role == px.RESERVED], shapes["y"][pf.role == px.RESERVED]
    img = model.image(x, y)
    sw = model.meta["weight_sigma"]
    et, tt = px.weighted_shape(truth[None], sw)
    em, tm = px.weighted_shape(img, sw)
    assert np.isfinite(img).all()
    assert np.abs((em - et).mean(0)).max() < 1e-3
    assert abs((tm / tt - 1).mean()) < 3e-3


def test_a_bright_impostor_among_the_stars_is_rejected(field):
    """A blend the star locus let through (here a binary of 20 x a star's flux, its
    two components 2 pixels apart) deviates by a few per cent per pixel, below the
    pixel clip, but as the brightest object it used to dominate the polynomial near
    it (psf3/s6/2 of the paper's grid: the model 25 % too large in a corner, the
    target PSF 4 x too wide).  Its weighted shape gives it away."""
    image, shapes, psf, spec = field
    image = image.copy()
    x, y = shapes["x"].copy(), shapes["y"].copy()
    k = int(np.argmin(np.hypot(x - 1, y - 1)))       # the star nearest a corner
    flux = 20 * np.median(shapes["flux"])
    pair = galsim.Add([psf.shift(-0.2, 0.0), psf.shift(0.2, 0.0)]).withFlux(flux)
    ix, iy = int(round(x[k])), int(round(y[k]))
    stamp = pair.drawImage(nx=41, ny=41, scale=spec.pixscale,
                           offset=galsim.PositionD(x[k] - ix, y[k] - iy)).array
    image[iy - 21:iy + 20, ix - 21:ix + 20] += stamp
    norm = Normalisation.for_image(image.shape)
    model, pf = px.fit(image, x, y, norm, px.PixelConfig(side=25, order=1, reserve=0.0),
                       rh=float(np.median(shapes["rh"])), rng=np.random.default_rng(0))
    assert pf.role[k] == px.REJECTED
    truth = psf.drawImage(nx=25, ny=25, scale=spec.pixscale).array
    sw = model.meta["weight_sigma"]
    et, tt = px.weighted_shape(truth[None] / truth.sum(), sw)
    em, tm = px.weighted_shape(model.image(x[k], y[k]), sw)
    assert abs(tm[0] / tt[0] - 1) < 3e-3
    assert np.abs(em[0] - et[0]).max() < 1e-3


def test_the_order_is_lowered_until_every_term_has_its_stars(field):
    """--pix-order is the highest order: with fewer than 8 fitted stars per term the
    polynomial is lowered (30 stars: order 1, 3 terms; all 70: order 2, 6 terms)."""
    image, shapes, psf, spec = field
    norm = Normalisation.for_image(image.shape)
    rh = float(np.median(shapes["rh"]))
    cfg = px.PixelConfig(side=25, order=2, reserve=0.0)
    few, _ = px.fit(image, shapes["x"][:30], shapes["y"][:30], norm, cfg, rh=rh)
    many, pf = px.fit(image, shapes["x"], shapes["y"], norm, cfg, rh=rh)
    assert (pf.role != px.UNUSED).sum() >= 8 * 6
    assert few.order == 1 and len(few.terms) == 3
    assert many.order == 2 and len(many.terms) == 6


def _star_field(psf, noise, flux=(2e4, 1e5), n=768, seed=2):
    """Stars of ``psf`` on a 128-pixel grid, sky 300 ADU: image, 0-based x, y, fluxes."""
    rng = np.random.default_rng(seed)
    img = galsim.ImageF(n, n, scale=0.2)
    xy = np.array([(x, y) for x in range(128, n - 127, 128) for y in range(128, n - 127, 128)],
                  float) + rng.uniform(-0.5, 0.5, (1, 2))
    f = rng.uniform(*flux, len(xy))
    for (x, y), fl in zip(xy, f):
        gf._draw(img, psf.withFlux(fl), x, y, 0.1 * noise)
    return img.array + 300.0 + rng.normal(0.0, noise, (n, n)), xy[:, 0] - 1, xy[:, 1] - 1, f


@pytest.mark.parametrize("optics", [False, True])
def test_stacked_wings_follow_the_stars_beyond_the_model(optics):
    """The wings beyond a 25-pixel model, fitted to the stars' own light out to
    62 px, are the true PSF's to 10 % at 16-32 px for Kolmogorov seeing, 15 %
    with optics (one power law cannot follow its turn from seeing's r^-11/3
    to diffraction's r^-3); the extrapolation of the model's outer third
    gave 0.65-0.88 and 0.47-0.81 of them."""
    from ksb.bench.bias import OPTICS

    psf = gf.kolmogorov(optics=OPTICS if optics else None)
    img, x, y, f = _star_field(psf, 0.05)
    wf = px.stacked_wings(img, x, y, f, 12.5, 62.5)
    big = psf.drawImage(galsim.ImageD(161, 161, scale=0.2)).array
    off = np.arange(161) - 80
    r = np.hypot(off[:, None], off[None, :])
    model = big[80 - 12:80 + 13, 80 - 12:80 + 13]
    old = px.wing_fit(model / model.sum())
    for rr in (16, 24, 32):
        true = big[np.abs(r - rr) < 0.5].mean()
        assert wf.amp * rr ** -wf.slope == pytest.approx(true, rel=0.15 if optics else 0.1), rr
    # the extrapolation this replaces, 10 % off or more beyond 24 px
    assert old[0] * 32.0 ** -old[1] < 0.9 * big[np.abs(r - 32) < 0.5].mean()


def test_stacked_wings_undetected_fall_back_to_the_extrapolation():
    """Faint stars in 4 ADU of noise: the wings are not detected, the law is
    NaN and the model's own extrapolation continues it (wing_image)."""
    img, x, y, f = _star_field(gf.kolmogorov(), 4.0, flux=(2e3, 5e3))
    wf = px.stacked_wings(img, x, y, f, 12.5, 62.5)
    law = (wf.amp, wf.slope)
    assert np.isnan(law).all()
    off = np.arange(25) - 12
    model = 3e-3 * np.maximum(np.hypot(off[:, None], off[None, :]), 0.5) ** -3.6
    np.testing.assert_array_equal(px.wing_image(model, 61, law), px.wing_image(model, 61))
