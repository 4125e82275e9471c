"""Analytic test objects: mixtures of concentric elliptical Gaussians.

A sum of Gaussians is not a Gaussian, yet its shear, its convolution with a
Gaussian kernel and its weighted moments under a Gaussian weight are all
closed-form.  That makes it an exact oracle for the KSB sums on profiles
whose fourth moments are not tied to the second ones.
"""

import numpy as np


def covariance(sigma_major, sigma_minor, theta):
    """Covariance matrix of an elliptical Gaussian, major axis at theta (rad)."""
    c, s = np.cos(theta), np.sin(theta)
    rot = np.array([[c, -s], [s, c]])
    return rot @ np.diag([sigma_major**2, sigma_minor**2]) @ rot.T


def shear_matrix(g1, g2):
    """Distortion x_obs = S x_src for reduced shear g (first order exact in g).

    Positive g1 stretches along x.  S is normalised to unit determinant so
    that a shear changes no area.
    """
    s = np.array([[1.0 + g1, g2], [g2, 1.0 - g1]])
    return s / np.sqrt(abs(np.linalg.det(s)))


class Mixture:
    """sum_k flux_k N(x; centre, C_k), evaluated at pixel centres.

    Parameters
    ----------
    fluxes : sequence of float
    covs : sequence of (2, 2) arrays
    centre : (2,) float
        (x, y) in 0-based pixel coordinates of the stamp.
    """

    def __init__(self, fluxes, covs, centre):
        self.fluxes = [float(f) for f in fluxes]
        self.covs = [np.asarray(c, dtype=float) for c in covs]
        self.centre = np.asarray(centre, dtype=float)

    def sheared(self, g1, g2):
        s = shear_matrix(g1, g2)
        return Mixture(self.fluxes, [s @ c @ s.T for c in self.covs], self.centre)

    def smeared(self, kernel_cov):
        """Convolved with a Gaussian kernel of covariance kernel_cov (which may be
        any symmetric matrix keeping every C_k + K positive definite: the first-order
        response to K is what P^sm describes)."""
        k = np.asarray(kernel_cov, dtype=float)
        return Mixture(self.fluxes, [c + k for c in self.covs], self.centre)

    def scaled(self, factor):
        return Mixture([f * factor for f in self.fluxes], self.covs, self.centre)

    def image(self, shape):
        ny, nx = shape
        yy, xx = np.mgrid[0:ny, 0:nx].astype(float)
        d = np.stack([xx - self.centre[0], yy - self.centre[1]], axis=-1)
        out = np.zeros(shape)
        for f, c in zip(self.fluxes, self.covs):
            inv = np.linalg.inv(c)
            q = np.einsum("...i,ij,...j->...", d, inv, d)
            out += f / (2 * np.pi * np.sqrt(np.linalg.det(c))) * np.exp(-0.5 * q)
        return out

    # --- closed-form weighted moments about the mixture's centre ---------------
    def weighted(self, rg):
        """Closed-form KSB quantities with weight exp(-r^2/2 rg^2), infinite box.

        Returns dict: m00, q (2x2), e (2,), psh (2x2), psm (2x2).
        """
        s2 = rg * rg
        m00 = 0.0
        mom2 = np.zeros((2, 2))
        mom4 = np.zeros((2, 2, 2, 2))
        for f, c in zip(self.fluxes, self.covs):
            ce = np.linalg.inv(np.linalg.inv(c) + np.eye(2) / s2)
            # amplitude of I W at its peak times the integral of the product Gaussian
            norm = f / (2 * np.pi * np.sqrt(np.linalg.det(c))) * 2 * np.pi * np.sqrt(
                np.linalg.det(ce))
            m00 += norm
            mom2 += norm * ce
            # Isserlis: E[x_i x_j x_k x_l] = C_ij C_kl + C_ik C_jl + C_il C_jk
            mom4 += norm * (np.einsum("ij,kl->ijkl", ce, ce) + np.einsum("ik,jl->ijkl", ce, ce)
                            + np.einsum("il,jk->ijkl", ce, ce))
        return _ksb_from_exact(m00, mom2, mom4, s2)


def _ksb_from_exact(m00, q, mom4, s2):
    """KSB formulas written directly with tensors (independent of ksb.moments)."""
    # spin-2 projectors: x2_1 = x x - y y, x2_2 = 2 x y  as symmetric matrices
    p = [np.array([[1.0, 0.0], [0.0, -1.0]]), np.array([[0.0, 1.0], [1.0, 0.0]])]
    r2 = np.eye(2)
    trq = np.trace(q)
    e = np.array([np.sum(p[0] * q), np.sum(p[1] * q)]) / trq

    def m4(a, b):  # sum I W A_ij x_i x_j B_kl x_k x_l
        return np.einsum("ij,kl,ijkl->", a, b, mom4)

    xsh = np.zeros((2, 2))
    xsm = np.zeros((2, 2))
    esh = np.zeros(2)
    esm = np.zeros(2)
    for a in range(2):
        # W' = -W / (2 s2), W'' = W / (4 s2^2)
        esh[a] = (2 * np.sum(p[a] * q) - m4(r2, p[a]) / s2) / trq
        esm[a] = (-2 * np.sum(p[a] * q) / s2 + m4(r2, p[a]) / (2 * s2**2)) / trq
        for b in range(2):
            d = 1.0 if a == b else 0.0
            xsh[a, b] = 2 * trq * d - m4(p[a], p[b]) / s2
            xsm[a, b] = (2 * m00 - 2 * trq / s2) * d + m4(p[a], p[b]) / (2 * s2**2)
    psh = xsh / trq - np.outer(e, esh)
    psm = 0.5 * (xsm / trq - np.outer(e, esm))
    return {"m00": m00, "q": q, "e": e, "psh": psh, "psm": psm}
