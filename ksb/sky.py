"""Robust sky statistics: level and noise from pixels with objects in them.

The local sky of an object is estimated, as in SExtractor, from an annulus
of pixels around it: clipped at median +- 3 sigma until stable, then the
mode estimate ``2.5 median - 1.5 mean``, falling back to the median where
the distribution is too skewed for it to be trusted
((mean - median) / sigma > 0.3, SExtractor's rule).

All objects are done at once on an (N, m) array: each row is sorted once,
after which the clipped sample is a window [lo, hi) of the sorted row, so
that medians and percentiles are index look-ups and each clipping step is a
vectorised binary search.  sigma is the half-distance between the 15.87 and 84.13 percentiles
of the window (robust, and exact for a Gaussian), corrected for the
truncation of the clipping.
"""

import math

import numpy as np

from .errors import KsbValueError

MAD_TO_SIGMA = 1.482602218505602
_P_LO, _P_HI = 0.15865525393145707, 0.8413447460685429


def _clip_correction(nsig):
    """sigma of a Gaussian over the std of the same Gaussian clipped at +-nsig.

    The standard library's erf (the same values as scipy.special.erf's, and
    no 0.3-0.5 s import of scipy.special in every ksb-measure run).
    """
    phi = np.exp(-0.5 * nsig**2) / np.sqrt(2 * np.pi)
    inside = math.erf(nsig / np.sqrt(2))
    return 1.0 / np.sqrt(1.0 - 2.0 * nsig * phi / inside)


def _quantile(s, lo, n, q):
    """Linear-interpolated quantile q of the window s[lo:lo+n] of each row."""
    m = s.shape[1]
    pos = lo + q * np.maximum(n - 1, 0)
    i0 = np.floor(pos).astype(np.int64)
    frac = pos - i0
    base = np.arange(len(s)) * m  # flat indices: one gather, no 2-D fancy index
    v0 = s.ravel()[base + np.minimum(i0, m - 1)]
    v1 = s.ravel()[base + np.minimum(i0 + 1, m - 1)]
    return v0 + frac * (v1 - v0)


def _row_searchsorted(s, v, side):
    """Per-row ``np.searchsorted(s[i], v[i], side)`` for row-sorted ``s``.

    A vectorised binary search: log2(m) steps over all rows at once.
    """
    n_obj, m = s.shape
    lo = np.zeros(n_obj, dtype=np.int64)
    hi = np.full(n_obj, m, dtype=np.int64)
    flat = s.ravel()
    base = np.arange(n_obj) * m
    less = np.less if side == "left" else np.less_equal
    for _ in range(int(m).bit_length() + 1):  # ceil(log2(m + 1)) steps close every row
        active = lo < hi
        if not active.any():
            break
        mid = (lo + hi) // 2
        with np.errstate(invalid="ignore"):
            go_right = less(flat[base + np.minimum(mid, m - 1)], v)
        go_right &= active
        np.copyto(lo, mid + 1, where=go_right)
        go_right ^= active  # active and not going right
        np.copyto(hi, mid, where=go_right)
    return lo


def clipped_stats(values, nsig=3.0, iters=5, min_pixels=8):
    """Sigma-clipped level (mode estimate), sigma and count per row.

    Parameters
    ----------
    values : ndarray (N, m)
        Pixel values; NaN are ignored.
    nsig : float
        Clipping threshold in sigma.
    iters : int
        Maximum clipping iterations (stops earlier when stable).
    min_pixels : int
        Rows with fewer good pixels get NaN.

    Returns
    -------
    level, sigma : ndarray (N,)
        Sky level (SExtractor mode estimate) and robust standard deviation.
    npix : ndarray (N,) of int
        Pixels kept after clipping.
    """
    a = np.asarray(values)
    if a.dtype != np.float32:  # float32 pixels are sorted as they are (below)
        a = a.astype(float, copy=False)
    if a.ndim != 2:
        raise KsbValueError(f"must be 2-D (objects, pixels), not {a.ndim}-D", "values")
    n_obj, m = a.shape
    if m == 0 or n_obj == 0:
        nan = np.full(n_obj, np.nan)
        return nan, nan.copy(), np.zeros(n_obj, dtype=int)
    # bad values last; float32 rows are sorted in float32 (several times
    # faster) and then widened: the same sorted float64 values
    s = np.where(np.isfinite(a), a, np.inf)
    s.sort(axis=1)
    s = s.astype(float, copy=False)
    finite = np.isfinite(s)
    lo = np.zeros(n_obj, dtype=int)
    nfin = finite.sum(axis=1)
    hi = nfin.copy()
    s0 = np.where(finite, s, 0.0)
    corr = _clip_correction(nsig)
    for it in range(iters):
        n = hi - lo
        med = _quantile(s0, lo, n, 0.5)
        sig = 0.5 * (_quantile(s0, lo, n, _P_HI) - _quantile(s0, lo, n, _P_LO))
        if it > 0:
            sig = sig * corr  # the window is a clipped Gaussian
        new_lo = _row_searchsorted(s, med - nsig * sig, "left")
        new_hi = np.minimum(_row_searchsorted(s, med + nsig * sig, "right"), nfin)
        flat = sig <= 0  # noise-free: keep everything
        new_lo[flat] = lo[flat]
        new_hi[flat] = hi[flat]
        if np.array_equal(new_lo, lo) and np.array_equal(new_hi, hi):
            break
        lo, hi = new_lo, new_hi
    n = hi - lo
    med = _quantile(s0, lo, n, 0.5)
    idx = np.arange(m)[None, :]
    outside = (idx < lo[:, None]) | (idx >= hi[:, None])
    with np.errstate(invalid="ignore", divide="ignore"):
        # sums over the whole row with zeros outside the window, in place
        # (s0 is not needed any more)
        s0[outside] = 0.0
        mean = s0.sum(axis=1) / n
        s0 -= mean[:, None]
        np.square(s0, out=s0)
        s0[outside] = 0.0
        var = s0.sum(axis=1) / np.maximum(n - 1, 1)
        std = np.sqrt(np.maximum(var, 0.0)) * corr
        mode = 2.5 * med - 1.5 * mean
        skewed = (mean - med) > 0.3 * std
        level = np.where(skewed | (std == 0), med, mode)
    few = n < min_pixels
    level[few] = np.nan
    std[few] = np.nan
    return level, std, n


def robust_sigma(values, nsig=3.0, iters=10):
    """Sigma-clipped standard deviation of a 1-D sample (NaN ignored)."""
    v = np.asarray(values, dtype=float).ravel()
    if v.size == 0:
        return np.nan
    return float(clipped_stats(v[None, :], nsig, iters, min_pixels=2)[1][0])
