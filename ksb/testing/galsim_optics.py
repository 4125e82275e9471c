"""GalSim's model of ksb.sim's telescope PSF: the independent oracle of the optics.

GalSim's OpticalPSF of the same pupil (3.5 m, central obstruction 1 m, four
struts) and aberrations (our d80 terms rewritten as Noll Zernike waves),
convolved with its Kolmogorov and, for the tracking errors, a Box or a thin
Gaussian.  Used by tests/test_skymaker_optics.py and :mod:`ksb.bench.skymaker`.
"""

import galsim
import numpy as np

from ..sim.optics import ARCSEC, D80_CONSTANT

#: wavelength of the optics tests, m
LAM = 0.8e-6


def noll_waves(d80, m1=3.5, lam=LAM):
    """Noll-indexed circular Zernike coefficients (waves) of our d80 terms.

    ``phi / 2 pi = (m1 / 2 lam) c_t d80_t poly_t`` and each polynomial is
    rewritten on Noll's Z_j (Z4 = sqrt3 (2 rho^2 - 1), Z8 = sqrt8 (3 rho^3 -
    2 rho) cos t, Z11 = sqrt5 (6 rho^4 - 6 rho^2 + 1), ...).  Tilts (Z2, Z3)
    only move the PSF; they are kept so the wavefront is the same.
    """
    a = np.zeros(16)
    s3, s5, s6, s8, s10 = np.sqrt([3, 5, 6, 8, 10])
    for t, v in d80.items():
        w = m1 / (2 * lam) * D80_CONSTANT[t] * v * ARCSEC
        if t == "defocus":
            a[4] += w / (2 * s3)
        elif t == "spherical":        # rho^4 = Z11/(6 sqrt5) + rho^2 + const
            a[11] += w / (6 * s5)
            a[4] += w / (2 * s3)
        elif t == "coma_x":           # rho^3 cos = Z8/(3 sqrt8) + (2/3) rho cos
            a[8] += w / (3 * s8)
            a[2] += w / 3
        elif t == "coma_y":
            a[7] += w / (3 * s8)
            a[3] += w / 3
        elif t == "ast_0":
            a[6] += w / s6
        elif t == "ast_45":
            a[5] += w / s6
        elif t == "tri_0":
            a[10] += w / s8
        elif t == "tri_30":
            a[9] += w / s8
        elif t == "quad_0":
            a[14] += w / s10
        elif t == "quad_22":
            a[15] += w / s10
    return a


def galsim_psf(d80, seeing=0.7, drift=0.0, drift_angle=0.0, jitter=0.0,
               jitter_axis="isotropic"):
    """GalSim's PSF of the default pupil (:class:`ksb.sim.optics.Pupil`) with the
    d80 aberrations ``d80`` (arcsec, by term), Kolmogorov seeing (FWHM, arcsec),
    a tracking drift (a thin box of length ``drift`` along ``drift_angle``) and
    a jitter (a Gaussian, isotropic or along the drift)."""
    a = noll_waves(d80)
    opt = galsim.OpticalPSF(lam=LAM * 1e9, diam=3.5, obscuration=1 / 3.5, nstruts=4,
                            strut_thick=0.02 / 3.5, strut_angle=30 * galsim.degrees,
                            aberrations=a.tolist() if a.any() else None,
                            oversampling=2, pad_factor=2)
    parts = [opt, galsim.Kolmogorov(fwhm=seeing)]
    th = np.radians(drift_angle)
    rot = np.array([[np.cos(th), -np.sin(th)], [np.sin(th), np.cos(th)]])
    if drift:
        parts.append(galsim.Box(drift, 1e-4).transform(*rot.ravel()))
    if jitter and jitter_axis == "isotropic":
        parts.append(galsim.Gaussian(sigma=jitter))
    elif jitter:
        thin = galsim.Gaussian(sigma=jitter).transform(*(rot @ np.diag([1e-3, 1.0])).ravel())
        parts.append(thin.withFlux(1.0))
    return galsim.Convolve(parts)
