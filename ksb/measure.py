"""ksb-measure's kernel: KSB shapes of many objects in one image.

For every input position (the paper's step 2, IMCAT getshapes):

1. local sky from an annulus around the object (:mod:`ksb.sky`), subtracted;
   the sky noise sigma is the median of the annuli's robust sigmas unless
   given;
2. the centre of the moments (``centroid``): with ``"imcat"`` (the
   default), as IMCAT getshapes, the input position itself; with
   ``"iterate"`` the weighted centroid theta_0 of the paper's eq. (16),
   iterated from the input position (a Newton step on the centroid
   condition, which converges in a few iterations even where the plain
   fixed-point iteration is slow), capped at ``max_iter``; flags
   NOCONVERGE and WANDER;
3. the moments with a Gaussian weight of scale rg in the box
   ``|dx|, |dy| <= box_factor * rg`` (:mod:`ksb.moments`): chi, P^sm, P^sh;
4. S/N with the weight function (eq. (17)), aperture flux and magnitude,
   half-light radius, eigenvalues of Q (eq. (21)), flags, and dpos, the
   peak-to-centroid offset that the paper's step 3 (4) cuts at 0.1 px:
   IMCAT's |d| = |sum W I (x - x0)| / flux about the input position x0
   (``"imcat"``) or the distance from x0 to the iterated centroid.  IMCAT's
   d is about sum(W I) / flux times one plain centroid step; on the
   paper's SkyMaker images it is a third of the iterated shift at
   magnitude 25, and the cut then keeps the paper's galaxy density
   (``make posdiff``).

Objects are grouped by stamp size and processed in chunks of stacked
stamps: there is no Python loop over objects or pixels.
"""

from dataclasses import dataclass

import numpy as np
from numpy.lib.stride_tricks import sliding_window_view

from . import flags as F
from . import schema, tensors
from ._modules import make_callable as _make_callable
from .config import Config, param
from .errors import KsbValueError
from .moments import axis_weights, box_fraction, ksb_from_moments, weighted_moments
from .sky import clipped_stats
from .stamps import BAD, OFF_IMAGE, SATURATED, PaddedImage, annulus_offsets

#: magnitude zero-point when neither the option nor the image header gives one
DEFAULT_MAGZP = 30.0


@dataclass(frozen=True)
class MeasureConfig(Config):
    """Parameters of :func:`measure`: the ksb-measure options.

    Each field is declared once, here, with its unit, help and bounds
    (:func:`ksb.config.param`); the command line, the YAML files, --help and
    the docs are derived from it.  ``sky_max_pixels`` and ``chunk_pixels``
    are internal (speed and memory), not options.
    """

    box_factor: float = param(3.0, "rg", "integration box |dx|, |dy| <= box_factor * rg "
                              "(Erben et al. 2001, sect. 5: 3); also the aperture radius for "
                              "flux and rh", ge=0.5, le=20.0)
    centroid: str = param("imcat", "", "'iterate' = the weighted centroid of eq. (16), "
                          "iterated from the PEAKS position, is the centre of the moments and "
                          "dpos its distance from that position; 'imcat' = IMCAT getshapes: "
                          "no iteration, the moments about the PEAKS position and dpos = "
                          "|sum W I (x - x0)| / flux with the aperture flux",
                          choices=("iterate", "imcat"))
    max_iter: int = param(30, "", "centroid iterations cap (flag NOCONVERGE)", ge=1,
                         le=1000)
    tol: float = param(1e-4, "pix", "centroid converged when a step is below this", ge=0.0,
                        le=10.0)
    max_shift: float = param(2.0, "pix", "flag WANDER and stop when the centroid moves "
                             "further than this from the PEAKS position", ge=0.0,
                             le=1000.0)
    sky: float = param(None, "ADU", "fixed sky level to subtract instead of each object's "
                       "annulus estimate (0 for sky-subtracted images)", ge=-1e30,
                       le=1e30)
    sky_inner: float = param(5.0, "rg", "inner radius of the sky annulus", ge=0.0,
                              le=100.0)
    sky_inner_min: float = param(6.0, "pix", "the inner radius is at least this", ge=0.0,
                                  le=1000.0)
    sky_width: float = param(10.0, "pix", "width of the sky annulus", ge=1.0,
                              le=1000.0)
    sigma_sky: float = param(None, "ADU", "sky noise sigma for snr; default: median of the "
                             "annuli's clipped sigma", ge=1e-30, le=1e30)
    saturate: float = param(None, "ADU", "saturation level; default: header SATURATE",
                            ge=-1e30, le=1e30)
    magzp: float = param(None, "mag", "magnitude zero-point; default: header MAGZP, else "
                         f"{DEFAULT_MAGZP:g}", ge=-100.0, le=100.0)
    #: at most this many annulus pixels are used (evenly thinned)
    sky_max_pixels: int = 256
    #: pixels per processing chunk (bounds memory: ~25 float64 arrays of this
    #: size are alive at once)
    chunk_pixels: int = 2_000_000


def stamp_half_size(rg, cfg):
    """Stamp half-size (integer pixels) for objects of scale rg."""
    return np.ceil(cfg.box_factor * rg + cfg.max_shift).astype(int) + 1


def _annulus(rg, cfg):
    r_in = np.maximum(cfg.sky_inner * rg, cfg.sky_inner_min)
    return r_in, r_in + cfg.sky_width


def local_sky(padded, ix0, iy0, rg, cfg):
    """Sky level and sigma of each object's annulus.

    Objects are grouped by annulus radii rounded to whole pixels, so that
    each group is one gather at shared offsets.
    """
    n = len(ix0)
    level = np.full(n, np.nan)
    sigma = np.full(n, np.nan)
    r_in, _ = _annulus(rg, cfg)
    key = np.round(r_in).astype(int)
    for k in np.unique(key):
        sel = np.flatnonzero(key == k)
        off = annulus_offsets(float(k), float(k) + cfg.sky_width, cfg.sky_max_pixels)
        for chunk in np.array_split(sel, max(1, len(sel) * len(off) // cfg.chunk_pixels + 1)):
            vals = padded.pixels(ix0[chunk], iy0[chunk], off)
            level[chunk], sigma[chunk], _ = clipped_stats(vals)
    return level, sigma


def _centroid(stamps, ox, oy, x0, y0, rg, hb, cfg):
    """Iterate the weighted centroid (Erben et al. 2001, eq. (16)) for a batch of stamps.

    ``ox``, ``oy`` are the 0-based image coordinates of stamp pixel (0, 0);
    returns the centroid (image coordinates), iterations, and the
    NOCONVERGE / WANDER flags.

    The centroid condition F(c) = sum (x - c) I W(x - c) = 0 has the
    Jacobian dF/dc = Q / rg^2 - M00 (Q about c), so a Newton step is
    ``dc = (M00 - Q / rg^2)^-1 M1``.  For a Gaussian object of variance s^2
    this is the plain step ``M1 / M00`` divided by ``1 - s_e^2 / rg^2``,
    which the plain iteration only reaches geometrically.  Where the
    Jacobian is not safely positive (flat or hollow light) we take the plain
    step; every step is capped at 1 pixel.
    """
    n, ny, nx = stamps.shape
    xc = x0.astype(float).copy()
    yc = y0.astype(float).copy()
    niter = np.zeros(n, dtype=np.int32)
    flag = np.zeros(n, dtype=np.int32)
    active = np.ones(n, dtype=bool)
    back_x = np.full(n, np.inf)  # position two iterations back
    back_y = np.full(n, np.inf)
    prev_x, prev_y = xc.copy(), yc.copy()
    jx = np.arange(nx)[None, :]
    iy = np.arange(ny)[None, :]
    s2 = rg * rg
    for _ in range(cfg.max_iter):
        idx = np.flatnonzero(active)
        if idx.size == 0:
            break
        dx = ox[idx, None] + jx - xc[idx, None]
        dy = oy[idx, None] + iy - yc[idx, None]
        m = weighted_moments(stamps[idx], dx, dy, rg[idx], hb[idx], order=2)
        m00, m10, m01 = m[:, 0, 0], m[:, 1, 0], m[:, 0, 1]
        a11 = m00 - m[:, 2, 0] / s2[idx]
        a22 = m00 - m[:, 0, 2] / s2[idx]
        a12 = -m[:, 1, 1] / s2[idx]
        det = a11 * a22 - a12 * a12
        with np.errstate(divide="ignore", invalid="ignore"):
            newton = (m00 > 0) & (a11 > 0.05 * m00) & (a22 > 0.05 * m00) & \
                (det > (0.05 * m00) ** 2)
            stx = np.where(newton, (a22 * m10 - a12 * m01) / det, m10 / m00)
            sty = np.where(newton, (a11 * m01 - a12 * m10) / det, m01 / m00)
        bad = ~(np.isfinite(stx) & np.isfinite(sty))
        stx[bad] = 0.0
        sty[bad] = 0.0
        step = np.hypot(stx, sty)
        cap = np.where(step > 1.0, 1.0 / np.maximum(step, 1e-300), 1.0)
        back_x[idx], back_y[idx] = prev_x[idx], prev_y[idx]
        prev_x[idx], prev_y[idx] = xc[idx], yc[idx]
        xc[idx] += stx * cap
        yc[idx] += sty * cap
        niter[idx] += 1
        cycle = np.hypot(xc[idx] - back_x[idx], yc[idx] - back_y[idx]) < cfg.tol
        shift = np.hypot(xc[idx] - x0[idx], yc[idx] - y0[idx])
        wander = shift > cfg.max_shift
        if wander.any():
            w = idx[wander]
            flag[w] |= F.WANDER
            # stop at max_shift along the line from the start
            scale = cfg.max_shift / shift[wander]
            xc[w] = x0[w] + (xc[w] - x0[w]) * scale
            yc[w] = y0[w] + (yc[w] - y0[w]) * scale
        done = (step < cfg.tol) | cycle | wander | bad
        active[idx[done]] = False
    flag[active] |= F.NOCONVERGE
    return xc, yc, niter, flag


def _photometry(stamps, ox, oy, xc, yc, r_ap, step=0.05):
    """Aperture flux within r_ap and the radius holding half of it.

    ``flux`` sums the pixels whose centres lie within r_ap.  For r_h each
    pixel enters the growth curve gradually, over one pixel of radius
    around its centre's radius (roughly the fraction of its area inside a
    circle of radius R, as SExtractor's sub-pixel apertures give): the
    growth curve F(R) is the running mean over +-0.5 px of the point-pixel
    cumulative flux, which is built for the whole batch with one bincount in
    ``step``-wide radial bins.  Counting pixels as points instead makes r_h
    of identical stars scatter by ~5 % with their sub-pixel position.
    """
    n, ny, nx = stamps.shape
    dx = ox[:, None] + np.arange(nx)[None, :] - xc[:, None]
    dy = oy[:, None] + np.arange(ny)[None, :] - yc[:, None]
    r = (dy**2)[:, :, None] + (dx**2)[:, None, :]
    np.sqrt(r, out=r)  # in place: no second stamp-sized temporary
    light = np.where(r <= r_ap[:, None, None], stamps, 0.0)
    flux = light.sum(axis=(1, 2))
    half_w = int(round(0.5 / step))            # bins in half a pixel
    nb = int(np.ceil(r_ap.max() / step)) + 1
    # bin index of every pixel, object k's bins at k * nb (pixels outside
    # the aperture carry zero weight); in place to avoid more temporaries
    r *= 1.0 / step
    np.minimum(r, nb - 1, out=r)
    r += (np.arange(n, dtype=float) * nb)[:, None, None]
    prof = np.bincount(r.astype(np.intp).ravel(), weights=light.ravel(), minlength=n * nb)
    # point-pixel growth curve C at the bin edges 0, step, ..., then padded
    # on both sides by half a pixel (C = 0 inside r < 0, C = flux outside)
    cum = np.cumsum(prof.reshape(n, nb), axis=1)
    c = np.concatenate([np.zeros((n, half_w + 1)), cum,
                        np.repeat(cum[:, -1:], half_w, axis=1)], axis=1)
    # running mean over 2 half_w bins: F_j = mean(C over r_j +- 0.5 px)
    cc = np.concatenate([np.zeros((n, 1)), np.cumsum(c, axis=1)], axis=1)
    grow = (cc[:, 2 * half_w + 1:] - cc[:, :-2 * half_w - 1]) / (2 * half_w + 1)
    half = 0.5 * flux
    with np.errstate(invalid="ignore"):
        above = grow >= half[:, None]
    k = np.argmax(above, axis=1)  # first radius whose smoothed flux reaches half
    rows = np.arange(n)
    prev = np.where(k > 0, grow[rows, np.maximum(k - 1, 0)], 0.0)
    cur = grow[rows, k]
    with np.errstate(invalid="ignore", divide="ignore"):
        frac = np.clip((half - prev) / (cur - prev), 0.0, 1.0)
    rh = (k - 1 + frac) * step
    rh = np.where((flux > 0) & above.any(axis=1), np.maximum(rh, 0.0), np.nan)
    return flux, rh


def measure(image, x, y, rg, cfg=None, mask=None, progress=None, weight=None,
            stamp_half=None):
    """KSB shapes for objects at (x, y) in ``image``.

    Parameters
    ----------
    image : ndarray (ny, nx)
        The image; sky need not be subtracted; NaN pixels are bad.
    x, y : array_like (N,)
        Input positions, **1-based FITS** pixel coordinates.
    rg : float or array_like (N,)
        Weight scale (sigma of W, pixels) per object.
    cfg : MeasureConfig, optional
    mask : ndarray of bool (ny, nx), optional
        True for bad pixels.
    progress : callable(int), optional
        Called with the number of objects finished in each chunk.
    weight : ndarray (ny, nx), optional
        Inverse variance per pixel (ADU^-2), 0 = bad (masked).  The S/N is
        then sum I W / sqrt(sum W^2 / weight) over the object's pixels, and
        ``sigsky`` the object's effective pixel sigma sqrt(sum W^2 / weight /
        sum W^2), both sums over the pixels with data; ``sigma_sky`` is not
        used.
    stamp_half : int, optional
        Stamp half-size for every object (at least the one its rg needs):
        the objects are measured in one batch instead of one per stamp size,
        the same numbers (the weight and box are each object's own), fewer
        and larger array operations for a few hundred small objects
        (:func:`ksb.metacal.measure_stamps`).

    Returns
    -------
    structured ndarray with the ``shapes`` schema columns (x, y are the
    weighted centroid, 1-based; xin, yin the input positions).  Rows are in
    input order and never dropped; failures are NaN plus flags.
    """
    cfg = cfg or MeasureConfig()
    x = np.atleast_1d(np.asarray(x, dtype=float))
    y = np.atleast_1d(np.asarray(y, dtype=float))
    n = len(x)
    rg = np.broadcast_to(np.asarray(rg, dtype=float), (n,)).copy()
    out = schema.empty("shapes", n)
    out["id"] = np.arange(1, n + 1)
    out["xin"], out["yin"], out["rg"] = x, y, rg
    if n == 0:
        return out

    good_in = np.isfinite(x) & np.isfinite(y) & np.isfinite(rg) & (rg > 0)
    # 0-based internally; unusable rows are measured at a dummy position and
    # blanked at the end
    x0 = np.where(good_in, x - 1.0, 0.0)
    y0 = np.where(good_in, y - 1.0, 0.0)
    flags = np.zeros(n, dtype=np.int32)
    flags[~good_in] |= F.EDGE | F.NOCONVERGE
    ny, nx = image.shape
    # positions far outside the image: clamp for indexing, flag EDGE
    ix0 = np.rint(np.clip(x0, -2**40, 2**40)).astype(np.int64)
    iy0 = np.rint(np.clip(y0, -2**40, 2**40)).astype(np.int64)
    rg_safe = np.where(good_in, rg, 1.0)
    # An integration box wider than the image (rg = 1e6 in a PEAKS table) lies off
    # the image wherever the object is: flagged EDGE and not measured, so that its
    # stamp (more pixels than the image has) is never allocated.
    huge = good_in & (2 * (cfg.box_factor * rg_safe + cfg.max_shift) + 3 > max(nx, ny))
    flags[huge] |= F.EDGE
    rg_safe[huge] = 1.0
    half = stamp_half_size(rg_safe, cfg)
    if stamp_half is not None:
        half = np.maximum(half, int(stamp_half))
    _, r_out = _annulus(rg_safe, cfg)
    # likewise a sky annulus wider than the image: no sky (NOSKY)
    no_annulus = r_out > max(nx, ny)
    r_pad = r_out[~no_annulus].max() if (~no_annulus).any() else 0.0
    pad = int(max(half.max(), np.ceil(r_pad) + 1)) + 1
    far = (ix0 < -pad) | (ix0 >= nx + pad) | (iy0 < -pad) | (iy0 >= ny + pad)
    flags[far] |= F.EDGE
    ix0 = np.clip(ix0, -pad, nx + pad - 1)
    iy0 = np.clip(iy0, -pad, ny + pad - 1)
    variance = None
    if weight is not None:
        weight = np.asarray(weight, dtype=float)
        if weight.shape != image.shape:
            raise KsbValueError(f"weight map shape {weight.shape} differs from the image's "
                                f"{image.shape}", "weight")
        bad_w = ~(weight > 0)
        mask = bad_w if mask is None else (np.asarray(mask, dtype=bool) | bad_w)
        variance = np.zeros(weight.shape)
        np.divide(1.0, weight, out=variance, where=~bad_w)
    padded = PaddedImage(image, pad, mask=mask, saturate=cfg.saturate, variance=variance)

    # 1. sky
    if cfg.sky is None or cfg.sigma_sky is None:
        level, sig_local = np.full(n, np.nan), np.full(n, np.nan)
        ok = ~no_annulus
        level[ok], sig_local[ok] = local_sky(padded, ix0[ok], iy0[ok], rg_safe[ok], cfg)
    if cfg.sky is None:
        sky = level
        flags[~np.isfinite(sky)] |= F.NOSKY
        sky = np.where(np.isfinite(sky), sky, 0.0)
    else:
        sky = np.full(n, float(cfg.sky))
    if cfg.sigma_sky is None:
        finite = np.isfinite(sig_local)
        sigma_sky = float(np.median(sig_local[finite])) if finite.any() else np.nan
    else:
        sigma_sky = float(cfg.sigma_sky)
    out["sky"] = sky
    out["sigsky"] = sigma_sky

    # 2-4 per stamp-size group, in chunks
    xc_all = np.full(n, np.nan)
    yc_all = np.full(n, np.nan)
    for h in np.unique(half):
        sel = np.flatnonzero(half == h)
        side = 2 * h + 1
        nchunk = max(1, int(len(sel) * side * side // cfg.chunk_pixels) + 1)
        for chunk in np.array_split(sel, nchunk):
            if chunk.size == 0:
                continue
            res = _measure_chunk(padded, chunk, ix0, iy0, x0, y0, rg_safe, sky, sigma_sky,
                                 int(h), cfg)
            for key, val in res.items():
                if key == "sigsky":
                    out["sigsky"][chunk] = val
                elif key == "flags":
                    flags[chunk] |= val
                elif key == "xc":
                    xc_all[chunk] = val
                elif key == "yc":
                    yc_all[chunk] = val
                else:
                    out[key][chunk] = val
            if progress is not None:
                progress(len(chunk))

    out["x"] = xc_all + 1.0
    out["y"] = yc_all + 1.0
    if cfg.centroid != "imcat":  # imcat: IMCAT's d, set per chunk
        out["dpos"] = np.hypot(xc_all - x0, yc_all - y0)
    with np.errstate(divide="ignore", invalid="ignore"):
        magzp = DEFAULT_MAGZP if cfg.magzp is None else cfg.magzp
        out["mag"] = np.where(out["flux"] > 0, magzp - 2.5 * np.log10(out["flux"]), np.nan)
    bad_rows = ~good_in | far | huge  # nothing measurable there
    for name in out.dtype.names:
        if out.dtype[name].kind == "f" and name not in ("xin", "yin", "rg"):
            out[name][bad_rows] = np.nan
    out["flags"] = flags
    return out


def _crop(stamps, status, ox, oy, xc, yc, hb):
    """Cut the stamps down to the integration box around the centroid."""
    n = stamps.shape[1]
    half = min(int(np.ceil(hb.max())) + 1, (n - 1) // 2)
    m = 2 * half + 1
    cx = np.clip(np.rint(xc - ox).astype(np.int64) - half, 0, n - m)
    cy = np.clip(np.rint(yc - oy).astype(np.int64) - half, 0, n - m)
    rows = np.arange(len(ox))
    win = sliding_window_view(stamps, (m, m), axis=(1, 2))[rows, cy, cx]
    st = sliding_window_view(status, (m, m), axis=(1, 2))[rows, cy, cx]
    return win, st, ox + cx, oy + cy


def _measure_chunk(padded, idx, ix0, iy0, x0, y0, rg, sky, sigma_sky, h, cfg):
    """Measure one chunk of objects sharing the stamp half-size ``h``."""
    stamps, status = padded.stamps(ix0[idx], iy0[idx], h)
    var = None if padded.variance is None else padded.variance_stamps(ix0[idx], iy0[idx], h)
    stamps -= sky[idx, None, None]
    stamps[(status & (OFF_IMAGE | BAD)) != 0] = 0.0  # bad pixels carry no light
    ox = (ix0[idx] - h).astype(float)
    oy = (iy0[idx] - h).astype(float)
    r = rg[idx]
    hb = cfg.box_factor * r
    if cfg.centroid == "imcat":
        xc, yc = x0[idx].astype(float), y0[idx].astype(float)
        niter = np.zeros(len(idx), dtype=np.int32)
        flag = np.zeros(len(idx), dtype=np.int32)
    else:
        xc, yc, niter, flag = _centroid(stamps, ox, oy, x0[idx], y0[idx], r, hb, cfg)

    # Everything else needs only the box around the final centroid: crop to
    # it (the centroid search needed the margin), which saves ~half the work.
    if var is not None:
        var, _, _, _ = _crop(var, status, ox, oy, xc, yc, hb)
    stamps, status, ox, oy = _crop(stamps, status, ox, oy, xc, yc, hb)
    nx = stamps.shape[2]
    dx = ox[:, None] + np.arange(nx)[None, :] - xc[:, None]
    dy = oy[:, None] + np.arange(nx)[None, :] - yc[:, None]
    m = weighted_moments(stamps, dx, dy, r, hb, order=4)
    k = ksb_from_moments(m, r)

    # flags from the pixels inside the box at the final centroid
    inbox = (box_fraction(dy, hb[:, None]) > 0)[:, :, None] & \
        (box_fraction(dx, hb[:, None]) > 0)[:, None, :]
    seen = np.bitwise_or.reduce(np.where(inbox, status, 0).reshape(len(idx), -1), axis=1)
    flag |= np.where(seen & OFF_IMAGE, F.EDGE, 0)
    flag |= np.where(seen & BAD, F.MASKED, 0)
    flag |= np.where(seen & SATURATED, F.SATURATED, 0)

    # S/N with the weight function (eq. (17)): sum I W / (sigma sqrt(sum W^2))
    wx = axis_weights(dx, r, hb, 0)[..., 0]
    wy = axis_weights(dy, r, hb, 0)[..., 0]
    sum_w2 = (wx**2).sum(axis=1) * (wy**2).sum(axis=1)
    extra = {}
    with np.errstate(divide="ignore", invalid="ignore"):
        if var is None:
            snr = k["m00"] / (sigma_sky * np.sqrt(sum_w2))
        else:
            # noise per pixel from the weight map: var(sum I W) = sum W^2 / w
            noise2 = np.einsum("ny,nyx,nx->n", wy**2, var, wx**2)
            snr = k["m00"] / np.sqrt(noise2)
            # the W^2-weighted mean pixel sigma over the pixels that have data
            seen_w2 = np.einsum("ny,nyx,nx->n", wy**2, (var > 0).astype(float), wx**2)
            extra["sigsky"] = np.sqrt(noise2 / seen_w2)

    # eigenvalues of Q normalised by sum I W (eq. (21), with the
    # correct eigenvalue formula: the paper prints 4 Q12^2 under the root)
    q11, q12, q22, m00 = k["q11"], k["q12"], k["q22"], k["m00"]
    root = np.sqrt(0.25 * (q11 - q22) ** 2 + q12**2)
    ev_hi = 0.5 * (q11 + q22) + root
    ev_lo = 0.5 * (q11 + q22) - root
    with np.errstate(divide="ignore", invalid="ignore"):
        a2 = ev_hi / m00
        b2 = ev_lo / m00
    negeig = ~(ev_lo > 0)  # eigenvalues of Q itself (sign-safe for m00 < 0)
    flag |= np.where(negeig, F.NEGEIG, 0)

    flux, rh = _photometry(stamps, ox, oy, xc, yc, hb)
    flag |= np.where(~(flux > 0) | ~(m00 > 0), F.NEGFLUX, 0)

    e, psm, psh = k["e"], k["psm"], k["psh"]
    if cfg.centroid == "imcat":
        # IMCAT getshape's d: the first moments about the PEAKS position over
        # the (unweighted) aperture flux -- not the centroid offset, which
        # divides by sum W I instead.  The reported position is x0 + d, the
        # centroid estimate d points to, so that dpos is its distance from
        # the PEAKS position (the moments stay about x0, as IMCAT's)
        with np.errstate(divide="ignore", invalid="ignore"):
            d = np.where(flux > 0, 1.0 / flux, np.nan)[:, None] * m[:, [1, 0], [0, 1]]
        extra["dpos"] = np.hypot(d[:, 0], d[:, 1])
        xc, yc = xc + np.nan_to_num(d[:, 0]), yc + np.nan_to_num(d[:, 1])
    return extra | {
        "xc": xc, "yc": yc, "niter": niter, "flags": flag,
        "snr": snr, "flux": flux, "rh": rh,
        "e1": e[:, 0], "e2": e[:, 1],
        **tensors.to_columns(psm, "psm"), **tensors.to_columns(psh, "psh"),
        "a2": a2, "b2": b2, **extra,
    }


# ksb.measure(image, peaks, ...) is the API function (ksb.api.measure)
_make_callable(__name__, "measure")
