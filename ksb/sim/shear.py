"""The exact action of a constant reduced shear on an elliptical profile.

An elliptical profile I(x) = f(x^T Q^-1 x) has iso-photes that are ellipses
with the *shape matrix*

    Q = R(pa) diag(a^2, b^2) R(pa)^T,   b = q a,

(a, b the semi-axes, q = b/a, pa the angle of the major axis,
counter-clockwise from +x; Q is proportional to the second-moment tensor of
any such profile).  Lensing by a constant reduced shear g = g1 + i g2 maps
a source point x_s to the image point x = S x_s with (GalSim's
``shear(g1=, g2=)``, area preserving, no magnification)

    S = (1 - |g|^2)^(-1/2) [[1 + g1, g2], [g2, 1 - g1]],

so the image is f(x^T Q'^-1 x) with Q' = S Q S^T: again an ellipse, whose
semi-axes and angle follow from the eigen-decomposition of Q'.  The radial
profile f is untouched, so an exponential disk of scale length h along its
major axis becomes one of scale length a' along the new major axis, and a
de Vaucouleurs bulge of effective radius r_e likewise.  Bulge and disk are
sheared separately (Erben et al. 2001, sect. 3: "disks and bulges are
sheared separately"), each with its own q and pa.

Sign convention (GalSim's, the chain's): g1 > 0 stretches along x, g2 > 0
along the diagonal x = y.  In complex ellipticity eps = (a - b)/(a + b)
exp(2 i pa), the map is eps' = (eps + g) / (1 + g* eps) (Seitz & Schneider
1997), which the tests use as an independent check.

Stuff's own LENS_GAMMA uses S = 1 - kappa - gamma (the inverse mapping, so
the opposite sign) and drops cross terms in its bulge formula when
gamma_2 != 0; this module does not follow it.
"""

import numpy as np

from ksb.errors import KsbValueError


def shape_matrix(a, q, pa):
    """Q = R diag(a^2, (q a)^2) R^T as arrays (Q11, Q12, Q22).

    Parameters
    ----------
    a : array
        Semi-major axis (any unit).
    q : array
        Axis ratio b/a in (0, 1].
    pa : array
        Position angle of the major axis [deg], CCW from +x.
    """
    a, q, pa = (np.asarray(v, dtype=float) for v in (a, q, pa))
    c, s = np.cos(np.radians(pa)), np.sin(np.radians(pa))
    a2, b2 = a * a, (q * a) ** 2
    return a2 * c * c + b2 * s * s, (a2 - b2) * c * s, a2 * s * s + b2 * c * c


def ellipse_from_matrix(q11, q12, q22):
    """Semi-major axis, axis ratio and position angle of a shape matrix.

    Returns
    -------
    a : array
        sqrt of the larger eigenvalue.
    q : array
        sqrt(smaller / larger eigenvalue), in (0, 1].
    pa : array
        Angle of the major axis [deg] in [-90, 90), CCW from +x.
    """
    tr = q11 + q22
    d = np.sqrt(0.25 * (q11 - q22) ** 2 + q12 * q12)
    lam1 = 0.5 * tr + d
    lam2 = np.clip(0.5 * tr - d, 0.0, None)
    pa = 0.5 * np.degrees(np.arctan2(2.0 * q12, q11 - q22))
    pa = (pa + 90.0) % 180.0 - 90.0
    with np.errstate(invalid="ignore", divide="ignore"):
        q = np.where(lam1 > 0, np.sqrt(lam2 / lam1), 1.0)
    return np.sqrt(lam1), q, pa


def shear_matrix(g1, g2):
    """GalSim's area-preserving shear matrix S for reduced shear (g1, g2)."""
    g1, g2 = float(g1), float(g2)
    gsq = g1 * g1 + g2 * g2
    if gsq >= 1.0:
        raise KsbValueError(f"|g| = {np.sqrt(gsq):.3g} must be below 1", "g1, g2")
    f = 1.0 / np.sqrt(1.0 - gsq)
    return f * np.array([[1.0 + g1, g2], [g2, 1.0 - g1]])


def sheared_matrix(q11, q12, q22, g1, g2):
    """Q' = S Q S^T of a symmetric shape matrix (arrays Q11, Q12, Q22)."""
    s = shear_matrix(g1, g2)
    t11 = s[0, 0] * q11 + s[0, 1] * q12
    t12 = s[0, 0] * q12 + s[0, 1] * q22
    t21 = s[1, 0] * q11 + s[1, 1] * q12
    t22 = s[1, 0] * q12 + s[1, 1] * q22
    return (t11 * s[0, 0] + t12 * s[0, 1], t11 * s[1, 0] + t12 * s[1, 1],
            t21 * s[1, 0] + t22 * s[1, 1])


def shear_ellipse(a, q, pa, g1, g2):
    """Shear ellipses (a, q, pa) exactly by the reduced shear (g1, g2).

    Parameters
    ----------
    a : array
        Semi-major axis (r_e of a bulge, scale length h of a disk).
    q : array
        Axis ratio b/a.
    pa : array
        Position angle [deg], CCW from +x.
    g1, g2 : float
        Reduced shear, GalSim's sign convention (g1 > 0 stretches along x).

    Returns
    -------
    a, q, pa : arrays
        The sheared ellipse; pa in [-90, 90).  The area pi a^2 q is kept.
    """
    return ellipse_from_matrix(*sheared_matrix(*shape_matrix(a, q, pa), g1, g2))


def ellipticity(q, pa):
    """Complex ellipticity eps = (1 - q)/(1 + q) exp(2 i pa) (|eps| = (a-b)/(a+b))."""
    q, pa = np.asarray(q, float), np.asarray(pa, float)
    return (1.0 - q) / (1.0 + q) * np.exp(2j * np.radians(pa))
