"""Automatic star selection in the r_h - magnitude diagram (Erben et al. 2001, fig. 1).

Stars share the PSF's half-light radius, so bright unsaturated stars form a
narrow vertical branch (the *stellar locus*) in the r_h - m diagram;
galaxies lie at larger r_h, noise detections at smaller r_h and faint m,
and at the faint end stars and galaxies merge.  Step 5 of the paper's
sect. 5 takes the PSF stars from that branch.  We find it
without user bounds:

1. **r_h of the locus.**  Among the brightest ``bright_fraction`` of the
   clean objects, the density in log r_h (Gaussian kernel of ``window``
   dex) has a sharp peak at the stars' r_h: stars scatter by ~0.01 dex,
   galaxies by ~0.1-0.3 dex.  Of the peaks at least ``peak_fraction`` as
   high as the highest, the first from the smallest r_h up that is as
   narrow as a locus is taken (stars are the smallest real objects and
   share one r_h).  Its centre and width are refined by iterated median /
   MAD clipping; the band is centre +- ``nsigma`` sigma in log r_h, within
   [``min_halfwidth``, ``max_halfwidth``].
2. **Faint end.**  Walking the band's objects from bright to faint in
   windows of ``window_stars`` objects, the contamination is estimated
   from the density in the two side bands of the same width (above: small
   galaxies; below: noise).  The faint end is where the side bands hold
   more than ``merge_ratio`` times as many objects as the band itself:
   there stars and galaxies merge.
3. **Bright end (saturation).**  A star is saturated if its highest pixel
   reaches the header's SATURATE (times ``sat_fraction``); without one, if
   the brightest stars peak on a common plateau; and -- also when the
   level is wrong -- where the locus flattens: a saturated star's peak
   stops growing with its flux, so its peak/flux ratio drops below the
   ratio the unsaturated stars share.  Every star
   at least as bright as the faintest star found that way is rejected,
   and that magnitude is reported (``mag_sat``) so that ksb-shear can keep
   saturated stars out of the galaxy sample.

Every bound can be given instead (``rh_min``, ``rh_max``, ``mag_bright``,
``mag_faint``); :class:`Locus` records what was chosen and how.
:func:`locus_stars` runs the three steps on a SHAPES table and returns the
candidates with the completed locus.
"""

from dataclasses import dataclass, field, replace

import numpy as np

from .. import flags as F
from ..config import Config, param
from ..errors import ConfigError, InputError
from ..sky import MAD_TO_SIGMA


@dataclass(frozen=True)
class StarSelectConfig(Config):
    """Parameters of the star selection (``None`` bounds are found automatically).

    The options (ksb-psffit's) are declared here with :func:`ksb.config.param`;
    the other fields tune the automatic locus finder:

    window : float
        Kernel width (dex in r_h) of the density that finds the locus.
    peak_fraction : float
        Density peaks at least this fraction of the highest one are locus
        candidates; the first narrow one from the smallest r_h up wins.
    min_halfwidth, max_halfwidth : float
        Limits of the band half-width, dex in r_h (pixelisation alone
        scatters the r_h of bright stars by a few per cent).
    window_stars : int
        Band objects per window when looking for the faint end.
    sat_fraction : float
        A star is saturated if its raw peak >= sat_fraction * saturate.
    plateau_tol : float
        Without a saturation level, raw peaks of two or more stars equal to
        this relative tolerance at the top mark a saturation plateau.
    """

    rh_min: float = param(None, "pix", "lower r_h edge of the stellar locus; default: found "
                          "automatically", ge=0.0, le=1000.0)
    rh_max: float = param(None, "pix", "upper r_h edge of the stellar locus; default: found "
                          "automatically", ge=0.0, le=1000.0)
    mag_bright: float = param(None, "mag", "brightest star magnitude; default: the brightest "
                              "clean locus object (saturated stars are removed separately)",
                              ge=-100.0, le=100.0)
    mag_faint: float = param(None, "mag", "faintest star magnitude; default: where the locus "
                             "merges with galaxies and noise", ge=-100.0, le=100.0)
    bright_fraction: float = param(0.2, "", "fraction of the clean objects (brightest first) "
                                   "searched for the locus r_h (0.5 let the galaxies drown the "
                                   "stars' peak on 8 of 224 paper fields)", ge=0.01, le=1.0)
    nsigma: float = param(3.0, "", "half-width of the locus band in units of its robust "
                          "scatter in log r_h", ge=0.5, le=100.0, name="locus_nsigma")
    merge_ratio: float = param(0.5, "", "faint end: side-band / band object density above "
                               "which stars and galaxies have merged", ge=0.0, le=100.0)
    saturate: float = param(None, "ADU", "saturation level of IMAGE; default: header "
                            "SATURATE, else found from the flattening of the locus",
                            ge=-1e30, le=1e30)
    sat_drop: float = param(0.1, "", "relative drop of a star's peak/flux ratio that marks it "
                            "saturated (at least 3x the locus's scatter)", ge=0.0, le=1.0)
    snr_min: float = param(None, "", "minimum S/N of a star (off by default)", ge=0.0,
                           le=1e6, name="star_snr_min")
    window: float = 0.02
    peak_fraction: float = 0.2
    min_halfwidth: float = 0.015
    max_halfwidth: float = 0.1
    window_stars: int = 8
    sat_fraction: float = 1.0
    plateau_tol: float = 1e-3

    def check(self):
        if self.rh_min is not None and self.rh_max is not None and self.rh_min >= self.rh_max:
            raise ConfigError(f"{self.rh_min:g} must be below rh_max ({self.rh_max:g})",
                              "rh_min")


@dataclass(frozen=True)
class Locus:
    """The stellar locus found (or given), and how each bound was chosen.

    :func:`find_locus` gives the r_h band and the magnitude range;
    :func:`locus_stars` returns a completed copy (bright end, saturation).
    """

    rh_centre: float
    rh_min: float
    rh_max: float
    mag_bright: float
    mag_faint: float
    mag_sat: float = np.nan          # faintest saturated star (NaN: none found)
    sat_level: float = np.nan        # saturation level used or estimated (ADU, raw)
    how: dict = field(default_factory=dict)   # bound -> "auto" / "option" / "header"


def _robust_centre(v, c, half, max_half, iters=20):
    """Median and MAD sigma of v in a window c +- 2.5 sigma, iterated from c +- half.

    The window never grows beyond ``max_half`` (so that an adjacent galaxy
    population cannot pull it away) and the centre stays within the first
    window.
    """
    c_first, half_first = c, half
    sig = half / 2.5
    for _ in range(iters):
        sel = np.abs(v - c) <= half
        if sel.sum() < 3:
            break
        c_new = float(np.median(v[sel]))
        c_new = min(max(c_new, c_first - half_first), c_first + half_first)
        sig_new = float(MAD_TO_SIGMA * np.median(np.abs(v[sel] - c_new)))
        half_new = min(max(2.5 * sig_new, 0.25 * half_first), max_half)
        done = np.isclose(c_new, c) and np.isclose(half_new, half)
        c, sig, half = c_new, sig_new, half_new
        if done:
            break
    return c, sig


def locus_rh(rh, mag, cfg):
    """Centre and half-width (dex) of the locus in log10 r_h (step 1).

    The density of the brightest objects in log r_h is a sum of Gaussians
    of width ``window`` minus the same with Gaussians five times as wide
    (the narrow excess over the broad distribution of galaxy sizes).  Its
    peaks at least ``peak_fraction`` as high as the highest are refined by
    iterated median / MAD clipping, and from the smallest r_h up the first
    one that is narrow (``nsigma`` sigma within ``max_halfwidth``) is the
    locus: stars are the smallest real objects and share one r_h, while a
    compact population of bright galaxies can make a peak as high as the
    stars', but broader and at larger r_h.  If no peak is narrow enough,
    the narrowest is taken.

    Parameters
    ----------
    rh, mag : ndarray
        Clean objects only (finite, positive r_h).
    cfg : StarSelectConfig

    Returns
    -------
    centre, halfwidth : float (log10 pixels, dex)
    """
    lr = np.log10(rh)
    order = np.argsort(mag)
    nb = max(min(len(lr), 10), int(np.ceil(cfg.bright_fraction * len(lr))))
    b = np.sort(lr[order[:nb]])
    w = cfg.window
    grid = np.arange(b[0] - 2 * w, b[-1] + 2 * w, w / 4.0)
    # the stars' peak as an excess over the broad galaxy distribution: the
    # density with a kernel of `window` minus the density with a kernel five
    # times as wide (both normalised), so that a locus on the rising flank of
    # the galaxies' sizes still makes a maximum
    dens = np.zeros(len(grid))
    for chunk in np.array_split(np.arange(len(b)), max(1, len(b) * len(grid) // 2_000_000)):
        d = grid[:, None] - b[None, chunk]
        dens += (np.exp(-0.5 * (d / w) ** 2) / w
                 - np.exp(-0.5 * (d / (5 * w)) ** 2) / (5 * w)).sum(axis=1)
    left = np.r_[-np.inf, dens[:-1]]
    right = np.r_[dens[1:], -np.inf]
    peaks = np.flatnonzero((dens > left) & (dens >= right)
                           & (dens >= cfg.peak_fraction * dens.max()))
    if not len(peaks):
        peaks = np.array([int(np.argmax(dens))])
    # from the smallest r_h up, the first peak as narrow as a stellar locus
    best = None
    for k in peaks:
        c, sig = _robust_centre(b, float(grid[k]), w, cfg.max_halfwidth / cfg.nsigma * 2.5)
        if cfg.nsigma * sig <= cfg.max_halfwidth:
            best = (c, sig)
            break
        if best is None or sig < best[1]:
            best = (c, sig)
    c, sig = best
    half = min(max(cfg.nsigma * sig, cfg.min_halfwidth), cfg.max_halfwidth)
    return c, half


def faint_end(lr, mag, centre, half, cfg):
    """Faintest magnitude before the locus merges with galaxies and noise (step 2).

    Returns the magnitude of the last band object before the first window
    whose side-band contamination exceeds ``merge_ratio`` (the faintest
    band object if it never does).
    """
    band = np.abs(lr - centre) <= half
    side = (np.abs(lr - centre) > half) & (np.abs(lr - centre) <= 3.0 * half)
    mb = np.sort(mag[band])
    ms = np.sort(mag[side])
    k = cfg.window_stars
    if len(mb) < k:
        return float(mb[-1]) if len(mb) else np.nan
    # side-band objects in every window of k consecutive band objects; the
    # side bands are twice as wide as the band: compare per unit width
    nside = np.searchsorted(ms, mb[k - 1:], "right") - np.searchsorted(ms, mb[:len(mb) - k + 1],
                                                                        "left")
    merged = np.flatnonzero(0.5 * nside > cfg.merge_ratio * k)
    if not len(merged):
        return float(mb[-1])
    i = int(merged[0])
    return float(mb[i - 1]) if i > 0 else float(mb[0])


def saturated(peak_raw, peak, flux, mag, cfg, known=None):
    """Saturated stars among locus candidates (step 3).

    Three signs, any of which marks a star: its raw peak reaches the given
    saturation level (``cfg.saturate`` times ``sat_fraction``); its raw peak
    sits on a *plateau* -- two or more of the brightest stars peak at the
    same value to within ``plateau_tol`` (pixels clipped at a common
    level); or its peak/flux ratio has dropped by more than ``sat_drop``
    (and 3 times the ratio's scatter) below the ratio shared by the
    fainter half of the stars (the peak stops growing with the flux).
    Every star at least as bright as the faintest saturated one is then
    rejected too.

    Parameters
    ----------
    peak_raw : ndarray
        Highest raw pixel (sky included) near each star, ADU.
    peak : ndarray
        Highest sky-subtracted pixel.
    flux, mag : ndarray
        Aperture flux and magnitude of the stars.
    cfg : StarSelectConfig
    known : ndarray of bool, optional
        Stars already known to be saturated (ksb-measure's SATURATED flag).

    Returns
    -------
    sat : ndarray of bool
        Saturated stars.
    mag_sat : float
        Magnitude of the faintest saturated star (NaN if none).
    level : float
        Saturation level used (header) or estimated (plateau, or the lowest
        raw peak of a flattened star), ADU; NaN if none.
    how : str
        "header", "plateau", "locus" or "none".
    """
    n = len(flux)
    sat = np.zeros(n, dtype=bool) if known is None else np.asarray(known, dtype=bool).copy()
    level, how = np.nan, "none"
    finite = np.isfinite(peak_raw)
    if cfg.saturate is not None:
        with np.errstate(invalid="ignore"):
            sat |= peak_raw >= cfg.sat_fraction * cfg.saturate
        level, how = float(cfg.saturate), "header"
    elif finite.sum() >= 2:
        top = float(np.max(peak_raw[finite]))
        with np.errstate(invalid="ignore"):
            plateau = peak_raw >= top * (1.0 - cfg.plateau_tol)
        if top > 0 and plateau.sum() >= 2:
            sat |= plateau
            level, how = top, "plateau"
    with np.errstate(invalid="ignore", divide="ignore"):
        ratio = peak / flux
    ok = np.isfinite(ratio) & (ratio > 0) & ~sat
    if ok.sum() >= 5:
        # the unsaturated line: the fainter half of the stars (bright ones may be saturated)
        ref = ok & (mag >= np.median(mag[ok]))
        r0 = float(np.median(ratio[ref]))
        spread = float(MAD_TO_SIGMA * np.median(np.abs(ratio[ref] / r0 - 1.0)))
        drop = max(cfg.sat_drop, 3.0 * spread)
        bright = ok & (mag < np.median(mag[ok]))
        flat = bright & (ratio < (1.0 - drop) * r0)
        if flat.any():
            if how == "none":
                level, how = float(np.min(peak_raw[flat])), "locus"
            sat |= flat
    if sat.any():
        mag_sat = float(np.max(mag[sat]))
        with np.errstate(invalid="ignore"):
            sat |= mag <= mag_sat
    else:
        mag_sat = np.nan
    return sat, mag_sat, level, how


def find_locus(rh, mag, clean, cfg, source="SHAPES"):
    """The stellar locus in the r_h - m diagram (steps 1 and 2).

    Parameters
    ----------
    rh, mag : ndarray
        Half-light radius (pixels) and magnitude of every object.
    clean : ndarray of bool
        Objects that passed the cuts of :mod:`ksb.selection`.
    cfg : StarSelectConfig
    source : str
        Name for error messages.

    Returns
    -------
    Locus (``mag_sat`` and ``sat_level`` not yet set)

    Raises
    ------
    InputError
        Too few clean objects to find a locus.
    """
    ok = clean & np.isfinite(rh) & (rh > 0) & np.isfinite(mag)
    if ok.sum() < 5:
        raise InputError(f"only {int(ok.sum())} clean objects with finite r_h and mag: "
                         "too few to find the stellar locus", source)
    r, m = rh[ok], mag[ok]
    how = {}
    if cfg.rh_min is not None and cfg.rh_max is not None:
        lo, hi = np.log10(cfg.rh_min), np.log10(cfg.rh_max)
        centre, half = 0.5 * (lo + hi), 0.5 * (hi - lo)
        how["rh"] = "option"
    else:
        sel = np.ones(len(m), dtype=bool)
        if cfg.mag_bright is not None:
            sel &= m >= cfg.mag_bright
        if cfg.mag_faint is not None:
            sel &= m <= cfg.mag_faint
        if sel.sum() < 5:
            raise InputError("fewer than 5 clean objects within the given magnitude range",
                             source)
        centre, half = locus_rh(r[sel], m[sel], cfg)
        lo, hi = centre - half, centre + half
        if cfg.rh_min is not None:
            lo = np.log10(cfg.rh_min)
        if cfg.rh_max is not None:
            hi = np.log10(cfg.rh_max)
        how["rh"] = "auto" if cfg.rh_min is None and cfg.rh_max is None else "auto+option"
    in_band = (np.log10(r) >= lo) & (np.log10(r) <= hi)
    if not in_band.any():
        raise InputError("no clean object inside the stellar locus r_h band", source)
    if cfg.mag_faint is not None:
        mag_faint, how["mag_faint"] = float(cfg.mag_faint), "option"
    else:
        lr = np.log10(r)
        sel = np.ones(len(m), dtype=bool) if cfg.mag_bright is None else m >= cfg.mag_bright
        mag_faint = faint_end(lr[sel], m[sel], 0.5 * (lo + hi), 0.5 * (hi - lo), cfg)
        how["mag_faint"] = "auto"
    if cfg.mag_bright is not None:
        mag_bright, how["mag_bright"] = float(cfg.mag_bright), "option"
    else:
        mag_bright, how["mag_bright"] = float(np.min(m[in_band])), "auto"
    return Locus(rh_centre=float(10 ** (0.5 * (lo + hi))), rh_min=float(10 ** lo),
                 rh_max=float(10 ** hi), mag_bright=mag_bright, mag_faint=mag_faint, how=how)


def in_locus(rh, mag, locus):
    """Objects inside the locus box (r_h band and magnitude range)."""
    with np.errstate(invalid="ignore"):
        return ((rh >= locus.rh_min) & (rh <= locus.rh_max)
                & (mag >= locus.mag_bright) & (mag <= locus.mag_faint))


def peak_pixels(image, x, y, sky, radius=2, mask=None):
    """Highest pixel within ``radius`` pixels (a square) of each position.

    Parameters
    ----------
    image : ndarray (ny, nx)
        The raw image (sky included); NaN pixels are ignored.
    x, y : ndarray
        1-based FITS positions.
    sky : ndarray
        Local sky level of each object (ADU).
    radius : int
        Half-size of the square searched.
    mask : ndarray of bool, optional
        Bad pixels, ignored.

    Returns
    -------
    peak_raw, peak : ndarray
        Highest raw pixel and the same minus the sky (NaN if none usable).
    """
    from ..stamps import BAD, OFF_IMAGE, PaddedImage

    n = len(x)
    if n == 0:
        return np.zeros(0), np.zeros(0)
    ok = np.isfinite(x) & np.isfinite(y)
    ix = np.rint(np.where(ok, x, 1.0) - 1.0).astype(np.int64)
    iy = np.rint(np.where(ok, y, 1.0) - 1.0).astype(np.int64)
    pad = int(radius) + 1
    ny, nx = image.shape
    ix = np.clip(ix, -pad, nx + pad - 1)
    iy = np.clip(iy, -pad, ny + pad - 1)
    vals, status = PaddedImage(image, pad, mask=mask).stamps(ix, iy, int(radius))
    vals = np.where((status & (OFF_IMAGE | BAD)) != 0, -np.inf, vals)
    raw = vals.max(axis=(1, 2))
    raw = np.where(np.isfinite(raw) & ok, raw, np.nan)
    return raw, raw - np.asarray(sky, dtype=float)


@dataclass(frozen=True)
class StarCandidates:
    """The objects inside the stellar locus box (:func:`locus_stars`).

    Attributes
    ----------
    locus : Locus
        The completed locus: bright end, ``mag_sat``, ``sat_level`` and
        ``how["saturation"]`` set.
    index : ndarray of int
        Rows of the SHAPES table inside the locus box.
    peak : ndarray
        Highest sky-subtracted pixel near each candidate.
    saturated : ndarray of bool
        Candidates rejected as saturated (step 3).
    usable : ndarray of bool
        Candidates that passed the cuts and are not saturated.
    """

    locus: Locus
    index: np.ndarray
    peak: np.ndarray
    saturated: np.ndarray
    usable: np.ndarray


def locus_stars(shapes, image, sel, reject_flags, cfg, mask=None, source="SHAPES"):
    """The stellar locus of a SHAPES table and the stars inside it (steps 1-3).

    Parameters
    ----------
    shapes : structured ndarray
        ksb-measure output (rh, mag, snr, x, y, flux, flags, and sky if
        measured).
    image : ndarray (ny, nx)
        The raw image (sky included), for the stars' peak pixels.
    sel : ksb.selection.Selection
        The step-3/4 cuts of ``shapes``.
    reject_flags : int
        The measurement flags those cuts reject
        (``SelectionConfig.reject_flags``).
    cfg : StarSelectConfig
    mask : ndarray of bool, optional
        Bad pixels.
    source : str
        Name for error messages.

    Returns
    -------
    StarCandidates

    Raises
    ------
    InputError
        No locus, or no usable star in it.
    """
    rh = np.asarray(shapes["rh"], dtype=float)
    mag = np.asarray(shapes["mag"], dtype=float)
    snr = np.asarray(shapes["snr"], dtype=float)
    flags = np.asarray(shapes["flags"])
    clean = sel.keep.copy()
    if cfg.snr_min is not None:
        with np.errstate(invalid="ignore"):
            clean &= snr >= cfg.snr_min
    locus = find_locus(rh, mag, clean, cfg, source)
    # saturated stars in the band are clean too when SATURATE is unknown, and
    # flagged SATURATED by ksb-measure otherwise: both belong to the locus box
    other = sel.reasons | (flags & reject_flags)
    only_sat = (~clean) & ((other & ~F.SATURATED) == 0) & ((flags & F.SATURATED) != 0)
    with np.errstate(invalid="ignore"):
        band = (rh >= locus.rh_min) & (rh <= locus.rh_max) & (mag <= locus.mag_faint)
    bright = band & (clean | only_sat)
    if locus.how.get("mag_bright") == "auto" and bright.any():
        locus = replace(locus, mag_bright=float(np.min(mag[bright])))
    cand = np.flatnonzero(in_locus(rh, mag, locus))
    rows = shapes[cand]
    sky = rows["sky"] if "sky" in rows.dtype.names else np.zeros(len(cand))
    peak_raw, peak = peak_pixels(image, rows["x"], rows["y"], sky, mask=mask)
    known = (rows["flags"] & F.SATURATED) != 0
    sat, mag_sat, sat_level, sat_how = saturated(peak_raw, peak, rows["flux"], rows["mag"],
                                                 cfg, known=known)
    locus = replace(locus, mag_sat=mag_sat, sat_level=sat_level,
                    how={**locus.how, "saturation": sat_how})
    usable = clean[cand] & ~sat
    if usable.sum() == 0:
        raise InputError(f"no usable star in the stellar locus (r_h {locus.rh_min:.3g}.."
                         f"{locus.rh_max:.3g} px, mag {locus.mag_bright:.3g}.."
                         f"{locus.mag_faint:.3g}); give the bounds with --rh-min/--rh-max/"
                         "--mag-bright/--mag-faint", source)
    return StarCandidates(locus=locus, index=cand, peak=peak, saturated=sat, usable=usable)
