"""A smooth sky background and the sky noise, from an image full of objects.

The method is SExtractor's (Bertin & Arnouts 1996, sect. 3.1), as sep also
does it:

1. the image is cut into a mesh of cells of about ``mesh`` x ``mesh``
   pixels; in each cell the pixels are sigma-clipped at +-3 sigma until
   stable and the sky is SExtractor's mode estimate ``2.5 median - 1.5
   mean`` (the median where the clipped distribution is too skewed),
   with :func:`ksb.sky.clipped_stats` doing all cells at once;
2. cells with too few good pixels are filled from their nearest good
   neighbour, and the mesh is median-filtered (``filter_size`` cells) so
   that a cell dominated by one big object does not dent the sky; both are
   done about the mesh's best-fitting plane, so that a sky gradient
   survives at the borders and across masked regions;
3. the mesh is interpolated to every pixel with a bicubic spline through
   the cell centres (a separable natural cubic spline, evaluated as two
   small matrix products), continued by its end polynomials over the half
   cell between the outermost centres and the borders.

The sky noise ``sigma`` is the median over the cells of the clipped sigma:
robust against cells that hold objects, gradients or masked regions.

Only a regular subsample of each cell's pixels is used (``step``), which
leaves the estimates unbiased and costs a fraction of the time: the mode
of ~1000 pixels is already good to ~0.05 sigma per cell, and the median
filter and the spline average over several cells.
"""

from dataclasses import dataclass

import numpy as np

from .errors import InputError, KsbValueError
from .sky import clipped_stats


@dataclass
class Background:
    """A background estimate (returned by :func:`estimate`).

    Attributes
    ----------
    level : ndarray (ny, nx)
        Sky level at every pixel (ADU), float64.
    sigma : float
        Robust sky noise per pixel (ADU): median of the cells' clipped sigma.
    mesh_level, mesh_sigma : ndarray (ncy, ncx)
        Per-cell values after filling and median filtering (level) and the
        raw per-cell clipped sigma (NaN where a cell had too few pixels).
    """

    level: np.ndarray
    sigma: float
    mesh_level: np.ndarray
    mesh_sigma: np.ndarray


def _cells(n, mesh, step):
    """Number of cells and their (equal) size along an axis of n pixels.

    The size is a multiple of ``step`` so that the subsample is regular;
    the last cell may be partial (its missing pixels are NaN).
    """
    ncell = max(1, round(n / mesh))
    size = step * int(np.ceil(n / (ncell * step)))
    ncell = int(np.ceil(n / size))
    return ncell, size


def _plane(mesh):
    """Least-squares plane a + b x + c y through the finite cells."""
    ny, nx = mesh.shape
    yy, xx = np.mgrid[0:ny, 0:nx]
    design = np.column_stack([np.ones(mesh.size), xx.ravel(), yy.ravel()])
    ok = np.isfinite(mesh.ravel())
    if ok.sum() < 3:
        return np.full(mesh.shape, np.nanmedian(mesh))
    coef, *_ = np.linalg.lstsq(design[ok], mesh.ravel()[ok], rcond=None)
    return (design @ coef).reshape(mesh.shape)


def _fill_and_filter(mesh, size):
    """Fill NaN cells and median-filter the mesh, both about its plane.

    A missing cell takes the plane plus the residual of its nearest good
    cell (copying the neighbour's value would flatten a sky gradient over
    a masked region).  Median filtering the values themselves would clip a
    gradient at the mesh borders and corners (a border cell is an extreme
    of its neighbourhood); filtering the residual from the plane leaves
    gradients intact and still removes cells dented by a big object.
    """
    plane = _plane(mesh)
    resid = mesh - plane
    bad = ~np.isfinite(resid)
    if bad.any() and not bad.all():
        from scipy import ndimage  # only here: its import costs a tenth of a second
        idx = ndimage.distance_transform_edt(bad, return_distances=False, return_indices=True)
        resid = resid[tuple(idx)]
    if size > 1 and min(mesh.shape) > 1:
        resid = median_filter(resid, size)
    return plane + resid


def median_filter(a, size):
    """Median of each ``size`` x ``size`` window of the 2-D ``a``, edges repeated.

    ``scipy.ndimage.median_filter(a, size=size, mode="nearest")`` exactly
    (the element of rank n // 2 of the n = size^2 values, the window's
    origin at size // 2), on the small background mesh, without importing
    scipy.ndimage.  ``a`` must be finite.
    """
    before = size // 2
    pad = np.pad(a, ((before, size - 1 - before),) * 2, mode="edge")
    win = np.lib.stride_tricks.sliding_window_view(pad, (size, size))
    win = win.reshape(a.shape + (size * size,))
    k = (size * size) // 2
    return np.partition(win, k, axis=-1)[..., k]


def _tridiagonal_solve(dl, d, du, b):
    """Solve the tridiagonal system (sub-, main, super-diagonal) for the columns of b.

    Gaussian elimination with partial pivoting, row by row over all
    right-hand sides at once: LAPACK's ``gtsv`` step for step (the same
    operations in the same order, so the same numbers as
    ``scipy.linalg.solve_banded``; a spline's system is small, the loop is
    over its rows).
    """
    dl, d, du, b = (np.array(a, dtype=float) for a in (dl, d, du, b))
    n = len(d)
    du2 = np.zeros(max(n - 2, 0))  # fill-in of the second super-diagonal by row swaps
    for i in range(n - 1):
        if abs(d[i]) >= abs(dl[i]):
            if d[i] == 0:
                raise KsbValueError("singular spline system", "centres")
            fact = dl[i] / d[i]
            d[i + 1] = d[i + 1] - fact * du[i]
            b[i + 1] = b[i + 1] - fact * b[i]
        else:  # swap rows i and i + 1
            fact = d[i] / dl[i]
            d[i] = dl[i]
            temp = d[i + 1]
            d[i + 1] = du[i] - fact * temp
            if i < n - 2:
                du2[i] = du[i + 1]
                du[i + 1] = -fact * du2[i]
            du[i] = temp
            row = b[i].copy()
            b[i] = b[i + 1]
            b[i + 1] = row - fact * b[i + 1]
    if d[n - 1] == 0:
        raise KsbValueError("singular spline system", "centres")
    b[n - 1] = b[n - 1] / d[n - 1]
    if n > 1:
        b[n - 2] = (b[n - 2] - du[n - 2] * b[n - 1]) / d[n - 2]
    for i in range(n - 3, -1, -1):
        b[i] = (b[i] - du[i] * b[i + 1] - du2[i] * b[i + 2]) / d[i]
    return b


def natural_spline_matrix(x, pix):
    """Matrix A (len(pix), len(x)): A @ v is the natural cubic spline through (x, v) at pix.

    The spline's first derivatives s at the knots solve the tridiagonal
    system of C^2 continuity with zero second derivative at both ends; each
    interval is the cubic Hermite polynomial of its end values and
    slopes, and points outside [x_0, x_-1] follow the end polynomials.
    The arithmetic is scipy's ``CubicSpline(x, eye, bc_type="natural")``
    (its system, its solver's steps, its power-basis evaluation), so the
    matrix is the same to the last bit, without importing scipy.interpolate
    (a quarter of a second per ksb-findpeaks run).  Needs len(x) >= 3.
    """
    x = np.asarray(x, dtype=float)
    m = len(x)
    y = np.eye(m)
    dx = np.diff(x)
    dxr = dx[:, None]
    slope = np.diff(y, axis=0) / dxr
    d = np.empty(m)
    d[1:-1] = 2 * (dx[:-1] + dx[1:])
    du = np.empty(m - 1)
    du[1:] = dx[:-1]
    dl = np.empty(m - 1)
    dl[:-1] = dx[1:]
    b = np.empty((m, m))
    b[1:-1] = 3 * (dxr[1:] * slope[:-1] + dxr[:-1] * slope[1:])
    zero = np.zeros(m)  # the natural ends: second derivative 0
    d[0], du[0] = 2 * dx[0], dx[0]
    b[0] = -0.5 * zero * dx[0] ** 2 + 3 * (y[1] - y[0])
    d[-1], dl[-1] = 2 * dx[-1], dx[-1]
    b[-1] = 0.5 * zero * dx[-1] ** 2 + 3 * (y[-1] - y[-2])
    s = _tridiagonal_solve(dl, d, du, b)
    # cubic Hermite coefficients per interval, highest power first
    t = (s[:-1] + s[1:] - 2 * slope) / dxr
    c0, c1, c2, c3 = t / dxr, (slope - s[:-1]) / dxr - t, s[:-1], y[:-1]
    pix = np.asarray(pix, dtype=float)
    k = np.clip(np.searchsorted(x, pix, side="right") - 1, 0, m - 2)  # end intervals extend
    u = (pix - x[k])[:, None]
    u2 = u * u
    return (((0.0 + c3[k]) + c2[k] * u) + c1[k] * u2) + c0[k] * (u2 * u)


def spline_matrix(centres, n):
    """Matrix A (n, len(centres)): A @ v interpolates v to pixels 0..n-1.

    A natural cubic spline through the points (centres, v), extrapolated
    with its end polynomials (:func:`natural_spline_matrix`); degree drops
    for fewer than 4 points (one point: constant).  Interpolation is linear
    in v, so the spline of the identity gives the matrix.
    """
    m = len(centres)
    pix = np.arange(n, dtype=float)
    if m == 1:
        return np.ones((n, 1))
    if m < 4:
        # linear (2 points) or quadratic (3 points) Lagrange interpolation
        deg = m - 1
        coef = np.linalg.solve(np.vander(centres, deg + 1), np.eye(m))  # (deg+1, m)
        return np.vander(pix, deg + 1) @ coef
    return natural_spline_matrix(centres, pix)


def estimate(image, mesh=64, filter_size=3, mask=None, nsig=3.0, step=2, min_fraction=0.3):
    """Estimate the sky background and noise of ``image``.

    Parameters
    ----------
    image : ndarray (ny, nx)
        The image; NaN and infinite pixels are ignored.
    mesh : int
        Cell size in pixels (SExtractor BACK_SIZE, default 64).
    filter_size : int
        Median filter width in cells (SExtractor BACK_FILTERSIZE, 3); 1
        switches the filter off.
    mask : ndarray of bool, optional
        True = pixel not to be used (besides NaN).
    nsig : float
        Clipping threshold.
    step : int
        Use every ``step``-th pixel along each axis of a cell (1 = all).
    min_fraction : float
        A cell needs at least this fraction of its sampled pixels good,
        else it is filled from its neighbours.

    Returns
    -------
    Background

    Raises
    ------
    KsbValueError
        If ``image`` is not 2-D or has no finite pixel.
    """
    img = np.asarray(image)
    if img.dtype not in (np.float32, np.float64):  # float32 stays (no float64 copy)
        img = img.astype(float)
    if img.ndim != 2:
        raise KsbValueError(f"must be 2-D, not {img.ndim}-D", "image")
    good = np.isfinite(img)
    if mask is not None:
        good &= ~np.asarray(mask, dtype=bool)
    if not good.any():
        raise InputError("image has no usable (finite, unmasked) pixel")
    ny, nx = img.shape
    step = max(1, int(step))
    ncy, hy = _cells(ny, mesh, step)
    ncx, hx = _cells(nx, mesh, step)
    # every step-th pixel of every cell as a (cells, pixels) array: pad the
    # image to whole cells with NaN, subsample, reshape
    padded = np.full((ncy * hy, ncx * hx), np.nan, dtype=np.float32)
    padded[:ny, :nx] = img
    np.copyto(padded[:ny, :nx], np.nan, where=~good)
    off = (step - 1) // 2
    sub = padded[off::step, off::step]
    sy, sx = hy // step, hx // step
    cells = sub.reshape(ncy, sy, ncx, sx).transpose(0, 2, 1, 3).reshape(ncy * ncx, sy * sx)
    min_pixels = max(8, int(min_fraction * sy * sx))
    level, sigma, _ = clipped_stats(cells, nsig=nsig, min_pixels=min_pixels)
    level = level.reshape(ncy, ncx)
    sigma = sigma.reshape(ncy, ncx)
    if not np.isfinite(level).any():
        # too few good pixels per cell everywhere: one global estimate
        lev, sig, _ = clipped_stats(img[good].astype(float)[None, :], nsig=nsig,
                                    min_pixels=2)
        level = np.full((ncy, ncx), lev[0])
        sigma = np.full((ncy, ncx), sig[0])
    filled = _fill_and_filter(level, filter_size)
    # cell centres: the middle of each cell's pixels that lie in the image
    yc = np.minimum(np.arange(ncy) * hy + 0.5 * (hy - 1), 0.5 * (ny - 1 + np.arange(ncy) * hy))
    xc = np.minimum(np.arange(ncx) * hx + 0.5 * (hx - 1), 0.5 * (nx - 1 + np.arange(ncx) * hx))
    ay = spline_matrix(yc, ny)
    ax = spline_matrix(xc, nx)
    full = ay @ filled @ ax.T
    sig = float(np.nanmedian(sigma)) if np.isfinite(sigma).any() else float("nan")
    return Background(full, sig, filled, sigma)
