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

How the images are computed (everything is exact for band-limited images;
there is no interpolation kernel whose errors would enter the response):

* the stamp and the PSF image are Fourier transformed on the stamp's own
  grid (L x L, origin at the stamp's centre pixel c = L // 2, which is the
  centre of the shear), D(k) = I(k) / P(k);
* a sheared and reconvolved image is a resampled convolution: with the
  shear matrix S (sheared image f(S^-1 x)), T * S[D] evaluated at y equals
  J_s(S^-1 y) with J_s = (T o S) * D, whose transform is
  J_s(k) = T(S^-1 k) D(k) (T is an analytic Gaussian, so T o S is exact);
* J_s is band-limited by the target, so it is a trigonometric polynomial
  on the stamp grid and its value at the (off-grid) points S^-1 y of the
  output box is a finite Fourier sum, evaluated exactly as one matrix
  product (:func:`resampler`) for the whole batch;
* only frequencies where T(S^-1 k) >= ``band`` enter (a round band limit
  in the output frame, the same for all five images), and the Nyquist row
  and column are dropped (a real image has no well-defined off-grid value
  there).

The stamp is periodic on its grid, so light from its far edge wraps onto
the near one through the kernel T / P; the output box keeps ``margin``
pixels (more than the kernel's reach) away from the stamp edges.

Noise.  Deconvolving and shearing the pixel noise makes its correlation
anisotropic, and the measurement responds to that as if it were shear.
"fixnoise" (Sheldon & Huff 2017): a noise field n of the image's variance
goes through the same five operations, is rotated by 90 degrees and added:
the spin-2 part of the noise correlation of O_s + R^-1 O_s(n) cancels to
first order in the shear and in the PSF anisotropy, at the price of twice
the noise variance.  (Drawing n and rotating it before the operations, as
ngmix does, gives the same statistics: a rotated white field is white.)

The target: the smallest round Gaussian whose transform stays below the
PSF's wherever the PSF is below ``p_max`` (0.5) of its peak, for the
sheared frequencies too (:func:`target_sigma`): then T / P <= 1 there, the
noise is not amplified, and the division is safe.  For a Gaussian PSF this
is the PSF dilated by 1 + dg, ngmix's choice for such PSFs.
"""

from dataclasses import dataclass
from functools import lru_cache

import numpy as np
import scipy.fft as sfft

from .config import Config, param
from .errors import KsbValueError

#: the five images, in output order
SHEARS = ("noshear", "1p", "1m", "2p", "2m")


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
                                "the sheared frequencies", gt=0.0)
    p_max: float = param(0.5, "", "the target's transform stays below |P(k)| wherever "
                         "|P(k)| < p_max (noise not amplified there)", gt=0.0, le=1.0)
    fixnoise: bool = param(True, "", "add a noise image through the same operations, rotated "
                           "by 90 degrees (cancels the anisotropy of the sheared noise; "
                           "doubles the noise variance)")
    margin: int = param(8, "pix", "stamp margin around the measurement box (the reach of "
                        "the deconvolution kernel)", ge=2)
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
    out = measure(mosaic, cx + np.asarray(x) + 1.0, cy + np.asarray(y) + 1.0, rg, cfg)
    for name, c in (("x", cx), ("xin", cx), ("y", cy), ("yin", cy)):
        out[name] -= c + 1.0
    if np.ndim(sigma_sky):   # S/N with each object's own sigma
        out["snr"] *= out["sigsky"] / np.asarray(sigma_sky)
        out["sigsky"] = sigma_sky
    return out
