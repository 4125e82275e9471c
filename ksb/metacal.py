"""Metacalibration: the images that measure the shear response on the data.

Huff & Mandelbaum (2017), Sheldon & Huff (2017).  From an image I of a
galaxy seen through the PSF P (both sampled on the same pixels, the pixel
response included in P) make five images::

    O_s = T * S_s[ I *^-1 P ],     s = noshear, 1p, 1m, 2p, 2m,

the galaxy deconvolved by its PSF, sheared by S_s (g = (0, 0), (+dg, 0),
(-dg, 0), (0, +dg), (0, -dg)) and reconvolved by one round target PSF T.
The chain's own KSB measurement on each gives chi(s); the ensemble response
R_ij = <chi_i(jp) - chi_i(jm)> / (2 dg) calibrates <chi(noshear)>
(:mod:`ksb.calibration`).  Because T is round, no anisotropy correction is
needed; because the response is measured, neither is P^g.

How the images are computed.  The stamp and the PSF image are Fourier
transformed on the stamp's own grid (L x L, origin at the stamp's centre
pixel c = L // 2, the centre of the shear); D(k) = I(k) / P(k).  With the
shear matrix S (sheared image f(S^-1 x)) the output image has the
transform T(k) D(S k) on its own grid; only frequencies where
T >= ``band`` (1e-4) are kept (a round band limit, the same for all five
images) and the Nyquist row and column are dropped.

* :func:`metacal_taylor` (used by ksb-metacal) expands D(S k) to second
  order in dg with the *exact* k-derivatives of the transforms of the
  finite stamp and PSF (transforms of x f, y f, x^2 f, ...,
  :func:`moment_transforms`): no interpolation anywhere; the O(dg^3)
  remainder is a local differential operator, negligible for a galaxy
  near the stamp centre (below 1e-6 of its peak in the tests);
* :func:`metacal_stamps`, the reference, resamples exactly: T * S[D] at y
  is J_s(S^-1 y) with J_s = (T o S) * D, J_s(k) = T(S^-1 k) D(k); J_s is
  band-limited, so its value at the off-grid points S^-1 y is a finite
  Fourier sum, one matrix product for the batch (slow for big stamps).

The stamp is periodic on its grid, so light from its far edge wraps onto
the near one through the kernel T / P; the output box keeps ``margin``
pixels (more than the kernel's reach) away from the stamp edges.  The
pixel PSF model is continued beyond its own square by its extrapolated
wings (:func:`ksb.psf.pixel.wing_image`): a PSF cut at 12 pixels leaves a
faint ring around every deconvolved object.

Noise.  Deconvolving and shearing the pixel noise makes its correlation
anisotropic, and the measurement responds to that as if it were shear.
"fixnoise" (Sheldon & Huff 2017): a noise field n of the image's variance
goes through the same five operations, is rotated by 90 degrees and added:
the spin-2 part of the noise correlation of O_s + R^-1 O_s(n) cancels to
first order in the shear and in the PSF anisotropy, at the price of twice
the noise variance.  Since R^-1 S_g R = S_-g for a quarter turn, the
rotated noise is processed with the PSF turned by 90 degrees and the
opposite shear, and no turn is needed (tested against the turns).

The target: the smallest round Gaussian whose transform stays below the
PSF's wherever the PSF is below ``p_max`` (0.5) of its peak and above the
band limit, for the sheared frequencies too (:func:`target_sigma`): then
T / P <= 1 there, the noise is not amplified, and the division is safe.
(Below the band limit the PSF model's own noise would choose the target,
differently for two images of the same field.)  For a Gaussian PSF this is
the PSF dilated by 1 + dg, ngmix's choice for such PSFs.

Numerics tested (tests/test_metacal.py): the five images against GalSim's
own sheared galaxy through the target (to 2e-5 of the peak); noise-free
+-g rings on an anisotropic Kolmogorov PSF give |m| < 1e-3 (2e-4 .. 4e-4,
the O(g^2) term) and |c| < 1e-4; the response equals the finite
difference of GalSim's sheared images to 1e-3; fixnoise removes the
spin-2 part of the sheared noise's power.
"""

from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from . import _lazy_fft as sfft
from .config import Config, param
from .errors import KsbValueError

#: --mode image: side of the tiles, each deconvolved by the PSF model and its
#: gradient at its centre.  128, not 256: taken as constant over a tile, a PSF
#: whose anisotropy varies by 0.06 across a 1024^2 field left its stars 0.016
#: of ellipticity at the edges of 256-pixel tiles (0.0075 at 128); to first
#: order, what a tile's edge keeps is the second order, 4x less at 128
TILE = 128

#: the five images, in output order
SHEARS = ("noshear", "1p", "1m", "2p", "2m")

#: with scale="image" the stamps leave room for rg to grow by this factor (the
#: scale of maximum significance on the target-PSF images is up to ~1.3 times
#: ksb-findpeaks' on the original; beyond the room rg is capped)
GROW = 1.3


def shear_steps(dg):
    """name -> (g1, g2) of the five images."""
    return {"noshear": (0.0, 0.0), "1p": (dg, 0.0), "1m": (-dg, 0.0),
            "2p": (0.0, dg), "2m": (0.0, -dg)}


def shear_matrix(g1, g2):
    """GalSim's area-preserving shear matrix S (sheared image f(S^-1 x)).

    S = (1 - |g|^2)^-1/2 [[1 + g1, g2], [g2, 1 - g1]]: a round object
    becomes an ellipse with reduced shear g (axis ratio (1-|g|)/(1+|g|)).
    """
    gg = g1 * g1 + g2 * g2
    if not gg < 1.0:
        raise KsbValueError(f"|g| = {np.sqrt(gg):g} must be below 1", "g1, g2")
    return np.array([[1.0 + g1, g2], [g2, 1.0 - g1]]) / np.sqrt(1.0 - gg)


@dataclass(frozen=True)
class MetacalConfig(Config):
    """Parameters of the metacalibration images (ksb-metacal)."""

    dg: float = param(0.01, "", "shear step of the sheared images (Sheldon & Huff 2017; "
                      "ngmix: 0.01)", gt=0.0, le=0.1)
    target_sigma: float = param(None, "pix", "sigma of the round Gaussian target PSF; "
                                "default: the smallest whose transform stays below the PSF "
                                "model's wherever that is below p_max, over the field and "
                                "the sheared frequencies", gt=0.0, le=1000.0)
    p_max: float = param(0.5, "", "the target's transform stays below |P(k)| wherever "
                         "|P(k)| < p_max (noise not amplified there)", gt=0.0, le=1.0)
    fixnoise: bool = param(True, "", "add a noise image whose correlation is the sheared "
                           "image noise's turned by 90 degrees (cancels the anisotropy of the "
                           "sheared noise; doubles the noise variance; --mode image: it is "
                           "sheared with the sky, so it stays in place at every galaxy)")
    subtract_stars: bool = param(True, "", "--mode stamp: subtract PSFMODEL's stars (the "
                                 "pixel model's fitted and reserved stars, drawn by the model "
                                 "with its wings) before the galaxies are sheared: a star's "
                                 "light does not shear with the sky behind it (the stars "
                                 "themselves are measured on the image as it is)")
    margin: int = param(8, "pix", "stamp margin around the measurement box (the reach of "
                        "the deconvolution kernel; with --mode image also the taper of the "
                        "tiles)", ge=2, le=1000)
    mode: str = param("stamp", "", "'stamp': one stamp per SHAPES object, its detection "
                      "(position, rg) kept from SHAPES and its peak re-found on each image; "
                      "'image': the whole image sheared in tiles and the objects detected and "
                      "measured on each sheared image (metadetect)", choices=("stamp", "image"))
    tile: int = param(TILE, "pix", "--mode image: side of the tiles, each deconvolved by "
                      "the PSF model to first order about the tile's centre (a star at a "
                      "tile's edge keeps the PSF's second-order change)", ge=32, le=65536)
    scale: str = param("image", "", "--mode stamp: 'image' = each object's position and "
                       "weight scale rg found again on each of the five images (the maximum "
                       "of ksb-findpeaks' significance nu over position and filter radius, "
                       "in the continuum; rg = SHAPES' rg / rf times it), so that the "
                       "response of the detection's position and scale is measured; "
                       "'detection' = rg kept from SHAPES and the peak found again at "
                       "SHAPES' rf", choices=("image", "detection"))
    positions: str = param("sheared", "", "the frame of the sheared catalogues' x, y: "
                           "'sheared' = the field sheared about its centre, as a lensing "
                           "shear moves the sky (the neighbour and border cuts respond to "
                           "the shear); 'fixed' = mapped back to the unsheared frame, for "
                           "simulations that shear the galaxies' shapes but not their "
                           "positions (ksb-stuff, Stuff; the paper's grid)",
                           choices=("sheared", "fixed"))
    band: float = 1e-4    # frequencies where T(S^-1 k) < band are dropped
    p_floor: float = 1e-6  # the target stays below |P| down to this level


# -- the target PSF -------------------------------------------------------------

def kgrid(n, real=True):
    """Angular frequencies (ky (n, 1), kx (1, m)) in rad/pixel of an n x n FFT."""
    ky = 2.0 * np.pi * np.fft.fftfreq(n)
    kx = 2.0 * np.pi * (np.fft.rfftfreq(n) if real else np.fft.fftfreq(n))
    return ky[:, None], kx[None, :]


def _sheared_k2(ky, kx, g1, g2):
    """|S^-1 k|^2 on the grid (S symmetric: S^-1 k = S(-g) k up to the sign of g)."""
    si = np.linalg.inv(shear_matrix(g1, g2))
    qx = si[0, 0] * kx + si[0, 1] * ky
    qy = si[1, 0] * kx + si[1, 1] * ky
    return qx * qx + qy * qy


def target_sigma(psf_images, dg, p_max=0.5, p_floor=1e-6, oversample=4):
    """The smallest round Gaussian target sigma that is safe for these PSFs.

    Requires T(S^-1 k) <= max(|P(k)|, p_floor) at every k where
    |P(k)| < p_max, for each of the five shears, i.e.
    sigma^2 >= -2 ln max(|P(k)|, p_floor) / |S^-1 k|^2.

    Parameters
    ----------
    psf_images : ndarray (M, n, n) or (n, n)
        PSF images (unit sum, pixel response included), e.g. the PSF model
        at points across the field.
    dg : float
    p_max, p_floor : float
    oversample : int
        The PSFs are zero-padded by this factor so that |P(k)| is checked
        on a fine frequency grid.

    Returns
    -------
    float : sigma in pixels
    """
    p = np.asarray(psf_images, dtype=float)
    if p.ndim == 2:
        p = p[None]
    n = p.shape[-1] * int(oversample)
    ph = np.abs(sfft.rfft2(p / p.sum(axis=(1, 2))[:, None, None], s=(n, n)))
    ky, kx = kgrid(n)
    worst = 0.0
    low = ph < p_max
    lnp = np.log(np.maximum(ph, p_floor))
    for g in shear_steps(dg).values():
        q2 = _sheared_k2(ky, kx, *g)
        with np.errstate(divide="ignore", invalid="ignore"):
            need = np.where(low & (q2 > 0), -2.0 * lnp / q2, 0.0)
        worst = max(worst, float(need.max()))
    return float(np.sqrt(worst))


def gaussian_transform(q2, sigma):
    """Transform of a unit-flux round Gaussian of ``sigma`` at |q|^2 = q2."""
    return np.exp(-0.5 * sigma * sigma * q2)


# -- resampling the band-limited images -------------------------------------------

@lru_cache(maxsize=32)
def _plan(n, half, dg, sigma, band):
    """Frequencies and resampling matrices of :func:`metacal_stamps` (cached).

    The frequencies kept are those where T(S^-1 k) >= band for some shear
    (and no Nyquist row or column), gathered as a block ``rows x cols`` of
    the rfft2 grid; each shear's own band T(S^-1 k) >= band is a mask on
    that block (zeros outside it), so that all five images have the same
    round band limit in their output frame.

    The noshear image is the inverse FFT on the grid, cropped.  A sheared
    image is one real matrix ``mat`` (2K, m^2) acting on ``[Re J, Im J]``
    of the K frequencies inside that shear's band (flat indices ``idx``
    into the block): one matrix product for the whole batch (a separable
    evaluation of the diagonal g1 shears needs fewer operations but runs
    slower: its matrix products are too thin).

    Returns dict: rows, cols, and per shear name (tq (rows, cols) the
    masked target transform T(S^-1 k), and ("grid", n) or ("mat", idx,
    mat)).
    """
    ky, kx = kgrid(n)
    steps = shear_steps(dg)
    tq = {name: gaussian_transform(_sheared_k2(ky, kx, *g), sigma) for name, g in steps.items()}
    keep = np.zeros(ky.shape[:1] + kx.shape[1:], dtype=bool)
    for t in tq.values():
        keep |= t >= band
    if n % 2 == 0:
        keep[n // 2, :] = False
        keep[:, n // 2] = False
    rows = np.flatnonzero(keep.any(axis=1))
    cols = np.arange(int(np.flatnonzero(keep.any(axis=0)).max()) + 1)
    kyb, kxb = ky[rows, 0], kx[0, cols]
    # a real image from its half-plane transform: columns kx > 0 count twice
    wx = np.where(cols == 0, 1.0, 2.0) / (n * n)
    off = np.arange(-half, half + 1, dtype=float)
    plan = {"rows": rows, "cols": cols}
    for name, g in steps.items():
        block = tq[name][np.ix_(rows, cols)]
        block = np.where((block >= band) & keep[np.ix_(rows, cols)], block, 0.0)
        si = np.linalg.inv(shear_matrix(*g))
        if name == "noshear":   # no resampling: the inverse FFT on the grid
            plan[name] = (block, ("grid", n))
        else:
            idx = np.flatnonzero(block.ravel() > 0)
            yy, xx = np.meshgrid(off, off, indexing="ij")
            ux = (si[0, 0] * xx + si[0, 1] * yy).ravel()
            uy = (si[1, 0] * xx + si[1, 1] * yy).ravel()
            kyv = np.repeat(kyb, len(cols))[idx]
            kxv = np.tile(kxb, len(rows))[idx]
            w = np.tile(wx, len(rows))[idx]
            theta = kxv[:, None] * ux[None, :] + kyv[:, None] * uy[None, :]
            mat = np.concatenate([w[:, None] * np.cos(theta), -w[:, None] * np.sin(theta)])
            plan[name] = (block, ("mat", idx, mat))
    return plan


def _resample(j, how, side, rows, cols):
    """The output box of each band-limited transform block j (N, rows, cols)."""
    nobj = len(j)
    if how[0] == "grid":
        n, half = how[1], side // 2
        full = np.zeros((nobj, n, n // 2 + 1), dtype=complex)
        full[:, rows[:, None], cols[None, :]] = j
        img = np.roll(sfft.irfft2(full, s=(n, n)), (half, half), axis=(1, 2))
        return img[:, :side, :side]
    _, idx, mat = how
    flat = j.reshape(nobj, -1)[:, idx]
    return (np.concatenate([flat.real, flat.imag], axis=1) @ mat).reshape(nobj, side, side)


def _centred(stamps):
    """Roll (..., n, n) so that the centre pixel n // 2 is at index 0."""
    n = stamps.shape[-1]
    return np.roll(stamps, (-(n // 2), -(n // 2)), axis=(-2, -1))


def embed(psf, n):
    """PSF images (..., m, m), m odd, centred at m // 2, placed in n x n at n // 2."""
    psf = np.asarray(psf, dtype=float)
    m = psf.shape[-1]
    if m % 2 == 0:
        raise KsbValueError(f"PSF images need an odd side, not {m}", "psf")
    if m > n:   # crop: the centre m // 2 goes to n // 2
        lo = m // 2 - n // 2
        return psf[..., lo:lo + n, lo:lo + n]
    out = np.zeros(psf.shape[:-2] + (n, n))
    lo = n // 2 - m // 2
    out[..., lo:lo + m, lo:lo + m] = psf
    return out


def psf_transform(psf, n):
    """rfft2 of PSF images (unit sum) on an n x n grid with origin at n // 2."""
    p = embed(psf, n)
    p = p / p.sum(axis=(-2, -1), keepdims=True)
    return sfft.rfft2(_centred(p))


def metacal_stamps(stamps, psf_hat, sigma, dg, half, noise=None, band=1e-4, p_floor=1e-6):
    """The five metacalibration images of a batch of stamps.

    Parameters
    ----------
    stamps : ndarray (N, n, n)
        Sky-subtracted pixels, bad pixels 0; the centre pixel n // 2 is the
        centre of the shear.
    psf_hat : ndarray (N, n, n // 2 + 1) or (n, n // 2 + 1)
        :func:`psf_transform` of each stamp's PSF (or one for all).
    sigma : float
        Target sigma (pixels).
    dg : float
    half : int
        Output box half-size: images of (2 half + 1)^2 centred on the
        stamp's centre pixel; keep ``n // 2 - half`` above the kernel's reach.
    noise : ndarray (N, n, n), optional
        A noise field per stamp (fixnoise): processed the same way, rotated
        by 90 degrees and added.
    band, p_floor : float
        See :class:`MetacalConfig`.

    Returns
    -------
    ndarray (5, N, 2 half + 1, 2 half + 1), in the order of :data:`SHEARS`.
    """
    stamps = np.asarray(stamps, dtype=float)
    nobj, n, _ = stamps.shape
    side = 2 * half + 1
    if side > n:
        raise KsbValueError(f"output box {side} exceeds the stamp {n}", "half")
    plan = _plan(n, int(half), float(dg), float(sigma), float(band))
    rows, cols = plan["rows"], plan["cols"]
    fields = stamps if noise is None else np.concatenate([stamps, noise], axis=0)
    f_hat = sfft.rfft2(_centred(fields))[:, rows][:, :, cols]
    p_hat = np.asarray(psf_hat)
    p_hat = p_hat[..., rows, :][..., cols]
    if p_hat.ndim == 3 and noise is not None:
        p_hat = np.concatenate([p_hat, p_hat], axis=0)
    with np.errstate(divide="ignore", invalid="ignore"):
        d_hat = np.where(np.abs(p_hat) > p_floor, f_hat / p_hat, 0.0)
    out = np.empty((len(SHEARS), nobj, side, side))
    for k, name in enumerate(SHEARS):
        tq, how = plan[name]
        img = _resample(d_hat * tq, how, side, rows, cols)
        if noise is None:
            out[k] = img
        else:
            out[k] = img[:nobj] + np.rot90(img[nobj:], k=-1, axes=(1, 2))
    return out


# -- the production kernel: the shear expanded to second order in dg --------------------

def moment_transforms(fields, n, dtype=np.float64, order=2):
    """Transforms of f, and their k-derivatives, on an n x n grid with origin n // 2.

    Returns (..., 6, n, n // 2 + 1): F, dF/dkx, dF/dky, d2F/dkx2, d2F/dkxdky,
    d2F/dky2, with F(k) = sum_x f(x) exp(-i k.x) (x from the centre pixel),
    so that dF/dkx = FFT(-i x f) and d2F/dkx dky = FFT(-x y f): exact
    derivatives of the transform of the finite stamp.  ``dtype`` float32
    halves the work (complex64 transforms, ~1e-7 relative precision).
    ``order`` 1: the first three only (F and its first derivatives).
    """
    f = _centred(np.asarray(fields, dtype=dtype))
    x = (np.fft.fftfreq(n) * n).astype(dtype)
    xx, yy = x[None, :], x[:, None]
    stack = np.empty(f.shape[:-2] + (6 if order == 2 else 3, n, n), dtype=dtype)
    stack[..., 0, :, :] = f
    np.multiply(f, xx, out=stack[..., 1, :, :])
    np.multiply(f, yy, out=stack[..., 2, :, :])
    if order == 2:
        np.multiply(stack[..., 1, :, :], xx, out=stack[..., 3, :, :])
        np.multiply(stack[..., 1, :, :], yy, out=stack[..., 4, :, :])
        np.multiply(stack[..., 2, :, :], yy, out=stack[..., 5, :, :])
    out = sfft.rfft2(stack)
    out[..., 1:3, :, :] *= -1j
    out[..., 3:, :, :] *= -1.0
    return out


def psf_moment_basis(coef, n, rotate=False, wings=None, const=0):
    """:func:`moment_transforms` of the pixel model's coefficient images (nterm, m, m).

    With ``rotate`` the images are first turned by 90 degrees (the PSF of the
    fixnoise field, see :func:`metacal_taylor`).  ``wings`` (n, n), the
    model's extrapolated wings, is added to the constant term ``const``.
    A PSF at (u, v) has the moment transforms ``design(u, v) @ basis``
    divided by its F(0).
    """
    c = np.array(embed(coef, n))
    if wings is not None:
        c[const] += wings
    if rotate:
        c = np.rot90(c, k=-1, axes=(-2, -1))
    return moment_transforms(c, n)


def _deconvolved_taylor(f, p):
    """D = F/P and its first and second k-derivatives, from moment transforms
    (first derivatives only when ``f`` holds three transforms, order 1)."""
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        inv = np.where(np.abs(p[:, 0]) > 0, 1.0 / p[:, 0], 0.0)
        d = f[:, 0] * inv
        dx = (f[:, 1] - d * p[:, 1]) * inv
        dy = (f[:, 2] - d * p[:, 2]) * inv
        if f.shape[1] == 3:
            return d, dx, dy
        dxx = (f[:, 3] - 2.0 * dx * p[:, 1] - d * p[:, 3]) * inv
        dxy = (f[:, 4] - dx * p[:, 2] - dy * p[:, 1] - d * p[:, 4]) * inv
        dyy = (f[:, 5] - 2.0 * dy * p[:, 2] - d * p[:, 5]) * inv
    return d, dx, dy, dxx, dxy, dyy


def _taylor_terms(parts, kx, ky):
    """First- and second-order terms of D(S k) for the g1 and the g2 shears.

    With GalSim's S = I + g1 s1 + g2 s2 + |g|^2 / 2 I + O(g^3)
    (s1 = diag(1, -1), s2 = [[0, 1], [1, 0]]) and delta = S k - k:
    D(Sk) = D + delta . grad D + 1/2 delta^T H delta + O(g^3).
    Returns (a1, b1, a2, b2): D(S k) = D + g a + g^2 b for shear g along
    component 1 or 2; b1, b2 None for ``parts`` of order 1 (D, dD/dkx, dD/dky).
    """
    dx, dy = parts[1], parts[2]
    kxdx, kydy = kx * dx, ky * dy
    a1 = kxdx - kydy
    a2 = ky * dx
    a2 += kx * dy
    if len(parts) == 3:
        return a1, None, a2, None
    dxx, dxy, dyy = parts[3:]
    hx, hy, kxy = 0.5 * kx * kx, 0.5 * ky * ky, kx * ky   # real grids: cheap
    radial = kxdx
    radial += kydy
    radial *= 0.5
    w = kxy * dxy
    b1 = hx * dxx
    b1 += hy * dyy
    b1 += radial
    b1 -= w
    b2 = hy * dxx
    b2 += hx * dyy
    b2 += radial
    b2 += w
    return a1, b1, a2, b2


def metacal_taylor(f_mom, p_mom, sigma, dg, half, noise_mom=None, p_rot_mom=None, band=1e-4,
                   p_floor=1e-6):
    """The five metacalibration images, the shear expanded to O(dg^2) in Fourier space.

    The output image of shear g has the transform T(k) D(S k) on the output
    grid itself (no resampling); D(S k) is expanded about k to second
    order in g with the exact k-derivatives of D = F / P, which come from
    the transforms of x f, y f, x^2 f, ... (:func:`moment_transforms`).
    The error is O(dg^3 (k r)^3) at distance r from the stamp centre, local
    (the expansion is a differential operator in real space): below 1e-5
    of the image for a galaxy at the centre.  Compared with the exact
    resampling (:func:`metacal_stamps`) in the tests.

    Parameters
    ----------
    f_mom : ndarray (N, 6, n, n // 2 + 1)
        :func:`moment_transforms` of the sky-subtracted stamps.
    p_mom : ndarray (N, 6, n, n // 2 + 1)
        Of each stamp's PSF image (unit sum).
    sigma, dg, half, band, p_floor
        As :func:`metacal_stamps`.
    noise_mom, p_rot_mom : ndarray, optional
        fixnoise: the moment transforms of a noise field per stamp and of
        its PSF turned by 90 degrees.  The noise is processed with the
        turned PSF and the opposite shear, which is R^-1 M_g R n: the same
        as shearing the noise turned by 90 degrees and turning the result
        back (R^-1 S_g R = S_-g for a quarter turn), without the turns.

    Returns
    -------
    ndarray (5, N, 2 half + 1, 2 half + 1), in the order of :data:`SHEARS`.
    """
    n = f_mom.shape[-2]
    real = np.float32 if f_mom.dtype == np.complex64 else np.float64
    ky, kx = kgrid(n)
    ky, kx = ky.astype(real), kx.astype(real)
    tk = gaussian_transform(kx * kx + ky * ky, sigma)
    tk = np.where(tk >= band, tk, 0.0).astype(real)
    if n % 2 == 0:
        tk[n // 2, :] = 0.0
        tk[:, n // 2] = 0.0
    small = np.abs(p_mom[:, 0]) <= p_floor
    parts = _deconvolved_taylor(f_mom, p_mom)
    a1, b1, a2, b2 = _taylor_terms(parts, kx, ky)
    d0 = parts[0]
    if noise_mom is not None:
        nparts = _deconvolved_taylor(noise_mom, p_rot_mom)
        small |= np.abs(p_rot_mom[:, 0]) <= p_floor
        d0 = d0 + nparts[0]
        na1, nb1, na2, nb2 = _taylor_terms(nparts, kx, ky)
        a1 -= na1   # the opposite shear: odd terms change sign
        a2 -= na2
        if nb1 is not None:         # the noise to second order too
            b1 += nb1
            b2 += nb2
    keep = np.where(small, 0.0, tk).astype(real)
    side = 2 * half + 1
    dg = real(dg)
    # the five spectra written in place: T D, T (D +- dg a + dg^2 b)
    spec = np.empty((5,) + d0.shape, dtype=d0.dtype)
    np.multiply(d0, keep, out=spec[0])
    for k, (a, b) in enumerate(((a1, b1), (a2, b2))):
        a *= keep * dg
        b *= keep * (dg * dg)
        b += spec[0]
        np.add(b, a, out=spec[1 + 2 * k])
        np.subtract(b, a, out=spec[2 + 2 * k])
    img = sfft.irfft2(spec, s=(n, n))
    # the output box about the origin pixel 0: rows and columns -half .. half
    idx = np.arange(-half, half + 1) % n
    return img[..., idx[:, None], idx[None, :]]


# -- measuring the images with the chain's own KSB code ---------------------------

def measure_stamps(images, x, y, rg, measure_cfg, sigma_sky):
    """ksb-measure on a batch of stamps: KSB shapes with the chain's own code.

    The stamps are laid out as tiles of one mosaic image and measured by
    :func:`ksb.measure.measure` with the sky fixed at 0 (the stamps are
    sky-subtracted) and ``sigma_sky`` for the S/N, so that the centroid,
    chi, P^sm, P^sh, S/N, r_h and flags are exactly those of the chain.
    Each tile must be at least as large as ksb-measure's stamp for the
    object's rg plus one pixel on each side (the centroid start may round
    to a neighbouring pixel), so that no neighbouring tile is seen.

    Parameters
    ----------
    images : ndarray (N, m, m)
    x, y : ndarray (N,)
        Start positions relative to the tile's centre pixel m // 2.
    rg : ndarray (N,)
    measure_cfg : ksb.measure.MeasureConfig
    sigma_sky : float or ndarray (N,)

    Returns
    -------
    structured ndarray (shapes schema); x, y, xin, yin relative to the
    tile centre.
    """
    from dataclasses import replace

    from .measure import measure

    nobj, m, _ = images.shape
    ncol = max(1, int(np.ceil(np.sqrt(nobj))))
    nrow = max(1, -(-nobj // ncol))
    mosaic = np.zeros((nrow * m, ncol * m))
    row, col = np.divmod(np.arange(nobj), ncol)
    view = mosaic.reshape(nrow, m, ncol, m)
    view[row, :, col, :] = images
    cx = col * m + m // 2
    cy = row * m + m // 2
    cfg = replace(measure_cfg, sky=0.0, sigma_sky=float(np.median(sigma_sky)))
    # one batch: every object gets the largest stamp its tile holds (+ 1 pixel)
    out = measure(mosaic, cx + np.asarray(x) + 1.0, cy + np.asarray(y) + 1.0, rg, cfg,
                  stamp_half=m // 2 - 1)
    for name, c in (("x", cx), ("xin", cx), ("y", cy), ("yin", cy)):
        out[name] -= c + 1.0
    if np.ndim(sigma_sky):   # S/N with each object's own sigma
        out["snr"] *= out["sigsky"] / np.asarray(sigma_sky)
        out["sigsky"] = sigma_sky
    return out


def unshear_positions(tables, shape, dg):
    """The catalogues' positions mapped back to the unsheared frame (in place).

    Each sheared catalogue's x, y (and xin, yin) are in the frame of the
    field sheared about its centre; x -> c + S^-1 (x - c) puts them where
    the object lies on the unsheared image, so that distances between
    objects and to the border do not respond to the shear (``--positions
    fixed``: the data's shear moved shapes, not positions).
    """
    centre = field_centre(shape) + 1.0          # 1-based, as the columns
    for name, g in shear_steps(dg).items():
        si = np.linalg.inv(shear_matrix(*g))
        t = tables[name]
        for cx, cy in (("x", "y"), ("xin", "yin")):
            p = np.column_stack([t[cx], t[cy]]) - centre
            q = p @ si.T + centre
            t[cx], t[cy] = q[:, 0], q[:, 1]
    return tables


# -- the five catalogues of a field, one stamp per object -------------------------------

#: measurement flags that come from the original pixels (the metacal images
#: inherit them: masks and detector defects do not shear with the sky)
PIXEL_FLAGS = ("EDGE", "MASKED", "SATURATED", "NOSKY")


def field_centre(shape):
    """0-based centre of an image of shape (ny, nx): the origin of the field's shear."""
    ny, nx = shape
    return np.array([0.5 * (nx - 1), 0.5 * (ny - 1)])


def stamp_side(half, margin):
    """An FFT-friendly stamp side holding the output box and the margin."""
    return sfft.next_fast_len(2 * (half + margin) + 1, real=True)


def metacal_objects(image, shapes, pixel, sigma, cfg, measure_cfg, noise=None, mask=None,
                    saturate=None, progress=None, background=None):
    """The five metacalibration catalogues of the objects of a SHAPES table.

    Every object gets its own stamp around its detection position (SHAPES'
    xin, yin), sheared about the stamp's centre pixel, and is measured on
    the five images with its own rg, starting at the detection position
    sheared with the stamp (:func:`measure_stamps`).  Positions are then
    put in the frame of the whole field sheared about its centre
    (:func:`field_centre`), so that distances between objects (the
    neighbour cut) and to the border respond to the shear as they would on
    a sheared sky.

    Parameters
    ----------
    image : ndarray (ny, nx)
        The image SHAPES was measured on (sky not subtracted).
    shapes : structured ndarray
        ksb-measure output: xin, yin, rg, sky, sigsky, flags, id.
    pixel : ksb.psf.pixel.PixelPSF
        The pixel PSF model (its image at each object's detection position
        is the PSF deconvolved).
    sigma : float
        Target sigma (pixels).
    cfg : MetacalConfig
    measure_cfg : ksb.measure.MeasureConfig
        The measurement of SHAPES (box, centroid).
    noise : ndarray (ny, nx), optional
        Unit-variance noise field for fixnoise (scaled by each object's sky
        sigma); None: no noise correction.
    mask : ndarray of bool, optional
    saturate : float, optional
    progress : callable(int), optional
    background : ksb.background.Background, optional
        The sky subtracted from the stamps (its level at every pixel) and
        its sigma; default: SHAPES' sky and sigsky of each object.  The
        smooth mesh background is the better choice: ksb-measure's local
        annulus sky, a clipped mode of a few hundred pixels, moves by a
        fraction of the noise when a neighbour's wings in the annulus
        change (e.g. between images of opposite shear), and with it the
        flux and S/N of faint objects.

    Returns
    -------
    dict name -> structured ndarray (shapes schema), rows in SHAPES' order.
    """
    from . import flags as F
    from . import schema
    from .measure import stamp_half_size
    from .stamps import BAD, OFF_IMAGE, SATURATED, PaddedImage

    n = len(shapes)
    out = {name: schema.empty("shapes", n) for name in SHEARS}
    for t in out.values():
        t["id"] = shapes["id"]
        t["flags"] = 0
    xin = np.asarray(shapes["xin"], dtype=float) - 1.0
    yin = np.asarray(shapes["yin"], dtype=float) - 1.0
    rg = np.asarray(shapes["rg"], dtype=float)
    good = np.isfinite(xin) & np.isfinite(yin) & np.isfinite(rg) & (rg > 0)
    from .scalespace import rg_per_rf

    rf = np.asarray(shapes["rf"], dtype=float) if "rf" in shapes.dtype.names else \
        rg / rg_per_rf()
    rf = np.where(np.isfinite(rf) & (rf > 0), rf, rg / rg_per_rf())
    sky = np.nan_to_num(np.asarray(shapes["sky"], dtype=float))
    sig = np.asarray(shapes["sigsky"], dtype=float)
    sig = np.where(np.isfinite(sig), sig, np.nanmedian(sig) if np.isfinite(sig).any() else 1.0)
    if background is not None:
        sig = np.full(n, float(background.sigma))
    det = np.asarray(shapes["flags"], dtype=np.int32) & F.mask("DET_EDGE", "DET_MASKED",
                                                                "DET_SATURATED", "NOSKY")
    for t in out.values():
        t["flags"] = np.where(good, det, F.EDGE | F.NOCONVERGE)
    if not good.any():
        return out
    ny, nx = image.shape
    ix = np.rint(np.where(good, xin, 0.0)).astype(np.int64)
    iy = np.rint(np.where(good, yin, 0.0)).astype(np.int64)
    far = (ix < -1) | (ix > nx) | (iy < -1) | (iy > ny)
    good &= ~far
    # output box: ksb-measure's stamp for the object's rg plus a pixel; objects
    # are grouped by the FFT-friendly stamp side, each group with the box of
    # its largest object (a bigger tile only adds pixels the measurement ignores)
    # (with scale="image" room for rg to grow by GROW on the sheared images)
    grow = GROW if cfg.scale == "image" else 1.0
    need = np.where(good, stamp_half_size(np.where(good, grow * rg, 1.0), measure_cfg) + 1, 0)
    rg_per = np.where(good, rg / rf, 1.0)
    # the stamp holds the whole PSF model too (its wings are continued beyond it)
    sides = np.array([max(stamp_side(int(h), cfg.margin),
                          sfft.next_fast_len(pixel.side, real=True)) for h in need])
    pad = int(sides[good].max()) // 2 + 2 if good.any() else 8
    padded = PaddedImage(image, pad, mask=mask, saturate=saturate)
    noisy = None if noise is None else PaddedImage(noise, pad)
    backs = None if background is None else PaddedImage(background.level, pad)
    centre = field_centre(image.shape)
    steps = shear_steps(cfg.dg)
    for side in np.unique(sides[good]):
        side = int(side)
        sel = np.flatnonzero(good & (sides == side))
        h = int(need[sel].max())
        # the largest rg whose ksb-measure stamp (+ 1) fits the tile
        rg_cap = (h - 2 - measure_cfg.max_shift) / measure_cfg.box_factor
        nchunk = max(1, int(np.ceil(len(sel) * side * side / 4e5)))
        for chunk in np.array_split(sel, nchunk):
            st, status = _cut(padded, ix[chunk], iy[chunk], side)
            if backs is None:
                st -= sky[chunk, None, None]
            else:
                st -= np.nan_to_num(_cut(backs, ix[chunk], iy[chunk], side)[0])
            bad = (status & (OFF_IMAGE | BAD)) != 0
            st[bad] = 0.0
            nz = None
            if noisy is not None:
                nz, _ = _cut(noisy, ix[chunk], iy[chunk], side)
                nz *= sig[chunk, None, None]
            # the noise field to first order in dg: its O(dg^2) terms enter the
            # +dg and -dg images alike, so the response (their difference) is
            # the same without them, and they change the noise power by ~dg^2
            p_mom, p_rot = psf_moments(pixel, xin[chunk] + 1.0, yin[chunk] + 1.0, side,
                                       rotated=nz is not None, dtype=np.complex64,
                                       rotated_order=1)
            # single precision: images good to ~1e-7 of their peak, twice as fast
            imgs = metacal_taylor(moment_transforms(st, side, np.float32), p_mom, sigma, cfg.dg,
                                  h, noise_mom=None if nz is None else
                                  moment_transforms(nz, side, np.float32, order=1),
                                  p_rot_mom=p_rot, band=cfg.band, p_floor=cfg.p_floor)
            # pixels of the original that the whole stamp sees (the kernel
            # spreads a hole or a clipped star over the margin)
            seen = np.bitwise_or.reduce(status.reshape(len(chunk), -1), axis=1)
            pixflag = (np.where(seen & OFF_IMAGE, F.EDGE, 0) | np.where(seen & BAD, F.MASKED, 0)
                       | np.where(seen & SATURATED, F.SATURATED, 0))
            d = np.column_stack([xin[chunk] - ix[chunk], yin[chunk] - iy[chunk]])
            c = np.column_stack([ix[chunk], iy[chunk]]).astype(float)
            nc = len(chunk)
            smats = np.stack([shear_matrix(*steps[name]) for name in SHEARS])
            # the detection position on each image: the peak of the image
            # smoothed with ksb-findpeaks' filter at the object's scale
            # (so that dpos compares two positions of the same image)
            if cfg.scale == "image":
                # position and scale of the detection found again on each image;
                # the four sheared images, one batch, start from the noshear
                # maximum, O(dg) away: Newton then needs two or three steps
                # instead of five or six
                start0, rf0, ok0 = peak_and_scale(imgs[0], d @ smats[0].T, rf[chunk])
                from0 = np.where(ok0[:, None], start0, d)
                starts = np.einsum("ni,kji->knj", from0, smats[1:]).reshape(-1, 2)
                st4, rf4, ok4 = peak_and_scale(
                    imgs[1:].reshape((-1,) + imgs.shape[2:]), starts,
                    np.tile(np.where(ok0, rf0, rf[chunk]), 4), rf_ref=np.tile(rf[chunk], 4))
                start = np.concatenate([start0, st4])
                rf_k = np.concatenate([rf0, rf4])
                ok = np.concatenate([ok0, ok4])
                # the measurement must fit the tile (ksb-measure's stamp + 1):
                # rg is capped there (the cap, a function of the tile alone, is
                # the same on the five images; flagging the objects instead
                # would make a selection that jumps between them)
                rg_k = np.minimum(np.tile(rg_per[chunk], 5) * rf_k, rg_cap)
                rg_k = np.where(ok, rg_k, np.tile(rg[chunk], 5))
                lost = np.where(ok, 0, F.NOCONVERGE)
            else:
                start = np.concatenate([redetect(imgs[k], d @ smats[k].T, rf[chunk])
                                        for k in range(len(SHEARS))])
                rg_k, lost = np.tile(rg[chunk], 5), 0
            # the five images measured in one batch
            res_all = measure_stamps(imgs.reshape((-1,) + imgs.shape[2:]), start[:, 0],
                                     start[:, 1], rg_k, measure_cfg, np.tile(sig[chunk], 5))
            res_all["flags"] |= lost
            for k, name in enumerate(SHEARS):
                res = res_all[k * nc:(k + 1) * nc]
                # the stamp centre in the field sheared about its centre
                base = centre + (c - centre) @ smats[k].T + 1.0
                t = out[name]
                for col in res.dtype.names:
                    if col in ("id", "flags"):
                        continue
                    t[col][chunk] = res[col]
                for col, a in (("x", 0), ("xin", 0), ("y", 1), ("yin", 1)):
                    t[col][chunk] = res[col] + base[:, a]
                t["sky"][chunk] = sky[chunk] if backs is None else \
                    background.level[np.clip(iy[chunk], 0, ny - 1), np.clip(ix[chunk], 0, nx - 1)]
                t["flags"][chunk] |= res["flags"] | pixflag
            if progress is not None:
                progress(len(chunk))
    for t in out.values():
        if "nu" in shapes.dtype.names:
            t["nu"] = shapes["nu"]
    return out


@lru_cache(maxsize=16)
def _psf_basis(coef_bytes, shape, n, rotate, terms, law=None):
    from .psf.pixel import wing_image

    coef = np.frombuffer(coef_bytes).reshape(shape)
    const = terms.index((0, 0))
    wings = wing_image(coef[const] / coef[const].sum(), n, law) * coef[const].sum()
    return psf_moment_basis(coef, n, rotate, wings=wings, const=const)


def psf_moments(pixel, x, y, n, rotated=False, dtype=np.complex128, rotated_order=2):
    """Moment transforms of the pixel PSF model at 1-based (x, y) on an n x n grid.

    Linear in the model's coefficient images, so the transforms of the
    coefficient images are made once per grid size and combined per object;
    each PSF is normalised to unit sum.  The model's extrapolated wings
    (:func:`ksb.psf.pixel.wing_image`) continue it to the stamp's edge.
    Returns (p_mom, p_rot_mom), the
    second (the PSF turned by 90 degrees, for fixnoise) None unless ``rotated``;
    ``rotated_order`` 1: its first three transforms only (a noise field
    sheared to first order, :func:`metacal_objects`).
    """
    from .psf.model import design_matrix

    coef = np.ascontiguousarray(pixel.coef, dtype=float)
    u, v = pixel.norm(np.atleast_1d(x), np.atleast_1d(y))
    a = design_matrix(u, v, pixel.terms)
    out = []
    for rot in ((False, True) if rotated else (False,)):
        basis = _psf_basis(coef.tobytes(), coef.shape, int(n), rot, tuple(pixel.terms),
                           pixel.wing_law)
        # unit sum: the total is linear in the coefficients, so scale them first
        # (one pass over the transforms fewer)
        total = a @ basis[:, 0, 0, 0].real
        # a real matrix times complex transforms: one real product on the
        # interleaved (re, im) view, a quarter of the complex product's work.
        # In double precision: the transform's small values near the band
        # limit are sums of terms of order one (single precision there moved
        # chi by up to 0.1 for a few objects); rounded after
        if rot and rotated_order == 1:
            basis = basis[:, :3]
        flat = basis.view(np.float64).reshape(len(basis), -1)
        mom = ((a / total[:, None]) @ flat).view(np.complex128)
        out.append(mom.reshape((len(a),) + basis.shape[1:]).astype(dtype, copy=False))
    return out[0], (out[1] if rotated else None)


def redetect(images, start, rf):
    """The peak of each image smoothed with ksb-findpeaks' filter W_d at scale rf.

    ksb-findpeaks' position of an object is the peak of the image smoothed
    at its best scale, refined by a Newton step on the 3x3 neighbourhood
    (:func:`ksb.detect.newton_step`); on a metacalibration image the same
    is done at the object's rf (from SHAPES), starting from the pixel
    nearest ``start`` (offsets from the box centre) and climbing to the
    local maximum.  Returns offsets (N, 2) from the box centre; the start
    where no peak is found inside the box.
    """
    from .detect import newton_step
    from .scalespace import transfer

    nobj, m, _ = images.shape
    c = m // 2
    ky = 2.0 * np.pi * np.fft.fftfreq(m)[:, None]
    kx = 2.0 * np.pi * np.fft.rfftfreq(m)[None, :]
    k2 = (kx * kx + ky * ky)[None]
    sm = sfft.irfft2(sfft.rfft2(images) * transfer(k2, np.asarray(rf)[:, None, None]),
                     s=(m, m))
    rows = np.arange(nobj)
    j = np.clip(np.rint(start[:, 1]).astype(int) + c, 1, m - 2)
    i = np.clip(np.rint(start[:, 0]).astype(int) + c, 1, m - 2)
    for _ in range(4):   # climb to the local maximum of the 3x3 neighbourhood
        patch = np.stack([sm[rows, j + a, i + b] for a in (-1, 0, 1) for b in (-1, 0, 1)])
        best = np.argmax(patch, axis=0)
        j = np.clip(j + best // 3 - 1, 1, m - 2)
        i = np.clip(i + best % 3 - 1, 1, m - 2)
    dy, dx, _ = newton_step(_Index(sm), j, i)
    out = np.column_stack([i - c + dx, j - c + dy])
    far = ~np.isfinite(out).all(axis=1) | (np.abs(out - start) > 2.0).any(axis=1)
    return np.where(far[:, None], start, out)


class _Index:
    """``s[j + a, i + b]`` on a stack: the a, b neighbour of each object's (j, i)."""

    def __init__(self, stack):
        self.stack = stack
        self.rows = np.arange(len(stack))

    def __getitem__(self, key):
        j, i = key
        return self.stack[self.rows, j, i]


def _cut(padded, ix, iy, side):
    """Stamps of an even or odd ``side`` whose pixel side // 2 is (ix, iy)."""
    h = side // 2
    st, status = padded.stamps(ix, iy, h)
    if side % 2 == 0:   # the odd stamp of half h is one pixel too big: drop the last
        st, status = st[:, :side, :side], status[:, :side, :side]
    return st, status


# -- the detection re-derived on each image: peak and scale of maximum significance -----

def _hat_moments(images, x0, y0, rf, ratio):
    """M_j[p, q] = sum I ty^p tx^q g_j of the two Gaussians of W_d about (x0, y0).

    j = 0, 1: sigma rf and ratio * rf; tx = (x - x0) / sigma_j, g_j =
    exp(-(tx^2 + ty^2) / 2); p, q = 0 .. 4.  Separable: one batched matrix
    product per Gaussian.  Returns (2, N, 5, 5).
    """
    nobj, m, _ = images.shape
    off = (np.arange(m) - m // 2).astype(images.dtype)
    out = np.empty((2, nobj, 5, 5))
    im = images.astype(float, copy=False)
    for j, rho in enumerate((1.0, ratio)):
        sj = (rho * rf)[:, None]
        tx = (off[None, :] - x0[:, None]) / sj
        ty = (off[None, :] - y0[:, None]) / sj
        # g t^k for k = 0 .. 4 by successive products, in double precision
        px = np.empty((nobj, m, 5))                               # (N, m[x], 5[q])
        py = np.empty((nobj, m, 5))
        px[..., 0] = np.exp(-0.5 * tx * tx)
        py[..., 0] = np.exp(-0.5 * ty * ty)
        tx, ty = tx.astype(float), ty.astype(float)
        for k in range(1, 5):
            np.multiply(px[..., k - 1], tx, out=px[..., k])
            np.multiply(py[..., k - 1], ty, out=py[..., k])
        v = im @ px                                               # (N, m[y], 5[q])
        np.matmul(py.transpose(0, 2, 1), v, out=out[j])           # (N, 5[p], 5[q])
    return out


#: W_d * I and its derivatives (columns: s, x, y, xx, xy, yy, s_, xs, ys, ss)
#: as combinations of one Gaussian's moments a(p, q) = M[p, q] (row 5 p + q),
#: each to be multiplied by c / r^power (:func:`_hat_derivatives`)
_HAT_TERMS = (
    ("s", 0, {(0, 0): 1}),
    ("x", 1, {(0, 1): 1}),
    ("y", 1, {(1, 0): 1}),
    ("xx", 2, {(0, 2): 1, (0, 0): -1}),
    ("xy", 2, {(1, 1): 1}),
    ("yy", 2, {(2, 0): 1, (0, 0): -1}),
    ("s_", 0, {(0, 2): 1, (2, 0): 1, (0, 0): -2}),
    ("xs", 1, {(0, 3): 1, (2, 1): 1, (0, 1): -4}),
    ("ys", 1, {(3, 0): 1, (1, 2): 1, (1, 0): -4}),
    ("ss", 0, {(0, 4): 1, (2, 2): 2, (4, 0): 1, (0, 2): -6, (2, 0): -6, (0, 0): 4}),
)


def _hat_matrix(terms):
    """(25, len(terms)): the coefficient of a(p, q) (row 5 p + q) in each column."""
    mat = np.zeros((25, len(terms)))
    for col, (_, _, coef) in enumerate(terms):
        for (p, q), c in coef.items():
            mat[5 * p + q, col] = c
    return mat


_HAT_MATRIX = _hat_matrix(_HAT_TERMS)
_HAT_POWER = np.array([t[1] for t in _HAT_TERMS], dtype=float)


#: columns of :func:`_hat_derivatives` making the Hessian of S in (x, y, s)
_HESSIAN = np.array([[3, 4, 7], [4, 5, 8], [7, 8, 9]])


def _hat_derivatives(mom, rf, ratio):
    """S = W_d * I at the point, and its derivatives in x0, y0 and s = ln rf.

    From :func:`_hat_moments`; W_d = G(rf) - G(ratio rf) with unit-integral
    Gaussians (Erben et al. 2001, eq. (18)).  Returns (N, 10): columns
    ``s, x, y, xx, xy, yy, s_, xs, ys, ss`` (``s_`` = dS/ds) of
    :data:`_HAT_TERMS`, one matrix product per Gaussian.
    """
    out = 0.0
    for j, (rho, sign) in enumerate(((1.0, 1.0), (ratio, -1.0))):
        r = (rho * rf)[:, None]
        scale = sign / (2.0 * np.pi * r * r) / r ** _HAT_POWER
        out = out + (mom[j].reshape(len(rf), 25) @ _HAT_MATRIX) * scale
    return out


def peak_and_scale(images, start, rf, ratio=2.0, iters=12, tol=1e-5, max_step=0.5,
                   max_dlnr=0.15, rf_ref=None):
    """ksb-findpeaks' detection redone on each image: the peak of nu over position and scale.

    ksb-findpeaks places an object at the maximum over position and filter
    radius of its significance nu = (W_d * I)(x) / sigma_d(rf) (Erben et
    al. 2001, step 1; sigma_d ~ 1/rf for white noise), found on a grid of
    radii and interpolated.  Here the same maximum is found in the
    continuum, by Newton's method in (x, y, ln rf) on L = ln rf +
    ln (W_d * I)(x), with the filter sums evaluated exactly over the
    image's pixels (:func:`_hat_moments`).  The result is a smooth function
    of the image alone (not of the start): measured on each of the five
    metacalibration images it carries the response of the detection's
    position and scale, which a scale kept from the unsheared detection
    misses.

    Parameters
    ----------
    images : ndarray (N, m, m)
    start : ndarray (N, 2)
        Start (x, y) offsets from the centre pixel m // 2.
    rf : ndarray (N,)
        Start filter radius.
    ratio : float
        The filter's ratio (IMCAT rfratio, 2).
    iters, tol : int, float
        Newton iterations, and the step size (pixels, ln rf) that ends them.
    max_step, max_dlnr : float
        Step limits per iteration.
    rf_ref : ndarray (N,), optional
        The radius the result may not stray from by more than a factor 2
        (default: the start ``rf``); on failure ``rf_ref`` is returned.

    Returns
    -------
    pos : ndarray (N, 2)
        Peak offsets (x, y) from the centre pixel.
    rf : ndarray (N,)
        Filter radius of maximum significance.
    ok : ndarray of bool (N,)
        Converged to a maximum within the image (False: start values returned).
    """
    # double precision once here, not per iteration: the filter sums are
    # matrix products of the image with the Gaussians' rows
    images = np.asarray(images, dtype=np.float64)
    dt = np.float64
    x = np.asarray(start[:, 0], dtype=float).copy()
    y = np.asarray(start[:, 1], dtype=float).copy()
    s = np.log(np.asarray(rf, dtype=float))
    rf_ref = np.asarray(rf if rf_ref is None else rf_ref, dtype=float)
    s0 = np.log(rf_ref)
    m = images.shape[-1]
    done = np.zeros(len(x), dtype=bool)
    good = np.ones(len(x), dtype=bool)
    for _ in range(iters):
        act = np.flatnonzero(~done)
        if not act.size:
            break
        r = np.exp(s[act])
        mom = _hat_moments(images if act.size == len(x) else images[act], x[act], y[act], r,
                           ratio)
        d = _hat_derivatives(mom, r, ratio)
        f = d[:, 0]
        with np.errstate(divide="ignore", invalid="ignore"):
            # L = ln rf + ln S: gradient and Hessian in (x, y, s)
            grad1 = d[:, [1, 2, 6]] / f[:, None]                  # dS / S
            g = grad1 + np.array([0.0, 0.0, 1.0])
            h = d[:, _HESSIAN] / f[:, None, None] - grad1[:, :, None] * grad1[:, None, :]
        fine = (f > 0) & np.isfinite(h).all(axis=(1, 2)) & np.isfinite(g).all(axis=1)
        # Newton where the Hessian is negative definite, else a gradient step
        ev = np.full((len(act), 3), np.inf)
        ev[fine] = np.linalg.eigvalsh(h[fine])
        nd = fine & (ev.max(axis=1) < 0)
        step = np.zeros((len(act), 3))
        if nd.any():
            step[nd] = -np.linalg.solve(h[nd], g[nd][..., None])[..., 0]
        grad = fine & ~nd
        step[grad] = 0.1 * g[grad]
        lim = np.array([max_step, max_step, max_dlnr])
        scale = np.max(np.abs(step) / lim, axis=1)
        step /= np.maximum(scale, 1.0)[:, None]
        x[act] += step[:, 0]
        y[act] += step[:, 1]
        s[act] += step[:, 2]
        good[act] &= fine
        done[act] = ~fine | (nd & (np.abs(step).max(axis=1) < tol))
    ok = good & done & (np.abs(x) < m // 2 - 1) & (np.abs(y) < m // 2 - 1) & \
        (np.abs(s - s0) < 0.7)
    pos = np.column_stack([x, y])
    pos[~ok] = start[~ok]
    rf_out = np.where(ok, np.exp(s), rf_ref)
    return pos, rf_out, ok
