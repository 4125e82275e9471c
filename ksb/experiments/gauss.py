"""The semi-analytic Gaussian experiment (Erben et al. 2001, sect. 4).

Galaxies and stars are elliptical Gaussians (eq. (15))::

    I(x) = A exp(-x'^2 / a^2 - y'^2 / b^2),

a, b the semi-axes of the 1/e isophote (so a = sqrt(2) sigma).  With the
*shape matrix* Q = R(pa) diag(a^2, b^2) R(pa)^T of :mod:`ksb.sim.shear` the
profile is ``I = F / (pi sqrt(det Q)) exp(-x^T Q^-1 x)`` for a total flux F,
and everything the experiment does keeps it Gaussian:

* a reduced shear g maps Q -> S Q S^T exactly (GalSim's area-preserving S,
  :func:`ksb.sim.shear.shear_matrix`);
* convolution with a Gaussian PSF of shape matrix Q* adds shape matrices
  (the covariances Q / 2 add): Q_s = S Q S^T + Q*, whose semi-axes are the
  a_s, b_s "after smoothing with the PSF" of the paper.

The steps:

1. **Galaxies** (:func:`stuff_catalogue`, :func:`gaussian_scales`): a Stuff
   catalogue of the paper's size (about 75000 objects, 15 < m < 28) from
   :func:`ksb.sim.stuff.make_catalogue`.  The paper takes "the intrinsic
   scales a and b from the output of the Stuff program" and reports a mean
   sqrt(ab) of 0.22" +- 0.13", peaked near 0.2": that is the distribution of
   Stuff's *half-light* semi-axes (the disk's 1.678 h, the bulge's r_e;
   bin/bench_stuff.py finds 0.225" +- 0.124").  A galaxy's single
   Gaussian therefore gets the light-weighted mean of its components'
   half-light shape matrices, ``Q = (1 - B/T) Q(1.678 h, q_d) + B/T Q(r_e,
   q_b)`` (both at the galaxy's one position angle); for the 90 % of
   Stuff's galaxies that are pure disks this is exactly a = 1.678 h,
   b = q_d a.  Amplitudes from the magnitude with the zero-point of the
   paper's SkyMaker images, F = 10^(-0.4 (m - 32.6)) ADU (appendix: twelve
   co-added 600 s exposures, ZP 32.6, 36 e-/ADU; with its sky of
   19.9 mag/arcsec^2 that ZP gives a sky noise of ~13 ADU, the sigma_sky the
   paper adopts here).  Centres uniform within a pixel.
2. **PSF**: 0.7" seeing at 0.2"/px, a* = b* = 2.012 px (the paper's value;
   a Gaussian of FWHM 3.5 px has a* = 2.102 px, so the paper's digits look
   transposed -- we keep 2.012); then b*/a* = 0.9 with the major axis along
   x, so that chi*_2 = q*_2 = 0 (a* kept at 2.012 px).
3. **Rendering** (:func:`render`, :func:`mosaic`): every object on its own
   stamp, *point-sampled* at the pixel centres (the paper's "integrals ...
   estimated by discrete sums"; ``oversample`` > 1 averages k x k
   sub-pixel samples instead), the stamps tiled into one image per batch so
   that :func:`ksb.measure.measure` measures them unchanged: no light from
   one stamp reaches another, so the objects are isolated.  Noise: Gaussian
   sky noise sigma_sky = 13 ADU added to the galaxies only, after the
   noise-free measurement of the same pixels.
4. **Measurement**: ``measure`` with the weight scale of the paper,
   rg = 1.107 sqrt(2) a_s b_s / sqrt(a_s^2 + b_s^2) (:func:`weight_scale`),
   the centroid of eq. (16) iterated from the pixel centre of the
   true position, the box |dx|, |dy| <= 3 rg, sky 0, and S/N of
   eq. (17) with sigma_sky = 13 -- also for the noise-free objects,
   whose S/N is then that of the noiseless profile.
5. **Stars** (:func:`star_model`): noise-free PSF images of amplitude
   A* = 10000 at 4 x 4 sub-pixel positions, measured at a fine grid of
   filter scales spanning the galaxies' rg; <tr P*sh / tr P*sm>(rg) (the
   paper's step 6, sect. 5) interpolated to each galaxy's rg;
   q* = (P*sm)^-1 chi* at the stars' own rg (sect. 2.1).
6. **Estimators** (:func:`estimate`): chi^aniso = chi - P^sm q*
   (eq. (6), with the sign of :mod:`ksb.psf.model`),
   P^g of eq. (4), the tensor g = (P^g)^-1 chi^aniso
   (eq. (11)) and the scalar g = chi^aniso / (tr P^g / 2)
   (eq. (12)) -- the functions of :mod:`ksb.shear`.
7. **Field means** (:func:`field_mean`): weights U = 1 / sigma_g^2 from the
   N = 20 nearest neighbours in a parameter space pi_U (none, rg, rg-m,
   rg-S/N; the paper settles on rg-S/N), the weighted mean of
   eq. (10), errors from 200 bootstrap resamplings.  The S/N axis
   is linear (:func:`ksb.shear.weight_space` with ``snr_axis="linear"``):
   about 5 % of the noisy objects have S/N <= 0, which a log axis cannot
   place.  Weights are computed once over the whole catalogue; the
   sub-samples S/N > 2 and S/N < 2 (cut on the *noisy* S/N, the same
   galaxies for the noise-free numbers) average with them.

:func:`run` strings it together for the seven shears of table 1, both
PSFs, noise-free and noisy, plus the round-object runs behind figs. 4
(g = (0.03, 0)) and 8 (g1 = 0.25).
Everything is batched: there is no Python loop over objects or pixels.
"""

import itertools
import time
from dataclasses import asdict, dataclass, field

import numpy as np

from .. import flags as F
from .. import tensors
from ..config import Config, param
from ..errors import KsbValueError
from ..measure import MeasureConfig, measure, stamp_half_size
from ..paper import SHEARS_GAUSSIAN
from ..psf.model import anisotropy_correction, q_star, trace_ratio
from ..shear import (
    bootstrap_error,
    bootstrap_means,
    knn_weights,
    pre_seeing_polarisability,
    scalar_estimate,
    scalar_pg,
    tensor_estimate,
    weight_space,
    weighted_mean,
)
from ..sim.shear import ellipse_from_matrix, shape_matrix, shear_matrix, sheared_matrix
from ..sim.stuff import RE_TO_H, make_catalogue

#: the shears (g1, g2) of the Gaussian experiment (Erben et al. 2001, table 1)
PAPER_SHEARS = SHEARS_GAUSSIAN

#: parameter spaces pi_U of the paper's fig. 4
WEIGHT_SPACES = ("none", "rg", "rg-m", "rg-snr")


@dataclass(frozen=True)
class GaussConfig(Config):
    """Parameters of the experiment (defaults: the paper's).

    Attributes
    ----------
    n : int
        Galaxies per catalogue (the paper: about 75000, 15 < m < 28).
    mag_limits : tuple
        Magnitude range of the Stuff catalogue.
    pixscale : float
        Arcsec per pixel of the CCD (0.2).
    psf_a : float
        a* of the Gaussian PSF, pixels (2.012).
    psf_axis_ratio : float
        b*/a* of the anisotropic PSF (0.9), major axis along x.
    star_amplitude : float
        A* of the stars (10000).
    magzp : float
        Magnitude zero-point: F = 10^(-0.4 (m - magzp)) ADU (32.6).
    sigma_sky : float
        Sky noise per pixel, ADU (13).
    rg_factor : float
        rg = rg_factor sqrt(2) a_s b_s / sqrt(a_s^2 + b_s^2) (1.107).
    box_factor : float
        Integration box half-size in rg (3).
    max_shift : float
        Centroid excursion allowed from the start pixel (ksb-measure's).
    oversample : int
        1: point-sampled at pixel centres; k: mean of k x k sub-pixel samples.
    knn : int
        Neighbours for the weights (20).
    nboot : int
        Bootstrap resamplings (200).
    snr_cut : float
        The S/N that splits the sub-samples (2).
    snr_cuts : tuple
        Further S/N cuts reported (sub-samples S/N > each).
    star_correction : str
        "trace": P^g = P^sh - P^sm <tr P*sh / tr P*sm> (the paper's step 6);
        "tensor": P^g = P^sh - P^sm <(P*sm)^-1 P*sh> (eq. (4)).
    star_offsets : int
        Stars at star_offsets^2 sub-pixel positions, symmetric about the
        pixel centre.
    star_rg_step : float
        Spacing of the stars' filter scales, in ln rg.
    shears : tuple
        (g1, g2) pairs (table 1).
    round_shear : tuple
        Shear of the round-object catalogue of fig. 4.
    aniso_shear : tuple
        Shear of the analytic round objects of fig. 8.
    rgbins : int
        rg bins of fig. 4 (equal numbers of galaxies).
    chunk_pixels : int
        Pixels per rendered mosaic.
    seed : int
    """

    n: int = param(75000, "", "galaxies per catalogue (the paper: ~75000)", ge=1)
    mag_limits: tuple = (15.0, 28.0)
    pixscale: float = 0.2
    psf_a: float = param(2.012, "pix", "a* of the Gaussian PSF", gt=0.0)
    psf_axis_ratio: float = param(0.9, "", "b*/a* of the anisotropic PSF", gt=0.0, le=1.0)
    star_amplitude: float = 1.0e4
    magzp: float = param(32.6, "mag", "magnitude zero-point: flux = 10^(-0.4 (m - ZP)) ADU "
                         "(Erben et al. 2001, sect. 6: 32.6)")
    sigma_sky: float = param(13.0, "ADU", "sky noise per pixel", ge=0.0)
    rg_factor: float = 1.107
    box_factor: float = MeasureConfig.box_factor
    max_shift: float = param(MeasureConfig.max_shift, "pix", "largest centroid excursion from "
                             "the start pixel", ge=0.0)
    oversample: int = param(1, "", "1: point-sampled pixels; k: mean of k x k sub-pixel "
                            "samples", ge=1)
    knn: int = param(20, "", "neighbours for the weights", ge=1)
    nboot: int = param(200, "", "bootstrap resamplings", ge=2)
    snr_cut: float = 2.0
    snr_cuts: tuple = (5.0, 10.0, 20.0)
    star_correction: str = param("trace", "", "P^g with <tr P*sh / tr P*sm> (the paper's "
                                 "step 6) or <(P*sm)^-1 P*sh>", choices=("trace", "tensor"))
    star_offsets: int = 4
    star_rg_step: float = 0.02
    shears: tuple = PAPER_SHEARS
    round_shear: tuple = (0.03, 0.0)
    aniso_shear: tuple = (0.25, 0.0)
    rgbins: int = 8
    chunk_pixels: int = 4_000_000
    seed: int = param(1, "", "random seed (catalogue, centres, noise, bootstrap)", ge=0)

    def check(self):
        if self.star_offsets < 1:
            raise KsbValueError("must be >= 1", "star_offsets")
        for g in tuple(self.shears) + (self.round_shear, self.aniso_shear):
            shear_matrix(*g)  # |g| < 1

    def measure_config(self):
        """The :class:`ksb.measure.MeasureConfig` of the experiment (sky 0, sigma_sky)."""
        # the centroid iterated from the true position (sect. 4, eq. (16))
        return MeasureConfig(box_factor=self.box_factor, max_shift=self.max_shift, sky=0.0,
                             sigma_sky=self.sigma_sky, magzp=self.magzp, centroid="iterate")


# -- galaxies -----------------------------------------------------------------------

def stuff_catalogue(stuff_cfg, n, rng, mag_limits=(15.0, 28.0)):
    """A Stuff catalogue of exactly ``n`` galaxies with mag_limits[0] < m < mag_limits[1].

    One 2048^2 field at 0.206"/px holds ~32000 galaxies with 15 < I < 28;
    the field is enlarged (same pixel scale and model) until it holds at
    least n, and a random subset of n is kept.  Positions are irrelevant
    here (every galaxy gets its own stamp).

    Parameters
    ----------
    stuff_cfg : ksb.sim.stuff.StuffConfig
    n : int
    rng : numpy.random.Generator
    mag_limits : (float, float)
    """
    cfg = stuff_cfg.with_(mag_limits=tuple(mag_limits), margin=0.0)
    scale = 1.0
    for _ in range(8):
        c = cfg.with_(nx=int(np.ceil(cfg.nx * scale)), ny=int(np.ceil(cfg.ny * scale)))
        cat = make_catalogue(c, rng)
        cat = cat[(cat["mag"] > mag_limits[0]) & (cat["mag"] < mag_limits[1])]
        if len(cat) >= n:
            keep = np.sort(rng.choice(len(cat), size=n, replace=False))
            return cat[keep]
        # 10 % more area than the count suggests
        scale *= np.sqrt(1.1 * n / max(len(cat), 1))
    raise KsbValueError(f"could not make {n} galaxies with {mag_limits[0]} < m < "
                        f"{mag_limits[1]}", "n, mag_limits")


def gaussian_scales(cat, pixscale):
    """Intrinsic a, b (pixels) and pa (deg) of one Gaussian per Stuff galaxy.

    The light-weighted mean of the bulge's and the disk's *half-light*
    shape matrices, Q = (1 - B/T) Q(1.678 h0, q_d0, pa0) + B/T Q(r_e0, q_b0,
    pa0) (B/T in the observed band): a pure disk gets a = 1.678 h0 (its
    half-light semi-major axis), b = q_d0 a, a pure bulge a = r_e0.  The mean
    sqrt(ab) of these is the paper's 0.22" +- 0.13" (module docstring).

    Parameters
    ----------
    cat : structured ndarray (``catalogue`` schema)
    pixscale : float
        arcsec / pixel.

    Returns
    -------
    a, b, pa : ndarrays
    """
    bt = np.clip(np.asarray(cat["bt"], dtype=float), 0.0, 1.0)
    d = shape_matrix(RE_TO_H * cat["disk_h0"] / pixscale, cat["disk_q0"], cat["disk_pa0"])
    b_ = shape_matrix(cat["bulge_re0"] / pixscale, cat["bulge_q0"], cat["bulge_pa0"])
    q = [(1.0 - bt) * qd + bt * qb for qd, qb in zip(d, b_)]
    a, ratio, pa = ellipse_from_matrix(*q)
    return a, ratio * a, pa


@dataclass
class Galaxies:
    """Intrinsic Gaussian galaxies: arrays over the objects.

    a, b in pixels, pa in deg (CCW from +x), flux in ADU, mag the Stuff
    magnitude, dx, dy the true centre minus the centre of its pixel.
    """

    a: np.ndarray
    b: np.ndarray
    pa: np.ndarray
    flux: np.ndarray
    mag: np.ndarray
    dx: np.ndarray
    dy: np.ndarray

    def __len__(self):
        return len(self.a)

    def round(self):
        """The same galaxies made intrinsically round with the same sqrt(ab)."""
        r = np.sqrt(self.a * self.b)
        return Galaxies(r, r.copy(), np.zeros_like(r), self.flux, self.mag, self.dx, self.dy)


def galaxies_from_catalogue(cat, cfg, rng):
    """:class:`Galaxies` from a Stuff catalogue: scales, fluxes, random sub-pixel centres."""
    a, b, pa = gaussian_scales(cat, cfg.pixscale)
    mag = np.asarray(cat["mag"], dtype=float)
    flux = 10.0 ** (-0.4 * (mag - cfg.magzp))
    dx, dy = rng.uniform(-0.5, 0.5, (2, len(a)))
    return Galaxies(a, b, pa, flux, mag, dx, dy)


def psf_shape(cfg, anisotropic):
    """Shape matrix (Q11, Q12, Q22) of the PSF, pixels^2.

    Isotropic: a* = b* = psf_a.  Anisotropic: a* = psf_a along x,
    b* = psf_axis_ratio a*, so that chi*_2 = q*_2 = 0.
    """
    q = cfg.psf_axis_ratio if anisotropic else 1.0
    return tuple(float(v) for v in shape_matrix(cfg.psf_a, q, 0.0))


def observed_shape(gal, g, psf):
    """Shape matrix of the sheared galaxy convolved with the PSF: S Q S^T + Q*.

    Parameters
    ----------
    gal : Galaxies
    g : (g1, g2)
    psf : (Q11, Q12, Q22) of the PSF
    """
    p11, p12, p22 = sheared_matrix(*shape_matrix(gal.a, gal.b / gal.a, gal.pa), *g)
    return p11 + psf[0], p12 + psf[1], p22 + psf[2]


def weight_scale(q11, q12, q22, factor=1.107):
    """rg = factor sqrt(2) a_s b_s / sqrt(a_s^2 + b_s^2) (Erben et al. 2001, sect. 4).

    a_s^2, b_s^2 are the eigenvalues of the smoothed shape matrix, so
    rg = factor sqrt(2 det Q_s / tr Q_s); for a round object rg = factor a_s.
    """
    det = np.asarray(q11) * q22 - np.asarray(q12) ** 2
    return factor * np.sqrt(2.0 * det / (np.asarray(q11) + q22))


# -- rendering and measurement ------------------------------------------------------

def cell_half(rg, cfg):
    """Half-size of an object's stamp: holds ksb-measure's whole stamp around it."""
    return stamp_half_size(np.asarray(rg, dtype=float), cfg.measure_config()) + 1


def render(q11, q12, q22, flux, dx, dy, half, oversample=1):
    """Point-sampled Gaussians F / (pi sqrt(det Q)) exp(-x^T Q^-1 x) on (N, L, L) stamps.

    Stamp pixel (half, half) is the pixel whose centre is nearest the true
    centre, which lies at (dx, dy) from it; L = 2 half + 1.

    Parameters
    ----------
    q11, q12, q22 : ndarray (N,)
        Shape matrices, pixels^2.
    flux : ndarray (N,)
    dx, dy : ndarray (N,)
        Sub-pixel offsets of the true centre, in [-0.5, 0.5).
    half : int
    oversample : int
        k > 1: each pixel is the mean of k x k samples at the centres of its
        sub-pixels (a pixel-integrated image as k grows).
    """
    q11, q12, q22, flux, dx, dy = (np.asarray(v, dtype=float)
                                   for v in (q11, q12, q22, flux, dx, dy))
    det = q11 * q22 - q12 * q12
    i11, i12, i22 = q22 / det, -q12 / det, q11 / det
    grid = np.arange(-half, half + 1, dtype=float)
    sub = (np.arange(oversample) + 0.5) / oversample - 0.5
    n, m = len(flux), len(grid)
    out = np.zeros((n, m, m))
    for sy in sub:
        y = grid[None, :] + sy - dy[:, None]
        for sx in sub:
            x = grid[None, :] + sx - dx[:, None]
            e = (i11[:, None] * x * x)[:, None, :] + (i22[:, None] * y * y)[:, :, None]
            e += (2.0 * i12[:, None, None]) * y[:, :, None] * x[:, None, :]
            np.negative(e, out=e)
            out += np.exp(e, out=e)
    out *= (flux / (np.pi * np.sqrt(det) * oversample * oversample))[:, None, None]
    return out


def mosaic(stamps):
    """Tile (N, L, L) stamps into one image, row by row.

    Returns
    -------
    image : ndarray (nrow L, ncol L)
    x0, y0 : ndarray (N,)
        0-based image coordinates of each stamp's centre pixel.
    """
    n, m, _ = stamps.shape
    ncol = int(np.ceil(np.sqrt(n)))
    nrow = int(np.ceil(n / ncol))
    full = np.zeros((nrow * ncol, m, m))
    full[:n] = stamps
    image = full.reshape(nrow, ncol, m, m).transpose(0, 2, 1, 3).reshape(nrow * m, ncol * m)
    k = np.arange(n)
    half = (m - 1) // 2
    return image, (k % ncol) * m + half, (k // ncol) * m + half


@dataclass
class Measured:
    """ksb-measure tables of the same objects without and with sky noise.

    ``dclean``, ``dnoisy``: (N, 2) measured centroid minus true centre (px).
    """

    clean: np.ndarray
    noisy: np.ndarray
    dclean: np.ndarray
    dnoisy: np.ndarray


def measure_gaussians(shape, flux, dx, dy, rg, cfg, noise_rng=None, progress=None):
    """Render every object on its own stamp and measure it with :func:`ksb.measure.measure`.

    Objects are grouped by stamp size; each group is rendered in batches
    of about ``cfg.chunk_pixels`` pixels, tiled into one image
    (:func:`mosaic`) and measured at the pixel centres of the true
    positions with the weight scale ``rg``.  With ``noise_rng`` the same
    image plus Gaussian noise of sigma ``cfg.sigma_sky`` is measured too.

    Parameters
    ----------
    shape : (Q11, Q12, Q22) ndarrays (N,)
        Observed (sheared, smoothed) shape matrices.
    flux, dx, dy, rg : ndarrays (N,)
    cfg : GaussConfig
    noise_rng : numpy.random.Generator, optional
    progress : callable(int), optional
        Called with the number of objects done after each batch.

    Returns
    -------
    Measured (``noisy`` and ``dnoisy`` None without noise_rng)
    """
    q11, q12, q22 = (np.asarray(v, dtype=float) for v in shape)
    n = len(flux)
    mcfg = cfg.measure_config()
    half = cell_half(rg, cfg)
    tables = {"clean": None, "noisy": None}
    delta = {"clean": np.full((n, 2), np.nan), "noisy": np.full((n, 2), np.nan)}
    out_idx = []
    parts = {"clean": [], "noisy": []}
    for h in np.unique(half):
        sel = np.flatnonzero(half == h)
        side = 2 * int(h) + 1
        per = max(1, cfg.chunk_pixels // (side * side))
        for start in range(0, len(sel), per):
            idx = sel[start:start + per]
            stamps = render(q11[idx], q12[idx], q22[idx], flux[idx], dx[idx], dy[idx], int(h),
                            cfg.oversample)
            image, x0, y0 = mosaic(stamps)
            del stamps
            images = {"clean": image}
            if noise_rng is not None:
                images["noisy"] = image + noise_rng.normal(0.0, cfg.sigma_sky, image.shape)
            for key, img in images.items():
                t = measure(img, x0 + 1.0, y0 + 1.0, rg[idx], mcfg)
                parts[key].append(t)
                delta[key][idx, 0] = t["x"] - (x0 + 1.0 + dx[idx])
                delta[key][idx, 1] = t["y"] - (y0 + 1.0 + dy[idx])
            out_idx.append(idx)
            if progress is not None:
                progress(len(idx))
    order = np.argsort(np.concatenate(out_idx)) if out_idx else np.zeros(0, int)
    for key, part in parts.items():
        if part:
            tables[key] = np.concatenate(part)[order]
            tables[key]["id"] = np.arange(1, n + 1)
    return Measured(tables["clean"], tables["noisy"], delta["clean"],
                    delta["noisy"] if noise_rng is not None else None)


# -- stars --------------------------------------------------------------------------

@dataclass
class StarModel:
    """The stars' quantities of one PSF.

    Attributes
    ----------
    rg : ndarray
        Filter scales (pixels), increasing.
    ratio : ndarray
        <tr P*sh / tr P*sm> at each scale (mean over sub-pixel positions).
    tensor : ndarray (n, 2, 2)
        <(P*sm)^-1 P*sh> at each scale.
    rg_star : float
        The stars' own weight scale (:func:`weight_scale` of the PSF).
    chi : ndarray (2,)
        <chi*> at rg_star.
    q : ndarray (2,)
        q* = <(P*sm)^-1 chi*> at rg_star, pix^2.
    """

    rg: np.ndarray
    ratio: np.ndarray
    tensor: np.ndarray
    rg_star: float
    chi: np.ndarray
    q: np.ndarray

    def _interp(self, values, rg):
        return np.interp(np.log(np.asarray(rg, dtype=float)), np.log(self.rg), values)

    def ratio_at(self, rg):
        """<tr P*sh / tr P*sm> interpolated (linearly in ln rg) to ``rg``."""
        return self._interp(self.ratio, rg)

    def tensor_at(self, rg):
        """<(P*sm)^-1 P*sh> interpolated to ``rg``, (N, 2, 2)."""
        rg = np.atleast_1d(rg)
        out = np.empty((len(rg), 2, 2))
        for i in range(2):
            for j in range(2):
                out[:, i, j] = self._interp(self.tensor[:, i, j], rg)
        return out


def star_offsets(k):
    """k^2 sub-pixel offsets on a grid symmetric about the pixel centre."""
    o = (np.arange(k) + 0.5) / k - 0.5
    ox, oy = np.meshgrid(o, o)
    return ox.ravel(), oy.ravel()


def measure_stars(psf, rg, cfg, offsets=None):
    """ksb-measure table of noise-free stars (amplitude A*) at every (scale, offset) pair.

    Returns the table, rows ordered scale-major, and the number of offsets.
    """
    ox, oy = star_offsets(cfg.star_offsets) if offsets is None else offsets
    rg = np.atleast_1d(np.asarray(rg, dtype=float))
    k = len(ox)
    n = len(rg) * k
    det = psf[0] * psf[2] - psf[1] ** 2
    flux = np.full(n, cfg.star_amplitude * np.pi * np.sqrt(det))
    shape = tuple(np.full(n, v) for v in psf)
    m = measure_gaussians(shape, flux, np.tile(ox, len(rg)), np.tile(oy, len(rg)),
                          np.repeat(rg, k), cfg)
    return m.clean, k


def star_model(psf, rg_lo, rg_hi, cfg):
    """:class:`StarModel` of a PSF for galaxies with rg_lo <= rg <= rg_hi.

    Parameters
    ----------
    psf : (Q11, Q12, Q22)
    rg_lo, rg_hi : float
        The grid spans them (plus one step each side) in steps of
        ``cfg.star_rg_step`` in ln rg.
    cfg : GaussConfig
    """
    step = cfg.star_rg_step
    lo, hi = np.log(rg_lo) - step, np.log(rg_hi) + step
    grid = np.exp(np.linspace(lo, hi, max(2, int(np.ceil((hi - lo) / step)) + 1)))
    t, k = measure_stars(psf, grid, cfg)
    psm, psh = tensors.from_columns(t, "psm"), tensors.from_columns(t, "psh")
    ratio = trace_ratio(t)
    tensor = np.linalg.solve(psm, psh)
    ratio = ratio.reshape(len(grid), k).mean(axis=1)
    tensor = tensor.reshape(len(grid), k, 2, 2).mean(axis=1)
    rg_star = float(weight_scale(*psf, factor=cfg.rg_factor))
    s, _ = measure_stars(psf, [rg_star], cfg)
    e = np.column_stack([s["e1"], s["e2"]])
    q = q_star(e, tensors.from_columns(s, "psm")).mean(axis=0)
    return StarModel(grid, ratio, tensor, rg_star, e.mean(axis=0), q)


# -- estimators ---------------------------------------------------------------------

@dataclass
class Estimates:
    """Per-galaxy shear estimates of one measurement.

    g, g_s : (N, 2) tensor and scalar; pg_s : (N,) tr(P^g) / 2; ok : finite
    estimates; rg, snr, mag : the weight-space coordinates.
    """

    g: np.ndarray
    g_s: np.ndarray
    pg_s: np.ndarray
    ok: np.ndarray
    rg: np.ndarray
    snr: np.ndarray
    mag: np.ndarray


def estimate(shapes, stars, mag, correction="trace"):
    """Anisotropy correction, P^g and both estimates for ksb-measure rows.

    chi^aniso = chi - P^sm q* (Erben et al. 2001, eq. (6)), P^g = P^sh - P^sm
    <tr P*sh / tr P*sm>(rg) (eq. (4) with the paper's step-6
    ratio; ``correction="tensor"``: the full <(P*sm)^-1 P*sh>), tensor
    g = (P^g)^-1 chi^aniso (eq. (11)), scalar chi^aniso / P^g_s
    (eq. (12)).
    """
    e = np.column_stack([shapes["e1"], shapes["e2"]]).astype(float)
    psm, psh = tensors.from_columns(shapes, "psm"), tensors.from_columns(shapes, "psh")
    rg = np.asarray(shapes["rg"], dtype=float)
    q = np.broadcast_to(stars.q, e.shape)
    e_aniso = anisotropy_correction(e, psm, q)
    if correction == "tensor":
        pg = psh - tensors.matmul(psm, stars.tensor_at(rg))
    else:
        pg = pre_seeing_polarisability(psh, psm, stars.ratio_at(rg))
    g = tensor_estimate(pg, e_aniso)
    g_s = scalar_estimate(pg, e_aniso)
    ok = np.isfinite(g).all(axis=1) & np.isfinite(g_s).all(axis=1)
    return Estimates(g, g_s, scalar_pg(pg), ok, rg, np.asarray(shapes["snr"], dtype=float),
                     np.asarray(mag, dtype=float))


def weight_points(space, est, sel):
    """The scaled parameter space pi_U for the galaxies ``sel``; None for "none".

    "rg-snr" is :func:`ksb.shear.weight_space` with a linear S/N axis; "rg-m"
    the same scaling with the magnitude as second axis; "rg" its first axis.
    """
    rg, snr, mag = est.rg[sel], est.snr[sel], est.mag[sel]
    if space == "none":
        return None
    if space == "rg":
        return weight_space(rg, snr, "linear")[:, :1]
    if space == "rg-m":
        return weight_space(rg, mag, "linear")
    if space == "rg-snr":
        return weight_space(rg, snr, "linear")
    raise KsbValueError(f"unknown weight space {space!r}; known: {', '.join(WEIGHT_SPACES)}",
                        "space")


def galaxy_weights(est, sel, space="rg-snr", k=20):
    """Tensor and scalar weights U = 1 / sigma_g^2 of ``sel`` (kNN, the paper's sect. 2.1)."""
    pts = weight_points(space, est, sel)
    if pts is None:
        one = np.ones(len(sel))
        return one, one.copy()
    return knn_weights(pts, est.g[sel], k), knn_weights(pts, est.g_s[sel], k)


def field_mean(g, w, nboot, rng):
    """Weighted mean (Erben et al. 2001, eq. (10)) and bootstrap error (sect. 4.2)."""
    if len(w) == 0:
        nan = np.full(2, np.nan)
        return nan, nan
    mean = weighted_mean(g, w)
    boot = bootstrap_means([(g, w)], nboot, rng)[0]
    return mean, bootstrap_error(boot)


def centroid_noise(shape, flux, rg, sigma):
    """Expected rms error of the weighted centroid (Erben et al. 2001, eq. (16)) from pixel noise.

    Linearising the centroid condition F(c) = sum (x - c) I W(x - c) = 0 of
    a Gaussian object about its true centre: the noise n adds
    b = sum x n W, whose covariance is sigma^2 sum x x^T W^2 = sigma^2 pi
    rg^4 / 2 (unit matrix; W^2 is a Gaussian of variance rg^2 / 2), and the
    response is the Jacobian A = M00 - Q / rg^2 (:func:`ksb.measure._centroid`).
    With C = Q_s / 2 the profile's covariance, the weighted profile I W is
    a Gaussian of covariance C_e = (C^-1 + 1 / rg^2)^-1 and
    M00 = F rg^2 / sqrt(det(C + rg^2)), Q = M00 C_e, so
    cov(delta) = sigma^2 pi rg^4 / 2 A^-2.  For a round object this is
    about rg / (S/N) per axis (S/N of eq. (17)): the pixel noise that
    gives S/N = 2 moves the centroid by about a pixel.

    Parameters
    ----------
    shape : (Q11, Q12, Q22) ndarrays
        Observed shape matrices (pixels^2).
    flux, rg : ndarrays
    sigma : float
        Pixel noise.

    Returns
    -------
    ndarray (N, 2): rms error along x and y (continuous integrals, no box).
    """
    c11, c12, c22 = (0.5 * np.asarray(v, dtype=float) for v in shape)
    s2 = np.asarray(rg, dtype=float) ** 2
    d11, d22 = c11 + s2, c22 + s2
    det_d = d11 * d22 - c12 * c12
    m00 = np.asarray(flux, dtype=float) * s2 / np.sqrt(det_d)
    # C_e = (C^-1 + 1/s2)^-1 = s2 C (C + s2)^-1 ;  1 - C_e / s2 = s2 (C + s2)^-1
    a11, a12, a22 = d22 / det_d * s2, -c12 / det_d * s2, d11 / det_d * s2
    a11, a12, a22 = m00 * a11, m00 * a12, m00 * a22
    det_a = a11 * a22 - a12 * a12
    # A^-2 diagonal: (A^-1)^2 with A^-1 = [[a22, -a12], [-a12, a11]] / det_a
    inv2_11 = (a22 * a22 + a12 * a12) / det_a ** 2
    inv2_22 = (a11 * a11 + a12 * a12) / det_a ** 2
    k = sigma * sigma * np.pi * s2 * s2 / 2.0
    return np.column_stack([np.sqrt(k * inv2_11), np.sqrt(k * inv2_22)])


# -- the experiment -----------------------------------------------------------------

PSFS = ("iso", "aniso")

#: S/N bins of the centroid-noise table
SNR_BINS = (-np.inf, 0.0, 2.0, 5.0, 10.0, 20.0, 50.0, np.inf)


def _rng(cfg, *tags):
    return np.random.default_rng([cfg.seed] + [int(t) for t in tags])


def sample_name(op, cut):
    return f"snr{op}{cut:g}"


def samples(snr, ok, cfg):
    """Sub-samples (index arrays) of the galaxies with a finite noisy estimate.

    "all", S/N > snr_cut and S/N <= snr_cut (named ``snr<2``, the paper's
    S/N < 2), and S/N > each of ``cfg.snr_cuts``.
    """
    with np.errstate(invalid="ignore"):
        hi = snr > cfg.snr_cut
        out = {"all": np.flatnonzero(ok), sample_name(">", cfg.snr_cut): np.flatnonzero(ok & hi),
               sample_name("<", cfg.snr_cut): np.flatnonzero(ok & ~hi)}
        for c in cfg.snr_cuts:
            out[sample_name(">", c)] = np.flatnonzero(ok & (snr > c))
    return out


def means_rows(est, sel_w, groups, cfg, rng, base, space="rg-snr"):
    """Rows of weighted means and bootstrap errors for both estimators.

    Weights come from the galaxies ``sel_w`` (indices); each group (name ->
    indices) averages its members that are in ``sel_w`` with their weights.
    """
    w, w_s = galaxy_weights(est, sel_w, space, cfg.knn)
    pos = np.full(len(est.ok), -1)
    pos[sel_w] = np.arange(len(sel_w))
    rows = []
    for name, idx in groups.items():
        idx = idx[pos[idx] >= 0]
        for estimator, g, ww in (("tensor", est.g, w), ("scalar", est.g_s, w_s)):
            mean, err = field_mean(g[idx], ww[pos[idx]], cfg.nboot, rng)
            rows.append(dict(base, sample=name, estimator=estimator, n=len(idx),
                             g1=mean[0], g1_err=err[0], g2=mean[1], g2_err=err[1]))
    return rows


def centroid_rows(delta, predicted, snr, base):
    """Measured and expected (:func:`centroid_noise`) centroid rms in S/N bins."""
    rows = []
    with np.errstate(invalid="ignore"):
        for lo, hi in itertools.pairwise(SNR_BINS):
            s = (snr > lo) & (snr <= hi) & np.isfinite(delta).all(axis=1)
            if not s.any():
                continue
            rms = np.sqrt((delta[s] ** 2).mean(axis=0))
            exp = np.sqrt((predicted[s] ** 2).mean(axis=0))
            rows.append(dict(base, snr_lo=lo, snr_hi=hi, n=int(s.sum()), rms_dx=rms[0],
                             rms_dy=rms[1], expected_dx=exp[0], expected_dy=exp[1]))
    return rows


@dataclass
class Result:
    """Everything :func:`run` measured (lists of row dicts, ready for tables)."""

    config: dict
    catalogue: dict                                 # statistics of the galaxies
    stars: dict                                     # psf name -> StarModel
    main: list = field(default_factory=list)        # field means: psf/shear/noise/sample/estimator
    centroid: list = field(default_factory=list)    # centroid rms per psf/shear/S/N bin
    counts: list = field(default_factory=list)      # per run: failures, P^g_s <= 0, S/N < cut
    weightbest: list = field(default_factory=list)  # the paper's fig. 4
    rganiso: list = field(default_factory=list)     # the paper's fig. 8
    timing: dict = field(default_factory=dict)


def catalogue_stats(gal, pixscale):
    """sqrt(ab) statistics (arcsec), mean axis ratio, magnitude range of the galaxies."""
    s = np.sqrt(gal.a * gal.b) * pixscale
    hist, edges = np.histogram(s, bins=np.arange(0.0, 1.5, 0.02))
    k = int(hist.argmax())
    return {"n": len(gal), "sqrtab_mean": float(s.mean()), "sqrtab_std": float(s.std()),
            "sqrtab_median": float(np.median(s)), "sqrtab_mode": float(edges[k] + 0.01),
            "q_mean": float(np.mean(gal.b / gal.a)), "mag_min": float(gal.mag.min()),
            "mag_max": float(gal.mag.max())}


def shear_run(gal, g, psf, stars, cfg, tag, progress=None):
    """One catalogue at one shear and PSF, measured noise-free and noisy.

    Returns the noise-free and noisy :class:`Estimates`, the
    :class:`Measured` tables and the observed shape matrices.
    """
    shape = observed_shape(gal, g, psf)
    rg = weight_scale(*shape, factor=cfg.rg_factor)
    m = measure_gaussians(shape, gal.flux, gal.dx, gal.dy, rg, cfg,
                          noise_rng=_rng(cfg, 2, *tag), progress=progress)
    clean = estimate(m.clean, stars, gal.mag, cfg.star_correction)
    noisy = estimate(m.noisy, stars, gal.mag, cfg.star_correction)
    return clean, noisy, m, shape


def run(cfg, stuff_cfg, progress=None, log=None):
    """The whole experiment of Erben et al. (2001), sect. 4.

    The seven shears x two PSFs (isotropic, b*/a* = 0.9), each measured
    noise-free and with sky noise, field means for the sub-samples; then
    the round-object runs of the paper's figs. 4 and 8.  The
    same galaxies (intrinsic shapes, fluxes, sub-pixel centres) are used
    at every shear; the noise differs.

    Parameters
    ----------
    cfg : GaussConfig
    stuff_cfg : ksb.sim.stuff.StuffConfig
        The Stuff model (configs/stuff.yaml); its field is enlarged to hold
        ``cfg.n`` galaxies with ``cfg.mag_limits``.
    progress : callable(int), optional
        Objects measured, after each batch (for a progress bar):
        ``(2 len(shears) + 1) n`` in all, plus the objects of fig. 8.
    log : callable(str), optional
        One line per finished step.

    Returns
    -------
    Result
    """
    log = log or (lambda msg: None)
    t_start = time.perf_counter()
    cat = stuff_catalogue(stuff_cfg, cfg.n, _rng(cfg, 0), cfg.mag_limits)
    gal = galaxies_from_catalogue(cat, cfg, _rng(cfg, 1))
    res = Result(config=asdict(cfg), catalogue=catalogue_stats(gal, cfg.pixscale), stars={})
    res.timing["catalogue"] = time.perf_counter() - t_start
    log(f"{len(gal)} galaxies, sqrt(ab) = {res.catalogue['sqrtab_mean']:.3f}\" +- "
        f"{res.catalogue['sqrtab_std']:.3f}\" ({time.perf_counter() - t_start:.1f} s)")

    psfs = {name: psf_shape(cfg, name == "aniso") for name in PSFS}
    # every rg the galaxies will need, for the stars' filter-scale grid
    rgs = [weight_scale(*observed_shape(gal, g, psfs[p]), factor=cfg.rg_factor)
           for p in PSFS for g in cfg.shears]
    rgs.append(weight_scale(*observed_shape(gal.round(), cfg.round_shear, psfs["iso"]),
                            factor=cfg.rg_factor))
    rg_lo = min(float(r.min()) for r in rgs)
    rg_hi = max(float(r.max()) for r in rgs)
    t0 = time.perf_counter()
    for name, psf in psfs.items():
        res.stars[name] = star_model(psf, rg_lo, rg_hi, cfg)
        s = res.stars[name]
        log(f"stars {name}: rg* = {s.rg_star:.3f} px, chi* = ({s.chi[0]:.4f}, {s.chi[1]:.4f}),"
            f" q* = ({s.q[0]:.4f}, {s.q[1]:.4f}) px^2, {len(s.rg)} filter scales "
            f"{s.rg[0]:.2f}-{s.rg[-1]:.2f} px")
    res.timing["stars"] = time.perf_counter() - t0

    for ip, pname in enumerate(PSFS):
        for ig, g in enumerate(cfg.shears):
            t0 = time.perf_counter()
            clean, noisy, m, shape = shear_run(gal, g, psfs[pname], res.stars[pname], cfg,
                                               (ip, ig), progress)
            groups = samples(noisy.snr, noisy.ok, cfg)
            base = {"psf": pname, "g1_true": g[0], "g2_true": g[1]}
            rng = _rng(cfg, 3, ip, ig)
            # noise-free: every galaxy, and the galaxies of each noisy sub-sample
            free = {"all": np.flatnonzero(clean.ok), "ok-noisy": groups["all"]}
            free.update({k: v for k, v in groups.items() if k != "all"})
            rows_clean = means_rows(clean, np.flatnonzero(clean.ok), free, cfg, rng,
                                    dict(base, noise="none"))
            rows_noisy = means_rows(noisy, groups["all"], groups, cfg, rng,
                                    dict(base, noise="sky"))
            res.main += rows_clean + rows_noisy
            pred = centroid_noise(shape, gal.flux, noisy.rg, cfg.sigma_sky)
            res.centroid += centroid_rows(m.dnoisy, pred, noisy.snr, base)
            with np.errstate(invalid="ignore"):
                res.counts.append(dict(
                    base, n=len(gal), nonfinite_clean=int((~clean.ok).sum()),
                    nonfinite_noisy=int((~noisy.ok).sum()),
                    pg_nonpos_clean=int((~(clean.pg_s > 0)).sum()),
                    pg_nonpos_noisy=int((~(noisy.pg_s > 0)).sum()),
                    snr_le0=int((~(noisy.snr > 0)).sum()),
                    snr_low=int((~(noisy.snr > cfg.snr_cut)).sum()),
                    wander=int(((m.noisy["flags"] & F.WANDER) != 0).sum())))
            dt = time.perf_counter() - t0
            res.timing[f"{pname} g=({g[0]:g},{g[1]:g})"] = dt
            r = {(x["noise"], x["estimator"]): x for x in rows_clean + rows_noisy
                 if x["sample"] == "all"}
            log(f"{pname} g = ({g[0]:g}, {g[1]:g}): tensor/scalar noise-free "
                f"({r['none', 'tensor']['g1']:.4f}, {r['none', 'tensor']['g2']:.4f}) / "
                f"({r['none', 'scalar']['g1']:.4f}, {r['none', 'scalar']['g2']:.4f}), noisy "
                f"({r['sky', 'tensor']['g1']:.4f}, {r['sky', 'tensor']['g2']:.4f}) / "
                f"({r['sky', 'scalar']['g1']:.4f}, {r['sky', 'scalar']['g2']:.4f}); {dt:.1f} s")

    t0 = time.perf_counter()
    res.weightbest = weightbest(gal.round(), res.stars["iso"], psfs["iso"], cfg, progress)
    res.timing["weightbest"] = time.perf_counter() - t0
    log(f"fig. 4: round objects, g = {cfg.round_shear}: "
        f"{time.perf_counter() - t0:.1f} s")
    t0 = time.perf_counter()
    res.rganiso = rganiso(cfg, progress=progress)
    res.timing["rganiso"] = time.perf_counter() - t0
    log(f"fig. 8: round objects, g = {cfg.aniso_shear}: {time.perf_counter() - t0:.1f} s")
    res.timing["total"] = time.perf_counter() - t_start
    return res


def _bins(rg, nbins):
    """Edges of nbins rg bins with equal numbers of galaxies."""
    edges = np.quantile(rg, np.linspace(0.0, 1.0, nbins + 1))
    edges[-1] = np.nextafter(edges[-1], np.inf)
    return edges


def weightbest(gal, stars, psf, cfg, progress=None):
    """Rows behind the paper's fig. 4 (weightbestfig.csv): g vs rg for each weight space pi_U.

    Intrinsically round galaxies sheared by ``cfg.round_shear`` under the
    isotropic PSF: noise-free (weights in rg-S/N), and noisy with weights in
    every space of :data:`WEIGHT_SPACES` for the samples "all" and
    S/N > snr_cut; ``cfg.rgbins`` rg bins with equal numbers of the noisy
    galaxies, plus a row with ``bin = -1`` over all rg.
    """
    g = cfg.round_shear
    clean, noisy, _, _ = shear_run(gal, g, psf, stars, cfg, (9, 0), progress)
    rng = _rng(cfg, 5)
    edges = _bins(noisy.rg[noisy.ok], cfg.rgbins)
    cut = sample_name(">", cfg.snr_cut)
    cases = [("none", clean, "rg-snr", "all")]
    cases += [("sky", noisy, space, s) for space in WEIGHT_SPACES for s in ("all", cut)]
    rows = []
    for noise, est, space, sname in cases:
        base = np.flatnonzero(est.ok)
        w, w_s = galaxy_weights(est, base, space, cfg.knn)
        with np.errstate(invalid="ignore"):
            in_s = np.ones(len(base), bool) if sname == "all" else \
                noisy.snr[base] > cfg.snr_cut
        b = np.digitize(est.rg[base], edges) - 1
        for k in [-1] + list(range(cfg.rgbins)):
            sel = in_s & (b == k) if k >= 0 else in_s
            lo, hi = (edges[k], edges[k + 1]) if k >= 0 else (edges[0], edges[-1])
            for estimator, gg, ww in (("tensor", est.g, w), ("scalar", est.g_s, w_s)):
                mean, err = field_mean(gg[base][sel], ww[sel], cfg.nboot, rng)
                rows.append({"noise": noise, "space": space, "sample": sname,
                             "estimator": estimator, "bin": k, "rg_lo": lo, "rg_hi": hi,
                             "n": int(sel.sum()),
                             "rg_mean": float(est.rg[base][sel].mean()) if sel.any() else np.nan,
                             "g1_true": g[0], "g2_true": g[1], "g1": mean[0], "g1_err": err[0],
                             "g2": mean[1], "g2_err": err[1]})
    return rows


def rganiso(cfg, sizes=None, samplings=(1, 4), progress=None):
    """Rows behind the paper's fig. 8 (rganisofig.csv): noise-free round objects, g = aniso_shear.

    For each intrinsic size a (arcsec; default 30 sizes 0.02"-1.5"), the
    isotropic and the anisotropic PSF and each sampling (1: the 0.2"
    pixels; 4: pixels 4 times finer with every length scaled, which
    approaches the continuous integrals of the paper's analytic
    calculation), the mean over 4 x 4 sub-pixel positions of the
    unweighted tensor and scalar estimates; rg in 0.2" pixels.
    """
    sizes = np.geomspace(0.02, 1.5, 30) if sizes is None else np.asarray(sizes, float)
    ox, oy = star_offsets(4)
    k = len(ox)
    rows = []
    for f in samplings:
        c = GaussConfig(**{**asdict(cfg), "psf_a": cfg.psf_a * f,
                           "pixscale": cfg.pixscale / f, "n": 1})
        a = np.repeat(sizes / c.pixscale, k)
        gal = Galaxies(a, a.copy(), np.zeros_like(a), np.full(len(a), 1e4), np.zeros_like(a),
                       np.tile(ox, len(sizes)), np.tile(oy, len(sizes)))
        for pname in PSFS:
            psf = psf_shape(c, pname == "aniso")
            shape = observed_shape(gal, cfg.aniso_shear, psf)
            rg = weight_scale(*shape, factor=c.rg_factor)
            stars = star_model(psf, rg.min(), rg.max(), c)
            m = measure_gaussians(shape, gal.flux, gal.dx, gal.dy, rg, c, progress=progress)
            est = estimate(m.clean, stars, gal.mag, c.star_correction)
            gt = est.g.reshape(len(sizes), k, 2).mean(axis=1)
            gs = est.g_s.reshape(len(sizes), k, 2).mean(axis=1)
            rgm = rg.reshape(len(sizes), k).mean(axis=1) / f
            for i, s in enumerate(sizes):
                rows.append({"psf": pname, "sampling": f, "a": s, "rg": rgm[i],
                             "g1_true": cfg.aniso_shear[0], "g2_true": cfg.aniso_shear[1],
                             "g1_tensor": gt[i, 0], "g2_tensor": gt[i, 1],
                             "g1_scalar": gs[i, 0], "g2_scalar": gs[i, 1]})
    return rows
