"""Test fields rendered with GalSim (an independent renderer), known positions.

Used by tests/test_findpeaks*.py and :mod:`ksb.bench.findpeaks`.  Units are
pixels and ADU; magnitudes are MAGZP - 2.5 log10(flux).
"""

import galsim
import numpy as np

from ..errors import ConfigError

MAGZP = 30.0
#: FWHM of 0.7" at 0.206"/px, the paper's simulations
FWHM = 0.7 / 0.206

TRUTH_DTYPE = [("x", "f8"), ("y", "f8"), ("mag", "f8"), ("flux", "f8"), ("hlr", "f8"),
               ("is_star", "?")]


def psf(kind="moffat", fwhm=FWHM):
    if kind == "moffat":
        return galsim.Moffat(beta=3.0, fwhm=fwhm)
    if kind == "kolmogorov":
        return galsim.Kolmogorov(fwhm=fwhm)
    if kind == "gaussian":
        return galsim.Gaussian(fwhm=fwhm)
    raise ConfigError(f"unknown PSF kind {kind!r} (moffat, kolmogorov, gaussian)")


def draw(image, obj, x, y, method="auto"):
    """Add ``obj`` centred at 0-based (x, y) to the numpy ``image``."""
    size = int(min(max(obj.getGoodImageSize(1.0), 16), 256))
    ix, iy = int(np.floor(x)), int(np.floor(y))
    stamp = galsim.ImageF(galsim.BoundsI(ix - size // 2, ix + size // 2,
                                         iy - size // 2, iy + size // 2), scale=1.0)
    # GalSim's pixel (i, j) has its centre at integer i, j: same as 0-based
    obj.drawImage(stamp, center=galsim.PositionD(x, y), method=method)
    ny, nx = image.shape
    b = stamp.bounds & galsim.BoundsI(0, nx - 1, 0, ny - 1)
    if not b.isDefined():
        return
    image[b.ymin:b.ymax + 1, b.xmin:b.xmax + 1] += stamp[b].array


def random_field(n=512, n_gal=300, n_star=40, seed=0, sky=170.0, sigma=13.0,
                 mag_range=(20.0, 27.5), star_mag_range=(17.0, 26.0)):
    """A field of exponential-disc (+ bulge) galaxies and stars, with sky and noise.

    Magnitudes follow dN/dm ~ 10^(0.3 m) (galaxies) and are uniform for
    stars; galaxy half-light radius shrinks with magnitude as in deep
    fields (~0.5" at m = 21 to ~0.25" at 27, 0.206"/px), log-normal scatter.

    Returns
    -------
    image : ndarray (n, n) float64
    truth : structured ndarray (x, y 1-based, mag, flux, hlr, is_star)
    """
    rng = np.random.default_rng(seed)
    p = psf("moffat", FWHM)
    img = np.zeros((n, n))
    ntot = n_gal + n_star
    truth = np.zeros(ntot, dtype=TRUTH_DTYPE)
    lo, hi = mag_range
    u = rng.uniform(size=n_gal)
    a = 0.3 * np.log(10)
    mags = np.log(np.exp(a * lo) + u * (np.exp(a * hi) - np.exp(a * lo))) / a
    smags = rng.uniform(*star_mag_range, size=n_star)
    x = rng.uniform(0, n - 1, ntot)
    y = rng.uniform(0, n - 1, ntot)
    for k in range(ntot):
        if k < n_gal:
            m = mags[k]
            hlr = (0.5 - 0.25 * (m - 21) / 6) / 0.206 * np.exp(rng.normal(0, 0.3))
            hlr = float(np.clip(hlr, 0.6, 12.0))
            flux = 10 ** (-0.4 * (m - MAGZP))
            e = min(rng.rayleigh(0.25), 0.7)
            beta = rng.uniform(0, np.pi)
            gal = galsim.Exponential(half_light_radius=hlr, flux=flux).shear(
                e=e, beta=beta * galsim.radians)
            obj = galsim.Convolve(gal, p)
            truth[k] = (x[k] + 1, y[k] + 1, m, flux, hlr, False)
        else:
            m = smags[k - n_gal]
            flux = 10 ** (-0.4 * (m - MAGZP))
            obj = p.withFlux(flux)
            truth[k] = (x[k] + 1, y[k] + 1, m, flux, 0.0, True)
        draw(img, obj, x[k], y[k])
    img += sky + rng.normal(0.0, sigma, img.shape)
    return img, truth


def gaussian_grid(n, sigma_px, flux, spacing, seed=0, sky=0.0, noise=0.0, method="no_pixel"):
    """Isolated circular Gaussians on a grid, random sub-pixel offsets."""
    rng = np.random.default_rng(seed)
    img = np.zeros((n, n))
    centres = np.arange(spacing, n - spacing + 1, spacing, dtype=float)
    pos = []
    for yc in centres:
        for xc in centres:
            x0, y0 = xc + rng.uniform(-0.5, 0.5), yc + rng.uniform(-0.5, 0.5)
            g = galsim.Gaussian(sigma=sigma_px, flux=flux)
            draw(img, g, x0, y0, method=method)
            pos.append((x0 + 1, y0 + 1))
    img += sky
    if noise:
        img += rng.normal(0.0, noise, img.shape)
    return img, np.array(pos)


def match(px, py, tx, ty, radius):
    """Nearest truth index for each detection within radius (-1: none), and
    for each truth object whether some detection lies within radius."""
    from scipy.spatial import cKDTree

    if len(px) == 0:
        return np.zeros(0, int), np.zeros(len(tx), bool)
    d, i = cKDTree(np.column_stack([tx, ty])).query(np.column_stack([px, py]),
                                                     distance_upper_bound=radius)
    det_to_truth = np.where(np.isfinite(d), i, -1)
    found = np.zeros(len(tx), bool)
    found[det_to_truth[det_to_truth >= 0]] = True
    return det_to_truth, found
