"""The raw KSB anisotropy of a simulated PSF (Erben et al. 2001, table 2).

"The values quoted are the raw ellipticity measurements from KSB where the
r_g from the stars was used as filter scale."  :func:`star_anisotropy`
simulates a few noise-free stars with a configuration's PSF (aureole
included), measures them with :func:`ksb.measure.measure` at their r_g and
returns the mean (chi_1, chi_2).

r_g is what ksb-findpeaks gives a star: the radius ``rf`` of the Mexican
hat (a Gaussian of sigma rf minus one of sigma 2 rf, unit integrals) at
which the significance ``nu = peak / sigma_d`` (sigma_d proportional to
1/rf) is largest, times 1.2032, the factor that turns ``rf*`` of a circular
Gaussian ``exp(-r^2/a^2)`` into the paper's r_g = 1.107 a (sect. 4).  It is
computed here on each star's stamp by FFT, maximised continuously over
``rf``; the simpler ``rg = 1.566 sigma`` of the star's Gaussian-equivalent
sigma (adaptive moments) is the other choice (``method='sigma'``).
"""

from dataclasses import replace

import numpy as np
import scipy.fft as sfft
from scipy.optimize import minimize_scalar

from .. import scalespace as ss
from ..measure import MeasureConfig, measure
from ..sim.skymaker import simulate


def scale_space_rg(stamp, x0, y0):
    """rg of the object at (x0, y0) (0-based) of ``stamp`` from the Mexican hat."""
    ny, nx = stamp.shape
    spec = sfft.rfft2(stamp)
    ky = 2 * np.pi * sfft.fftfreq(ny)[:, None]
    kx = 2 * np.pi * sfft.rfftfreq(nx)[None, :]
    k2 = kx * kx + ky * ky
    phase = np.exp(1j * (kx * x0 + ky * y0))
    weight = np.full(kx.shape[1], 2.0)
    weight[0] = 1.0
    if nx % 2 == 0:
        weight[-1] = 1.0

    def minus_nu(lnrf):
        rf = np.exp(lnrf)
        t = ss.transfer(k2, rf)
        peak = (weight * (spec * t * phase).real).sum() / (nx * ny)
        return -peak * rf  # sigma_d is proportional to 1 / rf

    res = minimize_scalar(minus_nu, bounds=(np.log(0.3), np.log(min(nx, ny) / 8)),
                          method="bounded", options={"xatol": 1e-5})
    return ss.rg_per_rf() * float(np.exp(res.x))


def _sigma_rg(stamp, x0, y0):
    """1.566 x the Gaussian-equivalent sigma (adaptive second moments)."""
    ny, nx = stamp.shape
    yy, xx = np.mgrid[:ny, :nx]
    s2 = 2.0
    # adaptive moments with a circular Gaussian weight of variance s2: for a
    # Gaussian of variance v, <r^2>_w = 2 v s2 / (v + s2), which equals s2 at
    # s2 = v, a fixed point the iteration s2 <- <r^2>_w approaches
    for _ in range(200):
        w = np.exp(-((xx - x0) ** 2 + (yy - y0) ** 2) / (2 * s2))
        new = (stamp * w * ((xx - x0) ** 2 + (yy - y0) ** 2)).sum() / (stamp * w).sum()
        if abs(new - s2) < 1e-10:
            break
        s2 = new
    return 1.566 * np.sqrt(s2)


def star_anisotropy(cfg, method="scalespace", nside=3, seed=0):
    """Mean raw KSB (chi_1, chi_2) of noise-free stars with ``cfg``'s PSF.

    Parameters
    ----------
    cfg : ksb.sim.skymaker.SkyConfig
        Image and PSF; noise, sky, saturation and the star field are
        switched off, the aureole kept.
    method : str
        ``"scalespace"`` (ksb-findpeaks' rg) or ``"sigma"`` (1.566 sigma).
    nside : int
        Stars per side of the grid (random sub-pixel offsets).
    seed : int

    Returns
    -------
    dict with ``e1``, ``e2`` (means), ``rg`` (mean), and the per-star
    ``e1s``, ``e2s``, ``rgs``.
    """
    step = 64
    size = step * (nside + 1)
    cfg = replace(cfg, nx=size, ny=size, noise="none", add_sky=False, saturate=0.0,
                  star_density=0.0)
    rng = np.random.default_rng(seed)
    g = (np.arange(nside) + 1.0) * step + 0.5
    xs, ys = (v.ravel() + rng.uniform(-0.5, 0.5, nside * nside) for v in np.meshgrid(g, g))
    table = np.zeros(len(xs), dtype=[("x", "f8"), ("y", "f8"), ("mag", "f8"), ("code", "i4")])
    table["x"], table["y"], table["mag"], table["code"] = xs, ys, 20.0, 100
    img = simulate(table, cfg, seed=seed).image.astype(float)
    rgs = []
    h = step // 2
    for x, y in zip(xs, ys):
        ix, iy = round(x - 1), round(y - 1)
        stamp = img[iy - h:iy + h + 1, ix - h:ix + h + 1]
        x0, y0 = x - 1 - (ix - h), y - 1 - (iy - h)
        rgs.append(scale_space_rg(stamp, x0, y0) if method == "scalespace"
                   else _sigma_rg(stamp, x0, y0))
    rgs = np.array(rgs)
    res = measure(img, xs, ys, rgs, MeasureConfig(sky=0.0, centroid="iterate"))
    return {"e1": float(res["e1"].mean()), "e2": float(res["e2"].mean()),
            "rg": float(rgs.mean()), "e1s": res["e1"], "e2s": res["e2"], "rgs": rgs,
            "flags": res["flags"]}
