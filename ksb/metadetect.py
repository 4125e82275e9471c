"""Metadetect: the whole image sheared, and the objects detected on each sheared image.

Sheldon et al. (2020).  Per-object metacalibration (:func:`ksb.metacal.metacal_objects`)
shears each galaxy's stamp but keeps what the detection found on the
unsheared image: positions, the weight scale rg, which objects were found
at all, and how blends were split.  On crowded fields those respond to the
shear too.  Here the five images are whole images -- the field deconvolved
by its PSF, sheared about its centre and reconvolved by the round target
(:mod:`ksb.metacal`) -- and ksb-findpeaks and ksb-measure run on each one:
five catalogues, each its own, nothing matched across them.

The image is processed in tiles of ``tile`` x ``tile`` output pixels, each
with the pixel PSF model at its centre and its gradient there: within a
tile the image is deconvolved by the PSF to first order in its variation,
1 / P(x) = (1 / P(x_t)) (1 - (x - x_t) . grad P / P(x_t)).  The PSF at the
tile's centre alone is not enough where the PSF varies: the shear moves
the content against the tile grid by dg |x - O|, so that the PSF an object
is deconvolved by changes with the shear, by grad P . dg (x - O), and the
response with it.  On make bias's varying family, whose anisotropy is
quadratic across the field, with the objects on a grid aligned with the
tiles, that was -0.012 in m (2.5 % in the response); it does not shrink
with the tile.

For a shear S about the field centre O, the output tile around y_t comes
from the input around x_t = S^-1 (y_t - O) + O: the input tile is cut
around the pixel nearest x_t, and the rest of the shift is a Fourier phase.  Per tile
(all exact for band-limited images):

* the input tile (background subtracted, bad pixels 0) is tapered to zero
  over its outer ``margin`` pixels, so that everything below is periodic
  and smooth, and transformed with the PSF: J(k) = T(S^-1 k) I(k) / P(k);
* the output is J at the points S^-1 (y - y_t): for the g1 shears (S
  diagonal) two matrix products with the exact trigonometric interpolation
  weights of the tile grid; for the g2 shears three skews, x, y, x (a
  symmetric matrix of determinant 1 is a product of three), each a shift
  of every row (column) by a Fourier phase.

fixnoise: a white noise image of the sky's sigma goes through the same
tiles as the image, cut where the sky moves it, but within each tile it is
first sheared by S^2 (about the tile's source point), deconvolved by the
PSF turned by 90 degrees (R), reconvolved by T(S k) and sheared by S^-1:
in all, sheared by S like the image, so that it keeps its place at every
galaxy in all five images.  The sheared image's transform is T(k) I(S k) /
P(S k), its noise power sigma^2 |T(k)|^2 / |P(S k)|^2; the fixnoise
field's is sigma^2 |T(k)|^2 / |P(R S^-1 k)|^2 = sigma^2 |T(k)|^2 / |P(S R
k)|^2 (white noise stays white under the shear S^2), the image noise's
power turned by 90 degrees, so that their sum has no spin-2 part: the
anisotropy that the shear (O(dg)) and the PSF (O(e_psf)) give the noise
cancels, as the turned noise of per-stamp metacalibration makes it
(Sheldon & Huff 2017).  Turning the noise image about a centre instead
would move it against the galaxies by 2 dg r between the +dg and -dg
images (r their distance from that centre) and decorrelate their noise
between the images.

Pixels whose source is within ``margin`` of a bad pixel (NaN, masked,
saturated) or of the image border are NaN in the sheared images, so that
ksb-findpeaks and ksb-measure flag what touches them.
"""

import numpy as np

from . import _lazy_fft as sfft
from . import schema
from .metacal import (
    SHEARS,
    TILE,
    _centred,
    embed,
    field_centre,
    gaussian_transform,
    kgrid,
    shear_matrix,
    shear_steps,
)


def dirichlet(t, n):
    """Trigonometric interpolation weight of an n-periodic grid at offset t.

    The weight of grid point m for the value at m + t, with the frequencies
    -(n - 1) // 2 .. (n - 1) // 2 (no Nyquist term): the exact interpolant
    of a band-limited periodic sequence.
    """
    t = np.asarray(t, dtype=float)
    k = (n - 1) // 2
    num = np.sin(np.pi * t * (2 * k + 1) / n)
    den = n * np.sin(np.pi * t / n)
    with np.errstate(divide="ignore", invalid="ignore"):
        w = num / den
    near = np.abs(np.sin(np.pi * t / n)) < 1e-12
    return np.where(near, (2 * k + 1) / n, w)


def _scale_matrix(n, offsets, scale):
    """(len(offsets), n) weights: row j gives f(scale * offsets[j]) from the grid f(m - n // 2)."""
    grid = np.arange(n) - n // 2
    return dirichlet(scale * np.asarray(offsets, dtype=float)[:, None] - grid[None, :], n)


def _skew(j, a, axis):
    """f(x + a (y - c), y) for axis=-1 (rows shifted), or the transpose for axis=-2.

    ``j`` (..., n, n) periodic and band-limited, centre index c = n // 2.
    """
    n = j.shape[-1]
    off = np.arange(n) - n // 2
    k = 2.0 * np.pi * np.fft.rfftfreq(n)
    f = sfft.rfft(j, axis=axis)
    if axis in (-1, j.ndim - 1):
        ph = np.exp(1j * a * off[:, None] * k[None, :])       # row y: shift by a (y - c)
    else:
        ph = np.exp(1j * a * k[:, None] * off[None, :])       # column x: shift by a (x - c)
    if n % 2 == 0:
        if axis in (-1, j.ndim - 1):
            ph[:, -1] = 0.0
        else:
            ph[-1, :] = 0.0
    return sfft.irfft(f * ph, n=n, axis=axis)


def resample(j, smat, half_lo, size):
    """J (N, n, n) (centre index n // 2) at the points S^-1 o, o = -half_lo .. size - half_lo - 1."""
    n = j.shape[-1]
    si = np.linalg.inv(smat)
    off = np.arange(size) - half_lo
    if abs(si[0, 1]) < 1e-15:   # diagonal: two matrix products
        ex = _scale_matrix(n, off, si[0, 0])
        ey = _scale_matrix(n, off, si[1, 1])
        return np.einsum("yi,nij,xj->nyx", ey, j, ex, optimize=True)
    # S^-1 = [[m11, m12], [m12, m22]] = X(a) Y(b) X(c), X(a) = [[1, a], [0, 1]], Y(b) = [[1, 0], [b, 1]]
    b = si[1, 0]
    a = (si[0, 0] - 1.0) / b
    c = (si[1, 1] - 1.0) / b
    # f(X(a) Y(b) X(c) u): apply X(a) to f first, then Y(b), then X(c)
    j1 = _skew(j, a, axis=-1)
    j2 = _skew(j1, b, axis=-2)
    j3 = _skew(j2, c, axis=-1)
    lo = n // 2 - half_lo
    return j3[:, lo:lo + size, lo:lo + size]


def taper(n, width):
    """A separable window, 1 inside, raised cosine over the outer ``width`` pixels."""
    w = np.ones(n)
    if width > 0:
        r = (np.arange(width) + 0.5) / width
        ramp = 0.5 - 0.5 * np.cos(np.pi * r)
        w[:width] = ramp
        w[n - width:] = ramp[::-1]
    return w[:, None] * w[None, :]


def turn(images):
    """(..., n, n) images turned by 90 degrees about the pixel n // 2 (exact)."""
    n = images.shape[-1]
    out = np.rot90(images, k=1, axes=(-2, -1))
    # rot90 turns about (n - 1) / 2: for even n the centre pixel n // 2 lands
    # one row off
    return np.roll(out, 1, axis=-2) if n % 2 == 0 else out


def _psf_transforms(pixel, n, turned=False):
    """A function (x, y) -> transforms (N, n, n // 2 + 1) of the pixel PSF model.

    The model at 1-based (x, y), unit sum, continued by its wings
    (:meth:`ksb.psf.pixel.PixelPSF.wings`) on the n x n grid centred at
    n // 2, normalised again, and ``turned`` by 90 degrees if asked: the
    model is linear in its coefficient images, so these are transformed
    once and combined per position.
    """
    from .psf.model import design_matrix

    coef = embed(pixel.coef, n)
    wings = pixel.wings(n)   # the model continued to the tile's edge
    if turned:
        coef, wings = turn(coef), turn(wings)
    coef_hat = sfft.rfft2(_centred(coef))
    flat = coef_hat.view(np.float64).reshape(len(coef_hat), -1)
    wing_hat = sfft.rfft2(_centred(wings))
    csum = pixel.coef.sum(axis=(1, 2))
    total = 1.0 + wings.sum()

    def at(x, y):
        a = design_matrix(*pixel.norm(x, y), pixel.terms)
        # each position's model to unit sum, then the wings; a real matrix on
        # the interleaved (re, im) view of the complex transforms
        hats = ((a / (a @ csum)[:, None]) @ flat).view(np.complex128)
        return (hats.reshape((len(a),) + coef_hat.shape[1:]) + wing_hat) / total

    return at


def sheared_field(field, pixel, sigma, g, tile, margin, reach, dg, fixnoise=False, band=1e-4,
                  gradient=True, chunk=8):
    """One sheared, reconvolved image of a whole field, tile by tile.

    The output tile around y_t comes from the input around the source of
    y_t under the field's shear ``g`` about the field centre (so the
    content moves with the sky); within the tile the image is sheared by
    ``g`` about the tile's centre, deconvolved by the PSF model at the tile
    (``gradient``: to first order in its variation, the gradient by central
    differences over half a tile) and reconvolved by the target.
    ``fixnoise``: the field is white noise,
    sheared within the tile by S^2, deconvolved by the PSF turned by 90
    degrees, reconvolved by T(S k) and sheared by S^-1 (the module's notes).
    Frequencies where the target's transform in the output frame is below
    ``band`` are dropped, as for the stamps (:mod:`ksb.metacal`): there the
    PSF model's transform may be far below the target's, and T / P would
    amplify the noise without bound.

    Returns the (ny, nx) float64 image (no NaN handling).
    """
    ny, nx = field.shape
    centre = field_centre(field.shape)
    disp = int(np.ceil(2.0 * dg * tile)) + 2
    n = sfft.next_fast_len(tile + 2 * (reach + margin + disp), real=True)
    win = taper(n, margin)
    pad = n
    pf = np.pad(np.asarray(field, dtype=float), pad)
    psf_hat = _psf_transforms(pixel, n, turned=fixnoise)
    ky, kx = kgrid(n)
    half_lo = tile // 2
    smat = shear_matrix(*g)
    si = np.linalg.inv(smat)
    # the local shear after the deconvolution: S (its target at S^-1 k), or
    # S^-1 for the fixnoise field (after S^2 before it)
    local, li = (si, smat) if fixnoise else (smat, si)
    qx = li[0, 0] * kx + li[0, 1] * ky
    qy = li[1, 0] * kx + li[1, 1] * ky
    tq = gaussian_transform(qx * qx + qy * qy, sigma)
    tq = np.where(tq >= band, tq, 0.0)
    if n % 2 == 0:
        tq[n // 2, :] = 0.0
        tq[:, n // 2] = 0.0
    # the PSF's variation within a tile, to first order: its gradient by central
    # differences over half a tile (exact for a quadratic model), and the
    # offsets of the tile's grid from its source point
    grad = gradient and pixel.order > 0
    step = 0.5 * tile
    off = np.arange(n) - n // 2
    res = np.zeros((ny, nx))
    starts = [(y0, x0) for y0 in range(0, ny, tile) for x0 in range(0, nx, tile)]
    for lo in range(0, len(starts), chunk):
        group = starts[lo:lo + chunk]
        yt = np.array([(x0 + half_lo, y0 + half_lo) for y0, x0 in group], dtype=float)
        xt = (yt - centre) @ si.T + centre
        ct = np.rint(xt).astype(int)
        r = xt - ct
        cut = np.stack([pf[c[1] + pad - n // 2:c[1] + pad - n // 2 + n,
                           c[0] + pad - n // 2:c[0] + pad - n // 2 + n] for c in ct])
        # the PSF at the tile's source point, and (gradient) at +-step along x and y
        x1, y1 = xt[:, 0] + 1.0, xt[:, 1] + 1.0
        pts = [(x1, y1)]
        if grad:
            pts += [(x1 + step, y1), (x1 - step, y1), (x1, y1 + step), (x1, y1 - step)]
        hats = psf_hat(np.concatenate([p[0] for p in pts]), np.concatenate([p[1] for p in pts]))
        hats = hats.reshape((len(pts), len(group)) + hats.shape[1:])
        cut = cut * win
        if fixnoise:
            cut = resample(cut, smat @ smat, n // 2, n)
        phase = np.exp(1j * (kx[None] * r[:, 0, None, None] + ky[None] * r[:, 1, None, None]))
        with np.errstate(divide="ignore", invalid="ignore"):
            p_hat = hats[0]
            keep = np.abs(p_hat) > 1e-12
            # the PSF is centred at index 0, the tile is not: its centre n // 2 stays
            # where it is through the products (no roll there and back)
            spec = np.where(keep, sfft.rfft2(cut) / p_hat, 0.0) * tq * phase
            if grad:
                # 1 / P(x) = (1 / P0) (1 - (x - x_t) . grad P / P0) to first order
                specs = [spec] + [np.where(keep, (hats[a] - hats[a + 1]) / (2.0 * step * p_hat),
                                           0.0) * spec for a in (1, 3)]
                spec = np.stack(specs)
        j = sfft.irfft2(spec, s=(n, n))
        if grad:
            j = j[0] - off[None, None, :] * j[1] - off[None, :, None] * j[2]
        total = resample(j, local, half_lo, tile)
        for (y0, x0), t in zip(group, total):
            h = min(tile, ny - y0)
            w = min(tile, nx - x0)
            res[y0:y0 + h, x0:x0 + w] = t[:h, :w]
    return res


def metacal_image(image, pixel, sigma, dg, noise=None, tile=TILE, margin=8, reach=8, bad=None,
                  band=1e-4, gradient=True):
    """The five metacalibration images of a whole (background-subtracted) image.

    Parameters
    ----------
    image : ndarray (ny, nx)
        Background-subtracted pixels; bad pixels are set to 0 here.
    pixel : ksb.psf.pixel.PixelPSF
    sigma : float
        Target sigma (pixels).
    dg : float
    noise : ndarray (ny, nx), optional
        White noise of the image's sigma (fixnoise: sheared with the sky,
        see the module's notes).
    tile : int
        Output tile side (pixels): the PSF is taken constant over a tile.
    margin : int
        Taper width (pixels) at the input tile's edge.
    reach : int
        Reach of the deconvolution kernel (pixels): input tiles extend this
        far (plus the taper and the shear's displacement) beyond the output
        tile; output pixels within it of a bad pixel are set NaN.
    bad : ndarray of bool (ny, nx), optional
        Bad pixels.
    band : float
        Band limit of the target's transform (:func:`sheared_field`).
    gradient : bool
        Deconvolve by the PSF model to first order in its variation across
        the tile (:func:`sheared_field`), not by its value at the tile's centre.

    Returns
    -------
    dict name -> float32 image (ny, nx), NaN where unusable.
    """
    from scipy import ndimage

    img = np.asarray(image, dtype=float)
    ny, nx = img.shape
    bad = ~np.isfinite(img) if bad is None else (np.asarray(bad, bool) | ~np.isfinite(img))
    img = np.where(bad, 0.0, img)
    centre = field_centre(img.shape)
    # unusable output: a bad source pixel (or the border) within reach
    badx = np.pad(bad, reach + 1, constant_values=True)
    disc = np.hypot(*np.mgrid[-reach:reach + 1, -reach:reach + 1]) <= reach
    badx = ndimage.binary_dilation(badx, structure=disc)[reach + 1:-reach - 1, reach + 1:-reach - 1]
    out = {}
    for name in SHEARS:
        g = shear_steps(dg)[name]
        res = sheared_field(img, pixel, sigma, g, tile, margin, reach, dg, band=band,
                            gradient=gradient)
        if noise is not None:
            res += sheared_field(noise, pixel, sigma, g, tile, margin, reach, dg,
                                 fixnoise=True, band=band, gradient=gradient)
        res = res.astype(np.float32)
        # NaN where the source pixel is bad or off the image
        si = np.linalg.inv(shear_matrix(*g))
        yy, xx = np.mgrid[0:ny, 0:nx]
        sx = si[0, 0] * (xx - centre[0]) + si[0, 1] * (yy - centre[1]) + centre[0]
        sy = si[1, 0] * (xx - centre[0]) + si[1, 1] * (yy - centre[1]) + centre[1]
        ix = np.rint(sx).astype(int)
        iy = np.rint(sy).astype(int)
        inside = (ix >= 0) & (ix < nx) & (iy >= 0) & (iy < ny)
        srcbad = np.ones((ny, nx), dtype=bool)
        srcbad[inside] = badx[iy[inside], ix[inside]]
        res[srcbad] = np.nan
        out[name] = res
        del sx, sy, ix, iy
    return out


def metadetect(image, pixel, sigma, cfg, find_cfg, measure_cfg, noise=None, mask=None,
               saturate=None, tile=TILE, progress=None):
    """The five catalogues of metadetect: detect and measure on each sheared image.

    Parameters
    ----------
    image : ndarray (ny, nx)
        The image (sky not subtracted).
    pixel : ksb.psf.pixel.PixelPSF
    sigma : float
        Target sigma.
    cfg : ksb.metacal.MetacalConfig
    find_cfg : ksb.detect.FindConfig
        Detection on the sheared images (``noise="measured"``: their noise
        is correlated).
    measure_cfg : ksb.measure.MeasureConfig
    noise : ndarray (ny, nx), optional
        Unit white noise for fixnoise (scaled by the background sigma).
    mask : ndarray of bool, optional
    saturate : float, optional
    tile : int
    progress : callable(int), optional
        Called with 1 after each image.

    Returns
    -------
    dict name -> structured ndarray (shapes schema plus the PEAKS columns)
    """
    from . import background as bkg
    from .detect import findpeaks
    from .measure import measure

    img = np.asarray(image, dtype=float)
    bad = ~np.isfinite(img)
    if mask is not None:
        bad |= np.asarray(mask, dtype=bool)
    if saturate is not None:
        with np.errstate(invalid="ignore"):
            bad |= img >= saturate
    back = bkg.estimate(img, mesh=find_cfg.back_size, filter_size=find_cfg.back_filter,
                        mask=bad)
    work = img - back.level
    nz = None if noise is None else np.asarray(noise, dtype=float) * back.sigma
    images = metacal_image(work, pixel, sigma, cfg.dg, noise=nz, tile=tile, margin=cfg.margin,
                           reach=cfg.margin, bad=bad, band=cfg.band)
    # the sheared images are background-subtracted: detection and measurement
    # take the sky as 0 and the noise sigma as the original's (ksb-measure's
    # annulus sky, a clipped mode, jumps by a fraction of the noise between
    # images that differ by a shear, and the flux and S/N of faint objects
    # with it)
    from dataclasses import replace

    fcfg = replace(find_cfg, sky=0.0)
    mcfg = replace(measure_cfg, sky=0.0, sigma_sky=float(back.sigma))
    out = {}
    for name in SHEARS:
        im = images[name]
        peaks = findpeaks(im, fcfg)
        shapes = measure(im, peaks["x"], peaks["y"], peaks["rg"], mcfg)
        out[name] = schema.carry(shapes, peaks, replace=("id", "nu"))
        if progress is not None:
            progress(1)
    return out
