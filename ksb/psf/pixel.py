"""A pixel-level PSF model: the PSF image itself, varying across the field.

Beside KSB's q* and P*sh/P*sm (:mod:`ksb.psf.model`), which describe the PSF
only through its effect on weighted moments, metacalibration
(:mod:`ksb.metacal`) needs the PSF as an image to deconvolve by.  This is
the model PSFEx (Bertin 2011) and PIFF's PixelGrid (Jarvis et al. 2021)
fit: a small image of side ``side`` (odd, the pixel response included, unit
sum, centred on its middle pixel) whose every pixel is a polynomial of
order ``order`` in the normalised position (u, v) of :mod:`ksb.psf.model`::

    P(x, y)[i, j] = sum_t C_t[i, j] u^a_t v^b_t,

fitted by linear least squares to the selected stars:

1. each star's stamp is cut around its centroid, sky-subtracted, and
   shifted so that its centre falls on the stamp's middle pixel (exact
   sub-pixel shift of the band-limited image by a Fourier phase, on a
   stamp ``pad`` pixels larger than the model, cropped after);
2. each star is normalised by its flux; its pixels are weighted by
   flux^2 / (sigma_sky^2 + model / gain);
3. every pixel's polynomial is an independent weighted least-squares fit
   over the stars (one small normal system per pixel, all at once);
4. the model is re-centred (its weighted centroid at the field centre is
   put on the middle pixel: the centre is otherwise only as good as the
   stars' measured centroids), and each star's flux and centre are refitted
   to it (a linear fit of f, f dx, f dy with the model's gradient);
   pixels deviating by more than ``pixel_clip`` sigma (a neighbour's light,
   a cosmic ray) get zero weight unless they deviate in most stars (then
   the model is what is wrong there), and stars whose reduced chi^2 lies more
   than ``clip`` robust sigma above the median, or whose weighted ellipticity
   or size lies more than ``clip`` robust sigma from the model's (and, before
   the first fit, from the stars' median), are rejected; steps 1-4 are
   repeated ``niter`` times.

A fraction ``reserve`` of the stars (chosen at random with the seed) is
never fitted: on those the model's flux and centre are fitted, and the
model's weighted ellipticity and size are compared with the star's
(:func:`validate`) -- the residuals that bound the additive shear bias of
a PSF model error, c ~ (T_psf / T_gal) de (Paulin-Henriksson et al. 2008).
"""

from dataclasses import dataclass

import numpy as np

from ..config import Config, param
from ..errors import ConfigError, InputError
from ..moments import weighted_moments
from ..sky import MAD_TO_SIGMA, clipped_stats
from ..stamps import BAD, OFF_IMAGE, SATURATED, PaddedImage, annulus_offsets
from .model import design_matrix, poly_terms

#: fitted stars per polynomial term below which the order is lowered
STARS_PER_TERM = 8

#: role of a star in the fit (column ``role`` of the PIXSTARS table)
UNUSED, FITTED, RESERVED, REJECTED = 0, 1, 2, 3


@dataclass(frozen=True)
class PixelConfig(Config):
    """Parameters of the pixel PSF model (ksb-psffit's --pix-* options)."""

    side: int = param(None, "pix", "side of the pixel PSF model (odd); default: 12 r_h of the "
                      "stellar locus, odd, within 15..41", ge=5, le=101, name="pix_side")
    order: int = param(2, "", "order of the polynomial in (x, y) of every model pixel "
                       f"(PSFEx: 2); lowered until every term has {STARS_PER_TERM} fitted "
                       "stars", ge=0, le=4, name="pix_order")
    reserve: float = param(0.2, "", "fraction of the stars reserved for validation (not "
                           "fitted)", ge=0.0, lt=0.9, name="pix_reserve")
    clip: float = param(4.0, "sigma", "reject stars whose reduced chi^2 lies more than this "
                        "many robust sigma above the median, or whose weighted ellipticity "
                        "or size lies this many from the model's (blends, galaxies; "
                        "0 = none)", ge=0.0,
                        le=100.0, name="pix_clip")
    sky_width: float = param(12.0, "pix", "width of the sky annulus of the stars, which starts "
                             "outside the star's stamp (the PSF's wings bias a closer one)",
                             ge=2.0, le=1000.0, name="pix_sky_width")
    sky_inner: float = 0.0
    pixel_clip: float = 5.0    # pixels deviating by more than this many sigma get no weight
    # the model's accuracy per pixel, a fraction of the star's peak (a variance floor;
    # PSFEx's PSF_ACCURACY is the same idea per pixel value): 1e-3, about what the wings
    # hold (~1e-4 of the flux); at 4 ADU of noise it changes the fit by less than its noise
    accuracy: float = 1e-3
    niter: int = 3             # register / fit / re-centre rounds
    pad: int = 6               # stamp margin for the sub-pixel shift

    def check(self):
        if self.side is not None and self.side % 2 == 0:
            raise ConfigError(f"{self.side} must be odd", "pix_side")


@dataclass
class PixelPSF:
    """The fitted pixel PSF model.

    Attributes
    ----------
    coef : ndarray (nterm, side, side)
        Coefficient images C_t.
    terms : list of (a, b)
        Exponents of u^a v^b, in the order of ``coef``.
    norm : ksb.psf.model.Normalisation
        x, y (1-based) -> u, v.
    meta : dict
        Diagnostics (counts, reserved-star residuals).
    """

    coef: np.ndarray
    terms: list
    norm: object
    meta: dict

    @property
    def side(self):
        return self.coef.shape[-1]

    @property
    def order(self):
        return max((a + b for a, b in self.terms), default=0)

    def centre_image(self):
        """The model at u = v = 0 (the field centre), unit sum."""
        c = self.coef[self.terms.index((0, 0))]
        return c / c.sum()

    def wings(self, n):
        """Extrapolated wings beyond the model on an n x n grid (:func:`wing_image`),
        for unit total flux of the model at the field centre."""
        return wing_image(self.centre_image(), n, self.wing_law)

    @property
    def wing_law(self):
        """(A, alpha) of the stars' own wings (:func:`stacked_wings`), or None."""
        law = (self.meta.get("wing_amp", np.nan), self.meta.get("wing_slope", np.nan))
        return law if usable_law(law) else None

    def image(self, x, y):
        """PSF images (N, side, side) at 1-based (x, y): unit sum, centred."""
        u, v = self.norm(np.atleast_1d(x), np.atleast_1d(y))
        img = np.einsum("nt,tij->nij", design_matrix(u, v, self.terms), self.coef)
        return img / img.sum(axis=(1, 2), keepdims=True)


def psf_image(model, x, y):
    """The pixel PSF of a :class:`ksb.psf.model.PSFModel` at 1-based (x, y).

    Returns (N, side, side) images with unit sum, pixel response included,
    centred on the middle pixel.  Raises InputError if the model has none.
    """
    if getattr(model, "pixel", None) is None:
        raise InputError("PSF model has no pixel PSF (HDU PSFPIX); rerun ksb-psffit", "PSFMODEL")
    return model.pixel.image(x, y)


def default_side(rh):
    """12 r_h rounded to an odd side within 15..41."""
    s = int(np.ceil(12.0 * rh)) if np.isfinite(rh) else 25
    s = min(max(s, 15), 41)
    return s + (s % 2 == 0)


def shift_stamps(stamps, dx, dy):
    """Stamps (N, n, n) resampled so that content at (c + dx, c + dy) moves to c.

    An exact shift of band-limited images (a Fourier phase); the stamps are
    periodic in the transform, so cut them larger than needed and crop.
    """
    from .. import fft as sfft  # scipy's pocketfft without importing scipy.fft (0.3-0.7 s)

    n = stamps.shape[-1]
    ky = 2.0 * np.pi * np.fft.fftfreq(n)[:, None]
    kx = 2.0 * np.pi * np.fft.rfftfreq(n)[None, :]
    ph = np.exp(1j * (kx[None] * np.asarray(dx)[:, None, None]
                      + ky[None] * np.asarray(dy)[:, None, None]))
    if n % 2 == 0:  # the Nyquist column has no defined sub-pixel phase
        ph[:, :, -1] = 1.0
        ph[:, n // 2, :] = 1.0
    return sfft.irfft2(sfft.rfft2(stamps) * ph, s=(n, n))


def _crop(stamps, side):
    n = stamps.shape[-1]
    lo = n // 2 - side // 2
    return stamps[..., lo:lo + side, lo:lo + side]


def _gradient(img):
    """d/dx and d/dy of band-limited images (N, n, n), by FFT."""
    from .. import fft as sfft

    n = img.shape[-1]
    ky = 2.0 * np.pi * np.fft.fftfreq(n)[:, None]
    kx = 2.0 * np.pi * np.fft.rfftfreq(n)[None, :]
    f = sfft.rfft2(img)
    if n % 2 == 0:
        f[..., n // 2, :] = 0.0
        f[..., -1] = 0.0
    return sfft.irfft2(1j * kx * f, s=(n, n)), sfft.irfft2(1j * ky * f, s=(n, n))


def weighted_shape(img, sigma, iters=30):
    """Weighted ellipticity chi and size T = Tr Q / M00 of images (N, m, m).

    Gaussian weight of ``sigma`` about each image's weighted centroid
    (iterated from the middle pixel), so that the comparison of a star with
    the model (:func:`validate`) does not depend on where either is centred.
    """
    n, m = img.shape[0], img.shape[-1]
    off = np.arange(m, dtype=float) - m // 2
    sig = np.full(n, float(sigma))
    hb = np.full(n, 10.0 * sigma)
    cx = np.zeros(n)
    cy = np.zeros(n)
    for _ in range(iters):
        mom = weighted_moments(img, off[None, :] - cx[:, None], off[None, :] - cy[:, None],
                               sig, hb, order=2)
        with np.errstate(divide="ignore", invalid="ignore"):
            sx, sy = mom[:, 1, 0] / mom[:, 0, 0], mom[:, 0, 1] / mom[:, 0, 0]
        step = np.nan_to_num(np.hypot(sx, sy))
        cx += np.clip(np.nan_to_num(sx), -1, 1)
        cy += np.clip(np.nan_to_num(sy), -1, 1)
        if step.max() < 1e-9:
            break
    q11, q12, q22, m00 = mom[:, 2, 0], mom[:, 1, 1], mom[:, 0, 2], mom[:, 0, 0]
    tr = q11 + q22
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.stack([(q11 - q22) / tr, 2.0 * q12 / tr], axis=1), tr / m00


def _recentre(coef, terms, sigma):
    """Centre the model at every position of the field.

    The constant term (the model at u = v = 0) is shifted to its weighted
    centroid (Gaussian weight of ``sigma``).  A shift of the model that
    varies across the field, d(u, v), fits the stars as well as no shift
    once their registered centres move by the same d (to first order): the
    fit cannot fix it, and the registration drifts along it (0.06-0.1 pixel
    at the corners of a field of constant PSF, after the second round).  So
    every other term loses the part along the gradient of the constant term
    that carries its weighted first moments, c_t -= a_t dm/dx + b_t dm/dy
    with a_t, b_t such that its weighted first moments about the middle
    vanish: those of the model, linear in the terms, then vanish at every
    (u, v), and its weighted centroid is the middle pixel everywhere.
    """
    k0 = terms.index((0, 0))
    centre = coef[k0]
    m0 = centre / centre.sum()
    n = m0.shape[-1]
    off = np.arange(n, dtype=float) - n // 2
    dx = dy = 0.0
    for _ in range(10):   # the weighted centroid, iterated
        w = np.exp(-0.5 * (((off - dy) ** 2)[:, None] + ((off - dx) ** 2)[None, :]) / sigma**2)
        s = (m0 * w).sum()
        sx = (m0 * w * (off - dx)[None, :]).sum() / s
        sy = (m0 * w * (off - dy)[:, None]).sum() / s
        dx, dy = dx + sx, dy + sy
        if abs(sx) + abs(sy) < 1e-8:
            break
    shifted = shift_stamps(coef, np.full(len(coef), dx), np.full(len(coef), dy))
    w = np.exp(-0.5 * (off[:, None] ** 2 + off[None, :] ** 2) / sigma**2)
    wx, wy = w * off[None, :], w * off[:, None]
    gx, gy = (g[0] for g in _gradient(shifted[k0][None]))
    # first moments of the gradients (2 x 2) and of each term (T x 2)
    mg = np.array([[(wx * gx).sum(), (wx * gy).sum()], [(wy * gx).sum(), (wy * gy).sum()]])
    mt = np.stack([(shifted * wx).sum(axis=(1, 2)), (shifted * wy).sum(axis=(1, 2))], axis=1)
    ab = np.linalg.solve(mg, mt.T).T
    ab[k0] = 0.0
    shifted = shifted - ab[:, 0, None, None] * gx - ab[:, 1, None, None] * gy
    return shifted, (dx, dy)


def _fit_pixels(r, w, a):
    """Per-pixel weighted least squares: r (N, P) ~ a (N, T) @ c (T, P).

    A pixel whose stars cannot fix all T terms (fewer weighted stars than
    terms, or stars placed so that the design is degenerate) gets the
    minimum-norm solution of its normal system instead of an error.
    """
    # normal matrices per pixel: sum_j w_jp a_jt a_js
    ata = np.einsum("jp,jt,js->pts", w, a, a)
    atb = np.einsum("jp,jt,jp->pt", w, a, r)
    ridge = 1e-12 * np.trace(ata, axis1=1, axis2=2)[:, None, None] * np.eye(a.shape[1])
    m = ata + ridge
    short = (w > 0).sum(axis=0) < a.shape[1]
    c = np.empty(atb.shape)
    try:
        c[~short] = np.linalg.solve(m[~short], atb[~short][..., None])[..., 0]
    except np.linalg.LinAlgError:
        short[:] = True
    if short.any():
        c[short] = np.einsum("pts,ps->pt", np.linalg.pinv(m[short], rcond=1e-10,
                                                          hermitian=True), atb[short])
    return c.T


def _clip_pixels(res, fitted, nsigma, nmin):
    """Zero weight for the pixels of a star that deviate by more than nsigma.

    A neighbour's light or a cosmic ray hits a few stars at a pixel; a pixel
    that deviates in most of the fitted stars (or would keep fewer than nmin
    of them) is the model's own misfit there -- the core of bright stars
    under a strongly aberrated PSF after the first round -- and keeps its
    weight in every star, so that each pixel stays fitted by enough stars.
    """
    pixw = (np.abs(res) <= nsigma).astype(float)
    kept = pixw[fitted].sum(axis=0)
    nfit = int(np.count_nonzero(fitted))
    pixw[:, (kept < 0.5 * nfit) | (kept < min(nmin, nfit))] = 1.0
    return pixw


def _shape_outliers(e, t, e_ref, t_ref, snr, cur, nsigma, floor=1e-4):
    """Stars of ``cur`` whose weighted shape is far from the reference.

    A star whose ellipticity (either component) or relative size T / T_ref - 1
    is an outlier is not a clean star: a blend, a galaxy or a binary that the
    locus let through.  Its pixels deviate by a few per cent each, below the
    pixel clip, so neither the pixel clip nor the clipped chi^2 sees it,
    while as a bright object it can dominate the polynomial where it lies
    (psf3/s6/2 of the paper's grid: one such object of 17 x the median flux
    made the model 25 % too large in its corner).  An outlier lies more than
    ``nsigma`` robust sigma (MAD over ``cur``) from the median both in the
    deviation itself (at least ``floor``) and in the deviation times the
    star's S/N: faint stars scatter by their noise, bright ones by the
    model's misfit, and neither alone is an impostor.
    """
    dev = np.column_stack([e - e_ref, t / t_ref - 1.0])
    out = np.zeros(len(e), dtype=bool)
    good = cur & np.isfinite(dev).all(axis=1) & np.isfinite(snr)
    if good.sum() < 3:
        return out
    far = np.ones_like(dev, dtype=bool)
    for d, fl in ((dev, floor), (dev * snr[:, None], 0.0)):
        med = np.median(d[good], axis=0)
        mad = MAD_TO_SIGMA * np.median(np.abs(d[good] - med), axis=0)
        with np.errstate(invalid="ignore"):
            far &= np.abs(d - med) > nsigma * np.maximum(mad, fl)
    return cur & (far.any(axis=1) | ~good)


def _flux_shift(stamps, model, var):
    """Linear fit stamps ~ f M - f d . grad M per star: flux f and residual shift d."""
    gx, gy = _gradient(model)
    basis = np.stack([model, gx, gy], axis=1).reshape(len(model), 3, -1)
    wt = 1.0 / var.reshape(len(model), -1)
    ata = np.einsum("nkp,nlp,np->nkl", basis, basis, wt)
    atb = np.einsum("nkp,np,np->nk", basis, stamps.reshape(len(model), -1), wt)
    with np.errstate(invalid="ignore", divide="ignore"):
        sol = np.linalg.solve(ata + 1e-30 * np.eye(3), atb[..., None])[..., 0]
        f = sol[:, 0]
        return f, -sol[:, 1] / f, -sol[:, 2] / f


@dataclass
class PixelFit:
    """What :func:`fit` returns besides the model: per star, in input order."""

    role: np.ndarray       # UNUSED / FITTED / RESERVED / REJECTED
    flux: np.ndarray       # fitted flux
    dx: np.ndarray         # fitted centre - pixel centre nearest the centroid (pix)
    dy: np.ndarray
    chi2: np.ndarray       # reduced chi^2 of star - f model
    e_star: np.ndarray     # (N, 2) weighted chi of the star
    e_model: np.ndarray    # (N, 2) of the model at the star
    t_star: np.ndarray     # weighted size Tr Q / M00 of the star (pix^2)
    t_model: np.ndarray
    residual: np.ndarray   # (side, side) mean normalised residual of the fitted stars


def star_sky(padded, ix, iy, r_in, width, max_pixels=512):
    """Clipped sky level and sigma in the annulus r_in .. r_in + width of each star."""
    off = annulus_offsets(r_in, r_in + width, max_pixels)
    level, sigma, _ = clipped_stats(padded.pixels(ix, iy, off))
    return level, sigma


def radial_profile(img, r_min, r_max):
    """Azimuthal mean of an image about its middle pixel, from r_min to r_max.

    The pixels with r_min <= r <= r_max in bins of the nearest whole radius;
    each bin at the mean radius of its pixels (the end bins are half full).
    Returns (r, profile, count), indexed by the whole radius (empty bins: 0).
    """
    m = img.shape[-1]
    off = np.arange(m, dtype=float) - m // 2
    r = np.hypot(off[:, None], off[None, :])
    sel = (r >= r_min) & (r <= r_max)
    bins = np.round(r[sel]).astype(int)
    count = np.bincount(bins)
    prof = np.bincount(bins, weights=img[sel]) / np.maximum(count, 1)
    rr = np.bincount(bins, weights=r[sel]) / np.maximum(count, 1)
    return rr, prof, count


def usable_law(law):
    """Whether (A, alpha) is a power law to continue the model by (finite, A > 0)."""
    return law is not None and bool(np.all(np.isfinite(law))) and law[0] > 0


def wing_fit(model):
    """Power-law wings I = A r^-alpha fitted to a PSF image's outer third.

    The azimuthally averaged profile of ``model`` (side m) between m / 3
    and m / 2 (Kolmogorov seeing has alpha = 11/3, diffraction 3).
    Returns (A, alpha); A = 0 if the profile does not fall off like wings.
    """
    m = model.shape[-1]
    rr, prof, count = radial_profile(model, m / 3.0, m // 2)
    use = (count > 0) & (prof > 0) & (rr > 0)
    if use.sum() < 3:
        return 0.0, 0.0
    slope, lna = np.polyfit(np.log(rr[use]), np.log(prof[use]), 1)
    if not -slope > 2.05:
        return 0.0, 0.0
    return float(np.exp(lna)), float(-slope)


def wing_level(model, r1, r2):
    """Mean of a unit-flux PSF's extrapolated wings (:func:`wing_fit`) over r1..r2."""
    a, alpha = wing_fit(model)
    if a == 0.0:
        return 0.0
    # mean of A r^-alpha over the annulus: 2 A (r1^(2-a) - r2^(2-a)) / ((a - 2)(r2^2 - r1^2))
    return float(2.0 * a * (r1 ** (2 - alpha) - r2 ** (2 - alpha))
                 / ((alpha - 2.0) * (r2 * r2 - r1 * r1)))


def wing_image(model, n, law=None):
    """The wings A r^-alpha on an n x n grid (centre n // 2), outside the model.

    Zero on the model's own m x m square: added to the model embedded in a
    larger stamp, it continues the PSF's wings that the model's finite size
    cuts off (a Kolmogorov PSF holds a few per cent of its light beyond
    3.5 FWHM; a deconvolution by the cut PSF leaves a faint ring around
    every object).  ``law`` = (A, alpha) for unit flux, as fitted to the
    stars (:func:`stacked_wings`); default, or if not finite: extrapolated
    from the model's outer third (:func:`wing_fit`).
    """
    a, alpha = law if usable_law(law) else wing_fit(model)
    m = model.shape[-1]
    out = np.zeros((n, n))
    if a == 0.0 or n <= m:
        return out
    off = np.arange(n, dtype=float) - n // 2
    r = np.hypot(off[:, None], off[None, :])
    inside = (np.abs(off)[:, None] <= m // 2) & (np.abs(off)[None, :] <= m // 2)
    return np.where(inside, 0.0, a * np.maximum(r, 1.0) ** -alpha)


@dataclass
class WingFit:
    """The stars' wings beyond the model (:func:`stacked_wings`)."""

    amp: float           # A of A r^-alpha, per unit flux (NaN: not detected)
    slope: float         # alpha
    r: np.ndarray        # the rings' radii (pix)
    q: np.ndarray        # the wing per unit flux in each ring (pix^-2)
    err: np.ndarray      # its error


def stacked_wings(image, x, y, flux, r1, r2, mask=None, nbins=10, iters=3):
    """Power-law wings A r^-alpha (unit flux) fitted to the stars' own light, r1..r2.

    The model's square holds the PSF out to r1 = side / 2; beyond it its
    wings were extrapolated from the square's outer third, where neither
    seeing (r^-11/3) nor diffraction (r^-3) has reached its asymptote: the
    extrapolation fell to 0.74 (Kolmogorov) and 0.57 (Kolmogorov x optics)
    of the true wings at 32 px.  Here the stars themselves are measured out
    to r2: each star's median in logarithmic rings (robust to a neighbour
    in part of a ring) less its sky, the median of its outermost ring less
    the fitted wing there; the flux-weighted least-squares wing per ring
    over the stars (the same noise per star: the bright ones dominate); and
    a power law fitted in log-log to the rings where it is detected at 3
    sigma.

    Parameters
    ----------
    image : ndarray (ny, nx)
        Sky not subtracted.
    x, y : ndarray (N,)
        The stars' fitted centres, 0-based.
    flux : ndarray (N,)
        Their fitted fluxes (NaN or <= 0: not used).
    r1, r2 : float
        The fitted range of radii (pixels); the sky is the ring 0.85 r2 .. r2.
    mask : ndarray of bool, optional

    Returns
    -------
    WingFit
        amp, slope = A, alpha, NaN where fewer than three rings detect the
        wings or the slope is not that of wings (2 < alpha < 6); r, q, err:
        the rings' radii, wing per unit flux and its error (for the plot).
    """
    ok = np.isfinite(x) & np.isfinite(y) & np.isfinite(flux) & (flux > 0)
    none = np.full(0, np.nan)
    if ok.sum() < 3 or not r2 > r1 * 1.5:
        return WingFit(np.nan, np.nan, none, none, none)
    x, y, f = x[ok], y[ok], flux[ok]
    pad = int(np.ceil(r2)) + 2
    padded = PaddedImage(image, pad, mask=mask)
    ix, iy = np.rint(x).astype(np.int64), np.rint(y).astype(np.int64)
    off = annulus_offsets(r1, r2)
    vals = padded.pixels(ix, iy, off).astype(float)
    r = np.hypot(off[None, :, 0] + ix[:, None] - x[:, None],
                 off[None, :, 1] + iy[:, None] - y[:, None])
    edges = np.geomspace(r1, r2, nbins + 1)
    edges[-2] = max(edges[-2], 0.85 * r2)   # the sky ring
    rb = np.sqrt(edges[:-1] * edges[1:])
    prof = np.full((len(f), nbins), np.nan)
    for b in range(nbins):
        inb = (r >= edges[b]) & (r < edges[b + 1])
        v = np.where(inb, vals, np.nan)
        with np.errstate(all="ignore"):
            enough = inb.sum(axis=1) >= 8
            prof[enough, b] = np.nanmedian(v[enough], axis=1)
    law = (0.0, 3.0)
    for _ in range(iters):
        sky = prof[:, -1] - f * law[0] * rb[-1] ** -law[1]
        d = prof[:, :-1] - sky[:, None]               # the wings, ADU
        use = np.isfinite(d)
        fw = np.where(use, f[:, None], 0.0)
        with np.errstate(all="ignore"):
            q = np.nansum(fw * np.where(use, d, 0.0), axis=0) / np.sum(fw * fw, axis=0)
            res = np.where(use, d - f[:, None] * q[None, :], 0.0)
            err = np.sqrt(np.sum(fw * fw * res * res, axis=0)) / np.sum(fw * fw, axis=0)
        det = np.isfinite(q) & np.isfinite(err) & (q > 3.0 * err) & (err > 0)
        if det.sum() < 3:
            return WingFit(np.nan, np.nan, rb[:-1], q, err)
        wt = (q[det] / err[det]) ** 2
        slope, lna = np.polyfit(np.log(rb[:-1][det]), np.log(q[det]), 1, w=np.sqrt(wt))
        law = (float(np.exp(lna)), float(-slope))
        if not 2.0 < law[1] < 6.0:
            return WingFit(np.nan, np.nan, rb[:-1], q, err)
    return WingFit(law[0], law[1], rb[:-1], q, err)


def star_image(shape, model, x, y, flux, dx, dy, reach=64):
    """The stars as the pixel model draws them, on an image of ``shape``.

    Each star is ``flux`` times the model at its position, moved to its
    fitted centre (pixel ``round(x)`` plus ``dx, dy``, 1-based as PIXSTARS'
    x, y, pixdx, pixdy), continued by the model's extrapolated wings
    (:func:`wing_image`) out to ``reach`` pixels.  ksb-metacal subtracts it
    before it shears the galaxies: a star's light does not shear with the
    sky behind it, and a bright star's wings across a galaxy's stamp, sheared
    with the stamp, gave the calibrated estimate a response the data do not
    have (noise-free isolated fields: m up to +0.06 for the galaxies most
    contaminated, +0.006, +0.013 on average for the optics PSF).

    Parameters
    ----------
    shape : (ny, nx)
    model : PixelPSF
    x, y, flux, dx, dy : ndarray (N,)
    reach : int
        Half-side of each star's square (pixels).

    Returns
    -------
    ndarray (ny, nx) float64
    """
    out = np.zeros(shape)
    x, y = np.asarray(x, dtype=float), np.asarray(y, dtype=float)
    ok = np.isfinite(x) & np.isfinite(y) & np.isfinite(flux) & np.isfinite(dx) & np.isfinite(dy)
    if not ok.any():
        return out
    x, y, f = x[ok], y[ok], np.asarray(flux, dtype=float)[ok]
    dx, dy = np.asarray(dx, dtype=float)[ok], np.asarray(dy, dtype=float)[ok]
    side = model.side
    n = max(2 * reach + 1, side)
    pad = (n - side) // 2
    core = np.pad(model.image(x, y), ((0, 0), (pad, pad), (pad, pad)))
    # move each model from the middle pixel to its star's fitted centre
    core = shift_stamps(core, -dx, -dy)
    stamps = f[:, None, None] * (core + model.wings(n)[None])
    ix = np.rint(x - 1.0).astype(np.int64)
    iy = np.rint(y - 1.0).astype(np.int64)
    off = np.arange(n) - n // 2
    yy = np.broadcast_to(iy[:, None, None] + off[None, :, None], stamps.shape)
    xx = np.broadcast_to(ix[:, None, None] + off[None, None, :], stamps.shape)
    inside = (yy >= 0) & (yy < shape[0]) & (xx >= 0) & (xx < shape[1])
    np.add.at(out, (yy[inside], xx[inside]), stamps[inside])
    return out


def fit(image, x, y, norm, cfg=None, gain=None, rh=np.nan, mask=None, saturate=None, rng=None,
        source="stars"):
    """Fit the pixel PSF model to stars.

    Parameters
    ----------
    image : ndarray (ny, nx)
    x, y : ndarray (N,)
        Star centroids, 1-based.
    norm : ksb.psf.model.Normalisation
    cfg : PixelConfig
    gain : float, optional
        e-/ADU for the stars' Poisson noise in the weights.
    rh : float
        Stellar r_h (pixels), for the default side and the moments' weight.
    mask : ndarray of bool, optional
    saturate : float, optional
    rng : numpy.random.Generator
        Chooses the reserved stars.
    source : str
        For error messages.

    Returns
    -------
    PixelPSF, PixelFit

    Raises
    ------
    InputError
        Too few clean stars for the polynomial.
    """
    cfg = cfg or PixelConfig()
    rng = rng if rng is not None else np.random.default_rng(0)
    side = cfg.side or default_side(rh)
    terms = poly_terms(cfg.order)
    nterm = len(terms)
    n = len(x)
    big = side + 2 * cfg.pad
    half = big // 2
    x0 = np.asarray(x, dtype=float) - 1.0
    y0 = np.asarray(y, dtype=float) - 1.0
    ok = np.isfinite(x0) & np.isfinite(y0)
    ix = np.rint(np.where(ok, x0, 0.0)).astype(np.int64)
    iy = np.rint(np.where(ok, y0, 0.0)).astype(np.int64)
    r_in = float(max(half + 1, cfg.sky_inner))
    padded = PaddedImage(image, int(np.ceil(r_in + cfg.sky_width)) + 2, mask=mask,
                         saturate=saturate)
    raw, status = padded.stamps(ix, iy, half)
    # the margin may hold bad pixels: they carry no light (the crop is clean)
    raw[~np.isfinite(raw)] = 0.0
    # each star's sky from an annulus outside its stamp: the wings of the PSF
    # (r^-11/3 for Kolmogorov seeing) bias ksb-measure's closer annulus high
    # by enough to shrink the model by ~2e-3 in size
    sky, sig = star_sky(padded, ix, iy, r_in, cfg.sky_width)
    ok &= np.isfinite(sky)
    sigma_sky = float(np.nanmedian(sig)) if np.isfinite(sig).any() else np.nan
    sky = np.where(np.isfinite(sky), sky, 0.0)
    raw0 = raw
    raw = raw0 - sky[:, None, None]
    core = _crop(status, side)
    ok &= ~((core & (BAD | OFF_IMAGE | SATURATED)) != 0).any(axis=(1, 2))
    role = np.full(n, UNUSED, dtype=np.int16)
    role[ok] = FITTED
    usable = np.flatnonzero(ok)
    nres = round(cfg.reserve * len(usable))
    if nres:
        role[rng.choice(usable, size=nres, replace=False)] = RESERVED
    if (role == FITTED).sum() < nterm + 1:
        raise InputError(f"{int((role == FITTED).sum())} clean stars to fit the pixel PSF of "
                         f"order {cfg.order} (needs {nterm + 1}); lower --pix-order or "
                         "--pix-reserve", source)
    # the order the stars can hold: lowered until every term has STARS_PER_TERM
    # fitted stars.  Held by fewer, the polynomial leaves the PSF where the
    # stars thin out (the paper's PSF_5 and 6: 19-35 stars, a field corner's
    # model broadened until the target PSF came out 3 x too wide)
    order = cfg.order
    while order > 0 and (role == FITTED).sum() < STARS_PER_TERM * len(poly_terms(order)):
        order -= 1
    terms = poly_terms(order)
    nterm = len(terms)
    u, v = norm(x, y)
    a = design_matrix(u, v, terms)
    dx = np.where(ok, x0 - ix, 0.0)
    dy = np.where(ok, y0 - iy, 0.0)
    sig_w = max(np.sqrt(2.0) * rh / 1.1774, 1.0) if np.isfinite(rh) else 1.5
    var0 = float(sigma_sky) ** 2
    g = float(gain) if gain and gain > 0 else np.inf
    flux = None
    pixw = np.ones((n, side, side))

    def _variance(f, model_j):
        # each pixel's variance (ADU^2): sky, the star's Poisson noise, and
        # the model's own accuracy, cfg.accuracy of the star's peak.  Without
        # that floor a field with little noise weights the wings, where the
        # model is good only to ~1e-4 of the flux, hundreds of times above
        # the core: a star's fitted flux came out 10 x too low
        f = f[:, None, None]
        peak = model_j.max(axis=(1, 2), keepdims=True)
        return (var0 + np.clip(f * model_j, 0.0, None) / g
                + (cfg.accuracy * np.clip(f, 0.0, None) * peak) ** 2)

    def _snr(f):
        # a star's S/N within the weight: sky and its own Poisson noise
        return f / np.sqrt(4.0 * np.pi * sig_w**2 * var0 + np.clip(f, 0.0, None) / g)

    coef = None
    for it in range(cfg.niter):
        reg = _crop(shift_stamps(raw, dx, dy), side)
        if flux is None:
            flux = reg.sum(axis=(1, 2))
            model_j = np.clip(reg, 0.0, None) / np.where(flux > 0, flux, 1.0)[:, None, None]
            if cfg.clip:
                # gross impostors out before the first fit, against the stars'
                # median shape (the PSF's variation across the field is a few
                # per cent, inside the robust sigma)
                e_s, t_s = weighted_shape(reg, sig_w)
                cur = role == FITTED
                out = _shape_outliers(e_s, t_s, np.median(e_s[cur], axis=0),
                                      np.median(t_s[cur]), _snr(flux), cur, cfg.clip)
                if (cur & ~out).sum() >= nterm + 1:
                    role[out] = REJECTED
        good = role == FITTED
        good &= flux > 0
        fl = np.where(flux > 0, flux, 1.0)
        var = _variance(fl, model_j) / fl[:, None, None]**2
        w = pixw / var
        sel = np.flatnonzero(good)
        coef = _fit_pixels((reg / fl[:, None, None])[sel].reshape(len(sel), -1),
                           w[sel].reshape(len(sel), -1), a[sel]).reshape(nterm, side, side)
        coef, _ = _recentre(coef, terms, sig_w)
        model_j = np.einsum("nt,tij->nij", a, coef)
        model_j /= model_j.sum(axis=(1, 2), keepdims=True)
        # refit each star's flux and centre to the model, clip pixels and stars
        var_abs = _variance(fl, model_j)
        f, ex, ey = _flux_shift(reg, model_j, var_abs / pixw.clip(1e-12))
        upd = ok & np.isfinite(f) & (f > 0) & (np.abs(ex) < 1.0) & (np.abs(ey) < 1.0)
        flux = np.where(upd, f, flux)
        dx = np.where(upd, dx + ex, dx)
        dy = np.where(upd, dy + ey, dy)
        # the star's own wings in its sky annulus, extrapolated from the model
        wing = wing_level(coef[terms.index((0, 0))] / coef[terms.index((0, 0))].sum(), r_in,
                          r_in + cfg.sky_width)
        raw = raw0 - (sky - np.where(np.isfinite(flux), flux, 0.0) * wing)[:, None, None]
        if it == cfg.niter - 1:
            break
        reg = _crop(shift_stamps(raw, dx, dy), side)
        res = (reg - flux[:, None, None] * model_j) / np.sqrt(var_abs)
        pixw = _clip_pixels(res, role == FITTED, cfg.pixel_clip, nterm + 1)
        chi2 = (res**2 * pixw).sum(axis=(1, 2)) / np.maximum(pixw.sum(axis=(1, 2)) - 3, 1)
        if cfg.clip:
            cur = role == FITTED
            med = np.median(chi2[cur])
            mad = MAD_TO_SIGMA * np.median(np.abs(chi2[cur] - med))
            out = cur & (chi2 > med + cfg.clip * max(mad, 1e-3 * med))
            e_s, t_s = weighted_shape(reg, sig_w)
            e_m, t_m = weighted_shape(model_j, sig_w)
            out |= _shape_outliers(e_s, t_s, e_m, t_m, _snr(flux), cur, cfg.clip)
            if (cur & ~out).sum() >= nterm + 1:
                role[out] = REJECTED

    reg = _crop(shift_stamps(raw, dx, dy), side)
    var_abs = _variance(flux, model_j)
    res = (reg - flux[:, None, None] * model_j) / np.sqrt(var_abs)
    chi2 = (res**2).sum(axis=(1, 2)) / max(side * side - 3, 1)
    e_star, t_star = weighted_shape(reg, sig_w)
    e_model, t_model = weighted_shape(model_j, sig_w)
    fitted = role == FITTED
    norm_res = (reg / flux[:, None, None] - model_j)[fitted].mean(axis=0)
    pf = PixelFit(role=role, flux=np.where(ok, flux, np.nan), dx=np.where(ok, dx, np.nan),
                  dy=np.where(ok, dy, np.nan), chi2=np.where(ok, chi2, np.nan),
                  e_star=np.where(ok[:, None], e_star, np.nan),
                  e_model=np.where(ok[:, None], e_model, np.nan),
                  t_star=np.where(ok, t_star, np.nan), t_model=np.where(ok, t_model, np.nan),
                  residual=norm_res)
    meta = validate(pf)
    # the wings beyond the model, fitted to the stars' own light out to 2.5
    # times the model's side (the sky of each from its outermost ring)
    use = ok & (role != REJECTED) & np.isfinite(flux) & (flux > 0)
    wf = stacked_wings(image, ix + dx, iy + dy, np.where(use, flux, np.nan), side / 2.0,
                       2.5 * side, mask=mask)
    meta.update(wing_amp=wf.amp, wing_slope=wf.slope, wing_rings=(wf.r, wf.q, wf.err))
    meta.update(residual=norm_res, weight_sigma=sig_w, sigma_sky=sigma_sky, wing=wing, nfit=int(fitted.sum()), nreserve=int((role == RESERVED).sum()),
                nreject=int((role == REJECTED).sum()), side=side)
    return PixelPSF(coef=coef, terms=terms, norm=norm, meta=meta), pf


def validate(pf, role=RESERVED):
    """Mean and scatter of model - star ellipticity and relative size.

    Returns a dict: de1, de2, dt (means of e_model - e_star and of
    (T_model - T_star) / T_star over the stars of ``role``), their standard
    deviations (sde1, sde2, sdt) and errors of the means (ede1, ede2, edt),
    and the median reduced chi^2 (chi2).
    """
    sel = (pf.role == role) & np.isfinite(pf.t_star) & np.isfinite(pf.t_model)
    de = pf.e_model[sel] - pf.e_star[sel]
    dt = (pf.t_model[sel] - pf.t_star[sel]) / pf.t_star[sel]
    nsel = int(sel.sum())
    out = {"n": nsel}
    for key, vals in (("de1", de[:, 0]), ("de2", de[:, 1]), ("dt", dt)):
        out[key] = float(vals.mean()) if nsel else np.nan
        out["s" + key] = float(vals.std(ddof=1)) if nsel > 1 else np.nan
        out["e" + key] = out["s" + key] / np.sqrt(nsel) if nsel > 1 else np.nan
    out["chi2"] = float(np.median(pf.chi2[sel])) if nsel else np.nan
    return out
