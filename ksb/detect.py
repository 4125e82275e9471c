"""ksb-findpeaks' kernel: hierarchical peak finding (Erben et al. 2001, step 1).

Nick Kaiser's hfindpeaks (IMCAT), on images as they come from a telescope:

1. **Background.**  A smooth sky (:mod:`ksb.background`: SExtractor-style
   mesh of clipped modes, median-filtered, spline-interpolated) is
   subtracted, or a constant ``sky``; the sky noise sigma_sky is the
   median of the mesh cells' clipped sigma unless given.  NaN and masked
   pixels are set to the sky (zero after subtraction) for the filtering.
2. **Scale space.**  The image is smoothed with the Mexican hat W_d of
   filter radius rf (:mod:`ksb.scalespace`) for rf = rf_min exp(i dlnr)
   (IMCAT: 0.5 .. 20 px, dlnr = 0.2: 19 levels), by FFT.
3. **Significance.**  nu = smoothed value / sigma_d with sigma_d the rms of
   the smoothed white sky noise, sigma_sky sqrt(sum W_d^2) (the paper's
   eq. for sigma_d, evaluated on the discrete filter), or, with
   ``noise="measured"``, the robust rms of each smoothed image itself
   (right for correlated noise: resampled or co-added images).
4. **Peaks.**  In every smoothed image the strict local maxima of its 3x3
   neighbourhood with nu above ``nu_floor`` are found.  Their position is
   refined by the paper's Newton-Raphson step delta = -I'/I'' on the
   smoothed image, from 3x3 finite differences (on ln I where the patch is
   positive: near-Gaussian peaks are then located without bias even on the
   coarse grids of large filters); we take the full 2-D step -H^-1 grad I
   (the paper's delta_x = -I_x/I_xx, delta_y = -I_y/I_yy when I_xy = 0;
   without the cross term an object elongated along a diagonal would get
   a biased position), falling back to the paper's step where H is not
   negative definite.  The same local quadratic gives the sub-pixel peak
   value I_s.
5. **Trajectories.**  A peak at level i joins the trajectory whose peak at
   level i - 1 is nearest, if closer than ``link * rf_i`` (IMCAT's flink =
   1, the paper's "coincide within r_g"); each trajectory takes at most one
   peak per level (the nearest), the others start new trajectories.  A
   trajectory ends at the first level where it finds no peak.
6. **Objects.**  Each trajectory gives one object at its maximum of
   significance in scale, provided that maximum is not the trajectory's
   first or last point (as in IMCAT: this drops single-pixel spikes, whose
   nu peaks at rf_min, and objects bigger than rf_max).  The maximum is
   found on I_s / sigma_d, which varies smoothly with rf, and rf is
   interpolated there by a parabola through the three levels in ln rf.
   The reported nu is the paper's: the smoothed value of the peak pixel at
   that level over sigma_d.  (The sub-pixel value would lift pure-noise
   peaks at sub-pixel filter scales more than real objects: at the same
   false-detection rate it found fewer objects in the tests that chose it.)
   Objects with nu < nu_min are rejected.  Position and integer peak come
   from the chosen level.
   **Deblending** (``deblend="merge"``, the default): two objects closer
   than about twice their filter radius become one peak at the larger
   scales, so one trajectory (the one linked to the merged peak) goes on
   and the other ends; IMCAT's rule then loses the fainter one (its nu is
   still rising when it ends) and puts the other at the pair's merged
   peak, between the two.  A trajectory that splits across levels (it
   ends within ``merge_radius * rf`` of the next level's peak of a
   trajectory that also has a peak where it ends) is two objects when
   both branches reach nu >= nu_min below the merge: each at its nu
   maximum below the merge, even at the branch's top (:func:`_merges`;
   the position then from the level below, before the two peaks pull
   together).
   Branches that end below rf = 1 px (pixel noise on a neighbour) and
   branches near masked or saturated pixels (the ridge of a bleed trail)
   are not split off.  On the paper's SkyMaker fields this raises the
   completeness of galaxies with I < 24 from 0.93 to 0.98 at the same
   false-detection rate on pure noise (``make bench-findpeaks``).
   ``deblend="none"`` is IMCAT's rule.
7. **Scale rg.**  ksb-measure's weight sigma, rg = rg_per_rf * rf with
   rg_per_rf = 1.107 sqrt(2 / u*) = 1.2032 (ratio 2): for a circular
   Gaussian I ~ exp(-r^2 / a^2) the interpolated nu peak lies at
   rf = sqrt(u*) a / sqrt(2) (:func:`ksb.scalespace.gaussian_optimum`), and
   this gives rg = 1.107 a, the KSB r_g the paper (sect. 4) uses.
   (IMCAT's own 'rg' column is 0.66 rf, an empirical half-light radius.)
8. **Flags.**  DET_EDGE: the peak lies within ``footprint * rf`` of the
   image border; DET_MASKED / DET_SATURATED: a NaN or masked pixel / a
   pixel at or above ``saturate`` lies within ``footprint * rf`` of it.
   The footprint radius 2 rf is where W_d changes sign (1.92 rf), i.e. the
   positive core of the filter.

Everything is array operations: one loop over levels, no loop over
pixels or peaks; linking finds the nearest peak of the level before in a
grid of cells (:func:`ksb.neighbours.nearest`).
"""

from dataclasses import dataclass

import numpy as np

from . import background as bkg
from . import fft as sfft
from . import flags as F
from . import scalespace as ss
from . import schema
from .config import Config, param
from .errors import ConfigError, InputError, KsbValueError
from .neighbours import nearest
from .sky import robust_sigma

#: the largest |pixel - background| / sigma_sky the float32 filters resolve
DYNAMIC_RANGE = 1e8
#: pixels per block when the image is turned into the scale space's input (memory)
BLOCK = 1 << 16


@dataclass(frozen=True)
class FindConfig(Config):
    """Parameters of :func:`detect`: the ksb-findpeaks options.

    Each field is declared once, here (:func:`ksb.config.param`); the
    command line, YAML, --help and docs derive from it.  ``ratio`` (the
    paper's r_f = 2 of W_d), ``footprint`` (radius of the flags, in rf),
    ``merge_radius`` and ``merge_rf_min`` (deblending, :func:`_merges`) and
    ``zmax`` (the Fourier cut of the coarse grids, :mod:`ksb.scalespace`)
    are internal.
    """

    nu_min: float = param(4.0, "", "reject objects whose significance nu (at their best "
                          "scale) is below this (IMCAT -n; Erben et al. 2001, sect. 5: 4)",
                          ge=0.0, le=1e6)
    rf_min: float = param(0.5, "pix", "smallest filter radius rf (IMCAT -r)", ge=0.1,
                          le=1e4)
    rf_max: float = param(20.0, "pix", "filter radii run up to (not including) this",
                          ge=0.2, le=1e4)
    dlnr: float = param(0.2, "", "step in ln rf between filter levels (IMCAT -d)", ge=0.01,
                        le=1.0)
    link: float = param(1.0, "rf", "peaks of adjacent levels closer than link * rf belong "
                        "to the same object (IMCAT -l)", ge=0.1, le=100.0)
    noise: str = param("white", "", "sigma_d from sigma_sky and the filter (white pixel "
                       "noise, the paper's eq.) or the robust rms of each smoothed image "
                       "(measured: correlated noise, e.g. resampled or co-added images)",
                       choices=("white", "measured"))
    sigma_sky: float = param(None, "ADU", "sky noise sigma per pixel; default: median of "
                             "the background mesh cells' clipped sigma", ge=1e-30, le=1e30)
    sky: float = param(None, "ADU", "constant sky level to subtract instead of the mesh "
                       "background (0 for a sky-subtracted image)", ge=-1e30, le=1e30)
    back_size: int = param(64, "pix", "background mesh cell size (SExtractor BACK_SIZE)",
                           ge=4, le=65536)
    back_filter: int = param(3, "", "median filter of the background mesh, in cells "
                             "(SExtractor BACK_FILTERSIZE; 1 = none)", ge=1, le=99)
    nu_floor: float = param(None, "", "peaks below this nu are not followed across levels "
                            "(speed only); default 0.6 * nu_min (on a 2048^2 field and a "
                            "pure-noise image the objects found are the same as with a "
                            "floor of 1, to one object in 600)", ge=0.0, le=1e6)
    saturate: float = param(None, "ADU", "saturation level (before sky subtraction); "
                            "default: header SATURATE", ge=-1e30, le=1e30)
    rg_scale: str = param("ksb", "", "the weight scale rg written for ksb-measure: 'imcat' = "
                          f"{ss.IMCAT_RG_PER_RF:g} rf (IMCAT hfindpeaks' rg, which getshapes "
                          "weights with), 'ksb' = 1.107 a = 1.2032 rf for a circular "
                          "Gaussian exp(-r^2/a^2) (Erben et al. 2001, sect. 4)",
                          choices=("imcat", "ksb"))
    newton: str = param("hessian", "", "sub-pixel peak position: 'imcat' = the paper's "
                        "per-axis Newton-Raphson step -I_x/I_xx, -I_y/I_yy on the smoothed "
                        "image (IMCAT getpeaks), 'hessian' = the full 2-D step on ln I "
                        "(unbiased for tilted elongated peaks and on coarse grids)",
                        choices=("imcat", "hessian"))
    deblend: str = param("merge", "", "'merge' = a trajectory that splits across levels "
                         "(two peaks that merge into one at a larger rf) is two objects when "
                         "both branches reach nu >= nu_min below the merge, each at its "
                         "highest nu there; 'none' = one object per trajectory, at an "
                         "interior nu maximum (IMCAT hfindpeaks)", choices=("merge", "none"))
    ratio: float = ss.RATIO
    footprint: float = 2.0
    #: deblending (:func:`_merges`): the merged peak within this many rf of
    #: the branch that ends; branches ending below this rf (px) are not split off
    merge_radius: float = 4.0
    merge_rf_min: float = 1.0
    zmax: float = ss.ZMAX

    def check(self):
        if self.rf_max <= self.rf_min:
            raise ConfigError(f"{self.rf_max:g} must exceed rf_min ({self.rf_min:g})",
                              "rf_max")


@dataclass
class Detection:
    """What :func:`detect` returns.

    Attributes
    ----------
    peaks : structured ndarray
        The ``peaks`` table (:mod:`ksb.schema`), 1-based positions, sorted
        by decreasing nu.
    sky : ndarray or float
        Background subtracted (per pixel, or the constant given).
    sigma_sky : float
        Sky noise sigma used (ADU).
    rf, sigma_d : ndarray
        Filter radii of the levels and sigma_d at each (ADU).
    nbad, nsaturated : int
        NaN/masked and saturated pixels.
    trajectories : dict or None
        With ``detect(..., keep=True)``: every level's peaks (level, line
        = trajectory, nu, ..., 0-based positions) and what the flags need,
        from which :func:`reselect` makes the objects again under another
        ``nu_min`` or ``deblend`` without filtering the image again.
    """

    peaks: np.ndarray
    sky: object
    sigma_sky: float
    rf: np.ndarray
    sigma_d: np.ndarray
    nbad: int
    nsaturated: int
    trajectories: dict = None


def local_maxima(s, threshold, ny_valid=None, nx_valid=None):
    """3x3 local maxima of ``s`` above ``threshold`` (a number or an array like
    ``s``; not on the border).

    A maximum is higher than its neighbours; ties are broken by position (a
    pixel must be strictly higher than the neighbours before it in memory
    order, at least as high as those after it), so that an object centred
    exactly between two pixels, a symmetric case that float32 rounding
    makes an exact tie, still has one peak, and so has a flat plateau.
    Only rows < ny_valid and columns < nx_valid are searched (the rest is
    padding).  Pixels above the threshold are few: they are found with one
    comparison over the image, and compared with their 8 neighbours by
    flat-index gathers.

    Returns
    -------
    j, i : ndarray of int
        Row and column indices.
    """
    my, mx = s.shape
    jy = my - 1 if ny_valid is None else min(my - 1, ny_valid)
    ix = mx - 1 if nx_valid is None else min(mx - 1, nx_valid)
    if jy < 2 or ix < 2:
        return np.zeros(0, int), np.zeros(0, int)
    flat = s.ravel()
    # a per-pixel threshold (a weight map's sigma_d(x)) or one number
    idx = np.flatnonzero(flat > (np.ravel(threshold) if np.ndim(threshold) else threshold))
    j, i = np.divmod(idx, mx)
    ok = (j >= 1) & (j < jy) & (i >= 1) & (i < ix)
    idx = idx[ok]
    v = flat[idx]
    keep = np.ones(len(idx), dtype=bool)
    for off in (-1, -mx - 1, -mx, -mx + 1):  # neighbours before it: strictly lower
        keep &= flat[idx + off] < v
    for off in (1, mx - 1, mx, mx + 1):  # after it: lower or equal
        keep &= flat[idx + off] <= v
    idx = idx[keep]
    return np.divmod(idx, mx)


def _quadratic_peak(c, xm, xp, ym, yp, pp, pm, mp, mm):
    """Vertex offset (dy, dx) and value of the quadratic through a 3x3 patch.

    Central differences give the gradient g and Hessian H at the centre;
    the Newton-Raphson step is delta = -H^-1 g, with the vertex value
    c + g.delta / 2.  Where H is not negative definite or the step leaves
    the +-0.75 step box (a patch that is not peak-shaped, e.g. pure noise
    at sub-pixel filter scales), the paper's per-axis step -f'/f'' is used
    instead, which for a strict 3x3 maximum lies within +-0.5 and raises
    the value by at most an eighth of the centre's contrast.
    ``pp`` is the value at (+1, +1) in (y, x), ``pm`` at (+1, -1), etc.
    """
    fx, fy = 0.5 * (xp - xm), 0.5 * (yp - ym)
    fxx, fyy = xp - 2 * c + xm, yp - 2 * c + ym
    fxy = 0.25 * (pp - pm - mp + mm)
    det = fxx * fyy - fxy * fxy
    with np.errstate(divide="ignore", invalid="ignore"):
        nx_ = -(fyy * fx - fxy * fy) / det
        ny_ = -(fxx * fy - fxy * fx) / det
        ax = np.where(fxx < 0, -fx / fxx, 0.0)
        ay = np.where(fyy < 0, -fy / fyy, 0.0)
    full = (det > 0) & (fxx < 0) & (np.abs(nx_) <= 0.75) & (np.abs(ny_) <= 0.75)
    dx = np.where(full, nx_, np.clip(ax, -0.5, 0.5))
    dy = np.where(full, ny_, np.clip(ay, -0.5, 0.5))
    value = c + 0.5 * (fx * dx + fy * dy)
    return dy, dx, np.maximum(value, c)


def newton_step(s, j, i, method="hessian"):
    """Sub-grid position of the peak at grid point (j, i), and its value.

    The paper's Newton-Raphson step delta = -I'/I'' on the smoothed image
    ``s``, from 3x3 central differences (:func:`_quadratic_peak`).  Where
    the 3x3 values are all positive the step is taken on ln s instead: a
    smoothed object is close to a Gaussian near its peak, whose logarithm
    is exactly quadratic, so the offset is then nearly unbiased (for a peak
    of sigma 2 grid steps the bias drops from 0.013 to 0.003 steps), which
    matters on the coarse grids of the large filters.  The peak value (of
    the quadratic, or exp of it) is a smooth function of scale even when
    the grid point is half a step from the peak, which keeps nu(rf), and so
    rf at its maximum, accurate.

    With ``method="imcat"`` the offsets are instead the paper's per-axis
    step delta_x = -I_x/I_xx, delta_y = -I_y/I_yy on ``s`` itself (IMCAT's
    getpeaks; no step where |I_xx| is zero), while the value is the one
    above (it serves the choice of scale, not the position).

    Returns
    -------
    dy, dx : ndarray
        Offsets in grid steps.
    value : ndarray
        Interpolated peak value.
    """
    v = [s[j + a, i + b].astype(float) for a, b in
         ((0, 0), (0, -1), (0, 1), (-1, 0), (1, 0), (1, 1), (1, -1), (-1, 1), (-1, -1))]
    positive = np.min(v, axis=0) > 0
    dy, dx, value = _quadratic_peak(*v)
    if positive.any():
        with np.errstate(divide="ignore"):
            lv = [np.log(np.where(positive, a, 1.0)) for a in v]
        ly, lx, lval = _quadratic_peak(*lv)
        dy = np.where(positive, ly, dy)
        dx = np.where(positive, lx, dx)
        value = np.where(positive, np.exp(lval), value)
    if method == "imcat":
        c, xm, xp, ym, yp = v[:5]
        dx, dy = _axis_step(xm, c, xp), _axis_step(ym, c, yp)
    return dy, dx, value


def _axis_step(m, c, p):
    """The paper's Newton-Raphson step -f'/f'' along one axis (0 where f'' = 0)."""
    fpp = p - 2 * c + m
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.where(np.abs(fpp) > 1e-20, -0.5 * (p - m) / fpp, 0.0)


def link_peaks(prev_xy, new_xy, dmax):
    """Index into prev of the trajectory each new peak joins (-1: none).

    Each previous peak is taken by at most one new peak, the nearest.
    """
    out = np.full(len(new_xy), -1, dtype=np.int64)
    if len(prev_xy) == 0 or len(new_xy) == 0:
        return out
    dist, idx = nearest(prev_xy, new_xy, dmax)
    ok = np.flatnonzero(np.isfinite(dist))
    if len(ok) == 0:
        return out
    order = ok[np.argsort(dist[ok], kind="stable")]
    _, first = np.unique(idx[order], return_index=True)
    win = order[first]
    out[win] = idx[win]
    return out


class _Near:
    """Which points lie within a radius of a True pixel of ``pixels``.

    Only the boundary pixels of the True regions are kept (the nearest
    pixel of a region seen from outside is on its boundary); a point inside
    a region is caught by its own pixel.  Built once per image, asked for
    any points (:meth:`__call__`).
    """

    def __init__(self, pixels):
        self.pixels = pixels
        self.edge = None
        if pixels.any():
            py, px = np.nonzero(pixels & ~_erode(pixels))  # outside the image: False
            self.edge = np.column_stack([px, py])

    def __call__(self, x, y, radius):
        """Bool array: True where a True pixel is within ``radius`` of (x, y) (0-based)."""
        hit = np.zeros(len(x), dtype=bool)
        if len(x) == 0 or self.edge is None:
            return hit
        dist, _ = nearest(self.edge, np.column_stack([x, y]), float(np.max(radius)))
        hit = dist <= radius
        ix = np.clip(np.rint(x).astype(int), 0, self.pixels.shape[1] - 1)
        iy = np.clip(np.rint(y).astype(int), 0, self.pixels.shape[0] - 1)
        hit |= self.pixels[iy, ix]
        return hit


def _erode(pixels):
    """Binary erosion by the 3x3 cross, False beyond the border
    (``scipy.ndimage.binary_erosion(pixels)``)."""
    out = pixels.copy()
    out[1:] &= pixels[:-1]
    out[:-1] &= pixels[1:]
    out[:, 1:] &= pixels[:, :-1]
    out[:, :-1] &= pixels[:, 1:]
    out[0] = out[-1] = False
    out[:, 0] = out[:, -1] = False
    return out


def _empty():
    return schema.empty("peaks", 0)


def detect(image, cfg=None, mask=None, progress=None, weight=None, keep=False):
    """Find the objects in ``image`` (the paper's step 1, hfindpeaks).

    Parameters
    ----------
    image : ndarray (ny, nx)
        The image, ``image[iy, ix]`` at FITS (ix + 1, iy + 1); sky need not
        be subtracted; NaN = bad pixel.
    cfg : FindConfig, optional
    mask : ndarray of bool (ny, nx), optional
        True = bad pixel (in addition to NaN).
    progress : callable(int), optional
        Called with 1 after each filter level.
    weight : ndarray (ny, nx), optional
        Inverse variance per pixel (ADU^-2), 0 = bad pixel.  The noise of
        the smoothed image is then that of the pixel variances 1 / weight
        (:class:`ksb.scalespace.NoiseSpace`): sigma_d varies across the
        image, nu = smoothed value / sigma_d(x), and ``sigma_sky`` is not
        used (the returned one is the median of 1 / sqrt(weight)).
    keep : bool
        Keep the trajectories (``Detection.trajectories``, for
        :func:`reselect`).

    Returns
    -------
    Detection

    Raises
    ------
    InputError
        The image is not 2-D, has no good pixel, or its noise is zero where
        it is not constant (give ``sigma_sky``).
    """
    cfg = cfg or FindConfig()
    # float32 images stay float32 (no float64 copy); the arithmetic below is
    # float64 all the same, block by block
    img = np.asarray(image)
    if img.dtype not in (np.float32, np.float64):
        img = img.astype(float)
    if img.ndim != 2:
        raise InputError(f"image must be 2-D, not {img.ndim}-D")
    bad = ~np.isfinite(img)
    if mask is not None:
        mask = np.asarray(mask, dtype=bool)
        if mask.shape != img.shape:
            raise InputError(f"mask shape {mask.shape} differs from the image's {img.shape}")
        bad |= mask
    if weight is not None:
        weight = np.asarray(weight, dtype=float)
        if weight.shape != img.shape:
            raise InputError(f"weight map shape {weight.shape} differs from the image's "
                             f"{img.shape}")
        bad |= ~(weight > 0)
    if bad.all():
        raise InputError("image has no finite (unmasked) pixels")
    ny, nx = img.shape
    saturated = np.zeros_like(bad)
    if cfg.saturate is not None:
        with np.errstate(invalid="ignore"):
            saturated = np.isfinite(img) & (img >= np.float64(cfg.saturate))

    # 1. background and noise
    back = None
    if cfg.sky is None or cfg.sigma_sky is None:
        back = bkg.estimate(img, mesh=cfg.back_size, filter_size=cfg.back_filter,
                            mask=bad | saturated)
    sky = back.level if cfg.sky is None else float(cfg.sky)
    sigma_sky = back.sigma if cfg.sigma_sky is None else float(cfg.sigma_sky)
    noise = None
    if weight is not None:
        # pixel variances; bad pixels (set to the sky) and the padding carry no noise
        var = np.zeros(img.shape)
        np.divide(1.0, weight, out=var, where=~bad)
        sigma_sky = float(np.sqrt(np.median(var[~bad])))
    rf = ss.levels(cfg.rf_min, cfg.rf_max, cfg.dlnr)
    # 2. scale space on a fast FFT size (zero padding = sky): the
    # sky-subtracted image, bad pixels 0, made in float64 and stored as the
    # scale space's float32, block by block (no image-sized float64 array)
    py, px = sfft.next_fast_len(ny, real=True), sfft.next_fast_len(nx, real=True)
    work = np.zeros((py, px), np.float32)
    signal = False
    step = max(1, BLOCK // nx)
    for a in range(0, ny, step):
        b = min(a + step, ny)
        part = img[a:b].astype(np.float64)
        part -= sky if np.ndim(sky) == 0 else sky[a:b]
        part[bad[a:b]] = 0.0
        signal = signal or bool(part.any())
        work[a:b, :nx] = part
    del part
    if not np.isfinite(sigma_sky) or sigma_sky <= 0:
        if not signal:  # a constant image: nothing to find
            return Detection(_empty(), sky, float(sigma_sky), rf, np.full(len(rf), np.nan),
                             int(bad.sum()), int(saturated.sum()))
        raise InputError("the sky noise is zero (a noise-free image?): give sigma_sky")
    # The filters are float32 FFTs: their round-off, ~1e-7 of the brightest pixel
    # spread over the whole image, must stay far below the noise (a hot pixel of
    # 1e12 ADU on a sky of sigma 4 gave thousands of false peaks).
    peak = max(float(work.max()), -float(work.min()))
    if peak > DYNAMIC_RANGE * sigma_sky:
        raise InputError(f"pixel values reach {peak:.3g} ADU from the background, "
                         f"{peak / sigma_sky:.2g} times the sky noise: more than the "
                         f"{DYNAMIC_RANGE:.0e} the filters resolve (mask such pixels: NaN "
                         "or --mask)")
    space = ss.ScaleSpace(work, ratio=cfg.ratio, zmax=cfg.zmax)
    del work
    if weight is not None:
        noise = ss.NoiseSpace(np.pad(var, ((0, py - ny), (0, px - nx))) / sigma_sky**2,
                              ratio=cfg.ratio, zmax=cfg.zmax)
        del var
    floor = 0.6 * cfg.nu_min if cfg.nu_floor is None else cfg.nu_floor

    sigma_d = np.zeros(len(rf))
    cols = {k: [] for k in ("level", "line", "nu", "nus", "fs", "x", "y", "xpk", "ypk")}
    prev_xy = np.zeros((0, 2))
    prev_line = np.zeros(0, dtype=np.int64)
    next_line = 0
    for lev, r in enumerate(rf):
        s = None  # the last level's image is freed before the next is made
        s, (hy, hx) = space.smooth(r)
        # grid rows/columns that lie inside the image (not in the padding)
        jv = int(np.floor((ny - 1) / hy)) + 1
        iv = int(np.floor((nx - 1) / hx)) + 1
        if cfg.noise == "measured":
            # robust rms over <= 250000 grid points in the image, off bad pixels
            stride = max(1, int(np.sqrt(jv * iv / 250_000)))
            jj, ii = np.arange(0, jv, stride), np.arange(0, iv, stride)
            rows = np.minimum(np.rint(jj * hy).astype(int), ny - 1)
            cols_ = np.minimum(np.rint(ii * hx).astype(int), nx - 1)
            sub = s[np.ix_(jj, ii)][~bad[np.ix_(rows, cols_)]]
            sigma_d[lev] = robust_sigma(sub) if sub.size > 50 else np.nan
        else:
            sigma_d[lev] = sigma_sky * ss.sigma_d_discrete(r, (py, px), cfg.ratio)
        if not sigma_d[lev] > 1e-12 * sigma_sky:  # filter larger than the image, or no data
            prev_xy, prev_line = np.zeros((0, 2)), np.zeros(0, dtype=np.int64)
            if progress is not None:
                progress(1)
            continue
        if noise is None:
            j, i = local_maxima(s, floor * sigma_d[lev], jv, iv)
            sd = sigma_d[lev]
        else:
            sd_map = _noise_on_grid(noise, r, s, (hy, hx), (ny, nx), bad, cfg, sigma_d[lev])
            j, i = local_maxima(s, floor * sd_map, jv, iv)
            sd = sd_map[j, i]
        dy, dx, fs = newton_step(s, j, i, cfg.newton)
        x = (i + dx) * hx
        y = (j + dy) * hy
        xy = np.column_stack([x, y])
        link = link_peaks(prev_xy, xy, cfg.link * r)
        line = np.full(len(j), -1, dtype=np.int64)
        line[link >= 0] = prev_line[link[link >= 0]]
        new = line < 0
        line[new] = next_line + np.arange(new.sum())
        next_line += int(new.sum())
        found = {"level": np.full(len(j), lev), "line": line,
                 "nu": s[j, i] / sd,  # the paper's nu: the peak pixel
                 "nus": fs / sd,  # sub-pixel peak value: smooth in rf
                 "fs": fs, "x": x, "y": y,
                 "xpk": np.rint(i * hx).astype(int), "ypk": np.rint(j * hy).astype(int)}
        for k, v in found.items():
            cols[k].append(v)
        prev_xy, prev_line = xy, line
        if progress is not None:
            progress(1)
    del space

    if not cols["level"]:  # no level could be filtered: every filter outgrew the image
        raise InputError(f"every filter radius ({rf[0]:.3g} ... {rf[-1]:.3g} px) is too "
                         f"large for a {nx} x {ny} image: lower --rf-min and --rf-max")
    tr = {k: np.concatenate(v) for k, v in cols.items()}
    tr["near"] = (_Near(bad), _Near(saturated))
    tr["shape"] = bad.shape
    peaks = _select(tr, rf, cfg)
    return Detection(peaks, sky, float(sigma_sky), rf, sigma_d, int(bad.sum()),
                     int(saturated.sum()), tr if keep else None)


def _select(tr, rf, cfg):
    """The flagged, 1-based objects of the trajectories ``tr`` under ``cfg``."""
    near_bad, near_saturated = tr["near"]

    def flagged(x, y, r):
        return near_bad(x, y, r) | near_saturated(x, y, r)

    peaks = _objects(tr, rf, cfg, flagged)
    _set_flags(peaks, near_bad, near_saturated, tr["shape"], cfg)
    return peaks


def reselect(det, cfg):
    """The peaks table of a :func:`detect` result (``keep=True``) under another config.

    Only what acts after the filtering may differ from the config the
    image was detected with: ``nu_min`` (not below that run's ``nu_floor``),
    ``deblend``, ``rg_scale``; the table is what :func:`detect` with ``cfg``
    would give.  (Benchmarks: the objects at many thresholds from one run.)
    """
    if det.trajectories is None:
        raise KsbValueError("detect(..., keep=True) keeps the trajectories", "det")
    return _select(det.trajectories, det.rf, cfg)


def _noise_on_grid(noise, rf, s, step, shape, bad, cfg, sigma_d_white):
    """sigma_d at every point of the smoothed image's grid, for a weight map.

    ``sigma_d_white`` is sigma_d for white noise of the median pixel sigma
    (or, with ``noise="measured"``, the robust rms of the smoothed image);
    it is scaled by sqrt((V * K)(x)) / median sigma (:class:`NoiseSpace`).
    Points where the smoothed image has (almost) no noise (all their pixels
    bad) get an infinite sigma_d: nothing is detected there.
    """
    ny, nx = shape
    hy, hx = step
    rel, (gy, gx) = noise.relative(rf)
    # the nearest point of rel's (finer) grid to each point of s's
    ry = np.minimum(np.rint(np.arange(s.shape[0]) * hy / gy).astype(int), rel.shape[0] - 1)
    rx = np.minimum(np.rint(np.arange(s.shape[1]) * hx / gx).astype(int), rel.shape[1] - 1)
    rel = rel[np.ix_(ry, rx)]
    rows = np.rint(np.arange(s.shape[0]) * hy).astype(int)
    cols = np.rint(np.arange(s.shape[1]) * hx).astype(int)
    if cfg.noise == "measured":
        # the robust rms of the whitened smoothed image sets the scale
        inside = ~bad[np.ix_(np.minimum(rows, ny - 1), np.minimum(cols, nx - 1))]
        inside &= (rows < ny)[:, None] & (cols < nx)[None, :] & (rel > 0)
        white = s[inside] / np.sqrt(rel[inside])
        sigma_d_white = robust_sigma(white) if white.size > 50 else np.nan
    with np.errstate(divide="ignore", invalid="ignore"):
        out = sigma_d_white * np.sqrt(rel)
    out[~(rel > 1e-6)] = np.inf
    return out


def _objects(p, rf, cfg, flagged=None):
    """One object per trajectory at its nu maximum in scale (table, 0-based).

    With ``cfg.deblend == "merge"`` trajectories that merge are split
    first (:func:`_merges`): both branches are objects at their maxima
    below the merge, also when that is a branch's last point.
    ``flagged(x, y, radius)``: which points lie within radius of a masked
    or saturated pixel (no split there).  A branch whose maximum is at its
    top takes its position from the level below.
    """
    n = len(p["nu"])
    if n == 0:
        return _empty()
    nlev = len(rf)
    nline = int(p["line"].max()) + 1
    # table[line, level]: the index of the line's peak at that level (-1: none);
    # a line's levels are contiguous, first[line] .. last[line]
    table = np.full((nline, nlev), -1, dtype=np.int64)
    table[p["line"], p["level"]] = np.arange(n)
    has = table >= 0
    first = np.argmax(has, axis=1)
    last = nlev - 1 - np.argmax(has[:, ::-1], axis=1)
    top = last.copy()         # the highest level of each line's object window
    end_ok = np.zeros(nline, dtype=bool)  # may the maximum sit at the window's top?
    if cfg.deblend == "merge":
        _merges(p, rf, cfg, table, first, last, top, end_ok, flagged)
    # the best level in each window: the first maximum of the sub-pixel nu
    levels = np.arange(nlev)
    inside = has & (levels[None, :] <= top[:, None])
    nus = np.where(inside, p["nus"][np.maximum(table, 0)], -np.inf)
    lev_best = np.argmax(nus, axis=1)
    lines = np.arange(nline)
    best = table[lines, lev_best]
    lo = np.where(lev_best > first, table[lines, np.maximum(lev_best - 1, 0)], -1)
    hi = np.where(lev_best < top, table[lines, np.minimum(lev_best + 1, nlev - 1)], -1)
    # not at the first point (single-pixel spikes peak at rf_min), nor at the
    # last unless the window was cut by a merge or the line merged
    # (otherwise: bigger than rf_max, or no object); never at the first or last level
    ok = (lo >= 0) & ((hi >= 0) | end_ok) & (lev_best > 0) & (lev_best < nlev - 1)
    # position: of the chosen level, but of the level below for a branch
    # whose maximum is at its top, where a merge cut it (there the two
    # peaks have begun to pull together: half the offset from the truth)
    pos = np.where((hi < 0) & end_ok, lo, best)[ok]
    best, lo, hi = best[ok], lo[ok], hi[ok]
    two = hi >= 0  # the parabola needs both neighbours; else the level itself
    hi_ = np.where(two, hi, best)
    # the scale of maximum significance: parabola in ln rf through the
    # sub-pixel peak values (smooth in rf, unlike the grid values)
    n0, nm, np_ = p["nus"][best], p["nus"][lo], p["nus"][hi_]
    curv = 2 * n0 - nm - np_
    with np.errstate(divide="ignore", invalid="ignore"):
        d = np.where(curv > 0, 0.5 * (np_ - nm) / curv, 0.0)
    d = np.where(two, np.clip(d, -0.5, 0.5), 0.0)
    nu = p["nu"][best]
    f0, fm, fp = p["fs"][best], p["fs"][lo], p["fs"][hi_]
    fs = f0 + 0.5 * d * (fp - fm) + 0.5 * d * d * (fp - 2 * f0 + fm)
    rf_best = rf[p["level"][best]] * np.exp(d * cfg.dlnr)
    keep = nu >= cfg.nu_min
    best, nu, fs, rf_best, pos = best[keep], nu[keep], fs[keep], rf_best[keep], pos[keep]
    srt = np.argsort(-nu, kind="stable")
    best, nu, fs, rf_best, pos = best[srt], nu[srt], fs[srt], rf_best[srt], pos[srt]
    out = schema.empty("peaks", len(best))
    out["id"] = np.arange(1, len(best) + 1)
    out["x"] = p["x"][pos]
    out["y"] = p["y"][pos]
    out["xpeak"] = p["xpk"][pos]
    out["ypeak"] = p["ypk"][pos]
    out["nu"] = nu
    out["rf"] = rf_best
    out["rg"] = rg_per_rf(cfg) * rf_best
    out["flux"] = ss.flux_per_fs(cfg.ratio) * fs * rf_best**2
    out["flags"] = 0
    return out


def _merges(p, rf, cfg, table, first, last, top, end_ok, flagged=None):
    """Split the trajectories where two significant ones merge (deblending).

    Going up in scale, two peaks that the filter can no longer separate
    become one: the trajectory linked to the merged peak goes on (A), the
    other (B) ends.  B merged into A at level L + 1 when B's last peak is
    at level L (below the last level, and at rf >= ``merge_rf_min``: finer
    branches are pixel noise on a neighbour), the nearest peak of level
    L + 1 lies within ``merge_radius * rf`` of it and belongs to a
    trajectory A that has a peak at level L too.  When both branches are
    significant (the highest nu of each up to level L >= nu_min), the
    trajectory splits into two objects: each branch is an object at its
    maximum up to level L, also when that is the branch's top (its nu was
    still rising when the merge came); the merged part above is neither
    (it is the pair).  Merges are taken level by level upwards, so that a
    branch cut by an earlier merge is judged on its part below it.  No
    trajectory is split where a masked or saturated pixel lies within the
    ``footprint`` of either branch (``flagged``): the ridge of a bleed
    trail or of a saturated core has many peaks of high nu, all one object.
    Modifies ``top`` (the highest level of each trajectory's object window)
    and ``end_ok`` (the maximum may sit at that top) in place.
    """
    nlev = len(rf)
    # running maximum of nu along each line's levels (-inf where no peak)
    nu = np.where(table >= 0, p["nu"][np.maximum(table, 0)], -np.inf)
    runmax = np.maximum.accumulate(nu, axis=1)
    for lev in range(nlev - 1):
        if rf[lev] < cfg.merge_rf_min:  # finer branches: pixel noise on a neighbour
            continue
        ending = np.flatnonzero(last == lev)
        ending = ending[runmax[ending, np.minimum(top[ending], lev)] >= cfg.nu_min]
        nxt = table[:, lev + 1]
        nxt_lines = np.flatnonzero(nxt >= 0)
        if len(ending) == 0 or len(nxt_lines) == 0:
            continue
        pb = table[ending, lev]
        pk = nxt[nxt_lines]
        dist, j = nearest(np.column_stack([p["x"][pk], p["y"][pk]]),
                          np.column_stack([p["x"][pb], p["y"][pb]]),
                          cfg.merge_radius * rf[lev + 1])
        hit = np.isfinite(dist)
        b, a = ending[hit], nxt_lines[j[hit]]
        pb = pb[hit]
        pa = table[a, lev]
        ok = pa >= 0  # A was a separate peak at level L
        b, a, pb, pa = b[ok], a[ok], pb[ok], pa[ok]
        if flagged is not None and len(b):
            r = np.full(len(b), cfg.footprint * rf[lev])
            clean = ~(flagged(p["x"][pb], p["y"][pb], r) | flagged(p["x"][pa], p["y"][pa], r))
            b, a = b[clean], a[clean]
        sig_a = runmax[a, np.minimum(top[a], lev)] >= cfg.nu_min  # B's was checked above
        b, a = b[sig_a], a[sig_a]
        end_ok[b] = True
        cut = a[top[a] > lev]  # A's window ends below the merge
        top[cut] = lev
        end_ok[cut] = True


def rg_per_rf(cfg):
    """rg / rf of the ``rg_scale`` of ``cfg`` (a :class:`FindConfig`)."""
    return ss.IMCAT_RG_PER_RF if cfg.rg_scale == "imcat" else ss.rg_per_rf(cfg.ratio)


def _set_flags(peaks, near_bad, near_saturated, shape, cfg):
    """DET_EDGE, DET_MASKED, DET_SATURATED; then 0-based -> 1-based."""
    if len(peaks) == 0:
        return
    ny, nx = shape
    x, y = peaks["x"], peaks["y"]
    rad = cfg.footprint * peaks["rf"]
    edge = (x < rad) | (y < rad) | (x > nx - 1 - rad) | (y > ny - 1 - rad)
    flags = np.where(edge, F.DET_EDGE, 0)
    flags |= np.where(near_bad(x, y, rad), F.DET_MASKED, 0)
    flags |= np.where(near_saturated(x, y, rad), F.DET_SATURATED, 0)
    peaks["flags"] = flags.astype(np.int32)
    for c in ("x", "y", "xpeak", "ypeak"):
        peaks[c] += 1


def findpeaks(image, cfg=None, mask=None, progress=None, weight=None):
    """The peaks table of ``image`` (:func:`detect`'s ``peaks``).

    The array kernel: :func:`ksb.api.findpeaks` also reads a file, its
    header (SATURATE) and WCS, as ksb-findpeaks does.
    """
    return detect(image, cfg, mask, progress, weight=weight).peaks
