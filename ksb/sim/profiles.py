"""Galaxy profiles in Fourier space: truncated Sersic (de Vaucouleurs, exponential), Gaussian.

Erben et al. (2001), sect. 3 and appendix: a galaxy is a de Vaucouleurs
(``exp -r^(1/4)``) bulge plus an exponential disk, each with its own axis
ratio and position angle; "appropriate thresholding is applied to the wings
of the composite galaxy profile to remove any 'boxy' limit".

A component is ``I(x) = F f(r_e) / N`` with the elliptical radius
``r_e^2 = (x'/a)^2 + (y'/b)^2`` (``a`` the semi-major scale along the
position angle, ``b = q a``), the radial law

    f(r) = exp(-beta r^(1/n))  for r <= c,   0 beyond,

and ``N`` the integral of ``f`` truncated at ``r = c``, so the component
holds exactly the flux ``F`` whatever the truncation.  The de Vaucouleurs
bulge (n = 4) and Sersic bulges have ``a`` = the effective (half-light)
radius of the untruncated law and ``beta = b_n`` (``gamma(2n, b_n) =
Gamma(2n) / 2``; 7.66925 for n = 4); the disk has n = 1, ``beta = 1`` and
``a`` = the exponential scale length.

Its Fourier transform is ``F * T(|A^T k|)``, where ``A = R(pa) diag(a, b)``
and ``T`` is the normalised Hankel transform of the truncated radial law,

    T_c(kappa) = 2 pi / N * int_0^c f(r) J0(kappa r) r dr,   T_c(0) = 1.

``T_c`` is tabulated for a geometric ladder of truncation radii ``c``
(5 % steps) and a fine ``kappa`` grid; one matrix of ``J0`` values serves
every ``c`` at once, because the integral up to the m-th rung is the
cumulative sum of Gauss-Legendre panels ending on the rungs.  The variable
``u = r^(1/n)`` removes the cusp of the Sersic law at the centre.
Objects then interpolate their table linearly: no rasterisation, so the
flux is exact, the centre is sampled as finely as the pixel needs and the
truncation is an isophote, not a box.

Gaussian components (the paper's sect. 4) are ``f(r) = exp(-r^2)`` with no
truncation; ``T(kappa) = exp(-kappa^2 / 4)``.
"""

import numpy as np
from scipy.special import gamma, gammaincinv, j0

#: geometric step of the truncation-radius ladder
C_STEP = 1.05
#: kappa grid: kappa_j = (dk / KAPPA_LOG) sinh(KAPPA_LOG j), steps of dk near
#: 0 growing smoothly to 1 + KAPPA_LOG ratios (smooth, so the cubic
#: interpolation in j sees no kink)
KAPPA_LOG = 0.01


def sersic_b(n):
    """``b_n`` such that the Sersic law ``exp(-b_n r^(1/n))`` has half its light
    within r = 1 (exact, from the inverse incomplete gamma function)."""
    return float(gammaincinv(2.0 * n, 0.5))


class TruncatedProfileFT:
    """Normalised Fourier transforms ``T_c(kappa)`` of ``exp(-beta r^(1/n))``, r <= c.

    Parameters
    ----------
    n : float
        Sersic index (1 = exponential, 4 = de Vaucouleurs).
    beta : float
        Coefficient of the law (``sersic_b(n)`` for r in effective radii, 1
        for the exponential in scale lengths).
    c_min, c_max : float
        Range of truncation radii (in units of the scale); the ladder is
        ``c_min * C_STEP**m``.
    kappa_max : float
        Largest ``kappa = |A^T k|`` (radians per scale) to tabulate.

    Notes
    -----
    Accuracy: the kappa step is ``dk = min(0.02, 0.5 / c_max)`` (about 1/12
    of the ringing period of the sharpest truncation) below ``100 dk``,
    then grows smoothly to 1 % per step, where T decays smoothly; each
    Gauss-Legendre panel has 3 nodes per half-period of
    ``J0(kappa_max r)``.  ``tests/test_skymaker_profiles.py`` checks the
    tables against closed forms (exponential, Gaussian) and quadrature.
    """

    def __init__(self, n, beta, c_min, c_max, kappa_max):
        self.n = float(n)
        self.beta = float(beta)
        m = max(int(np.ceil(np.log(c_max / c_min) / np.log(C_STEP))), 0)
        self.c = c_min * C_STEP ** np.arange(m + 1)
        self.c_min = float(self.c[0])
        self.kappa_max = float(kappa_max)
        self.dk = min(0.02, 0.5 / self.c[-1])
        self.k_scale = self.dk / KAPPA_LOG
        nk = int(np.ceil(np.arcsinh(kappa_max / self.k_scale) / KAPPA_LOG)) + 1
        # two guard nodes above, and T(-dk) = T(dk) below, for the cubic stencil
        kap = self.k_scale * np.sinh(KAPPA_LOG * np.arange(nk + 2))
        self.kappa = kap
        table = self._build(kap)
        self.table = np.concatenate([table[:, 1:2], table], axis=1)

    def _nodes(self):
        """Gauss-Legendre nodes (in r) and weights of f(r) r dr, and panel ends."""
        n = self.n
        ends = np.concatenate([self.c_min * np.linspace(0, 1, 9)[1:] ** 1.0, self.c[1:]])
        # the core [0, c_min] in 8 panels, then one panel per rung
        lo = np.concatenate([[0.0], ends[:-1]])
        rs, ws, last = [], [], []
        for a, b in zip(lo, ends):
            ua, ub = a ** (1 / n), b ** (1 / n)
            npts = int(np.ceil(3 * self.kappa_max * (b - a) / np.pi)) + 16
            x, w = np.polynomial.legendre.leggauss(npts)
            u = 0.5 * (ub - ua) * x + 0.5 * (ub + ua)
            wu = 0.5 * (ub - ua) * w
            r = u ** n
            # f(r) r dr with r = u^n: exp(-beta u) u^n n u^(n-1) du
            ws.append(wu * n * u ** (2 * n - 1) * np.exp(-self.beta * u))
            rs.append(r)
            last.append(len(r))
        counts = np.array(last)
        return np.concatenate(rs), np.concatenate(ws), counts

    def _build(self, kap):
        r, w, counts = self._nodes()
        starts = np.concatenate([[0], np.cumsum(counts)[:-1]])
        npanel = len(counts)
        out = np.empty((npanel, len(kap)))
        chunk = max(1, int(4e6 // len(r)))
        for i in range(0, len(kap), chunk):
            jm = j0(np.outer(kap[i:i + chunk], r)) * w
            out[:, i:i + chunk] = np.add.reduceat(jm, starts, axis=1).T
        cum = np.cumsum(out, axis=0)
        rungs = cum[7:]  # the first rung (c_min) ends the 8 core panels
        return rungs / rungs[:, :1]

    def index(self, c):
        """Ladder index of the rung nearest (in log) to truncation radius ``c``."""
        m = np.rint(np.log(np.maximum(c, self.c_min) / self.c_min) / np.log(C_STEP))
        return np.clip(m, 0, len(self.c) - 1).astype(np.intp)

    def __call__(self, kappa, ic):
        """``T_c(kappa)`` for rungs ``ic`` (broadcast against ``kappa``).

        Four-point (cubic) Lagrange interpolation in the grid index: exact
        for cubics, so the curvature of T at small kappa (the second
        moment) is not biased, as linear interpolation would bias it.
        """
        kappa = np.asarray(kappa, float)
        pos = np.arcsinh(kappa / self.k_scale) / KAPPA_LOG
        nk = len(self.kappa)
        pos = np.minimum(pos, nk - 3)
        i0 = pos.astype(np.intp)
        t = pos - i0
        flat = self.table.ravel()
        base = np.asarray(ic, np.intp) * (nk + 1) + i0  # + 1: the mirrored node in front
        tm1, tp1, tp2 = t + 1, t - 1, t - 2
        val = (flat[base] * (-t * tp1 * tp2 / 6) + flat[base + 1] * (tm1 * tp1 * tp2 / 2)
               + flat[base + 2] * (-tm1 * t * tp2 / 2) + flat[base + 3] * (tm1 * t * tp1 / 6))
        return np.where(kappa <= self.kappa_max, val, 0.0)

    @property
    def k_max_table(self):
        return float(self.kappa[-3])


def radial_integral(n, beta):
    """``int_0^inf exp(-beta r^(1/n)) r dr = n Gamma(2n) / beta^(2n)``."""
    return n * gamma(2.0 * n) / beta ** (2.0 * n)


def radius_enclosing(n, beta, fraction):
    """Radius holding ``fraction`` of the light of the untruncated law."""
    return (gammaincinv(2.0 * n, fraction) / beta) ** n


def gaussian_ft(kappa):
    """``T(kappa)`` of the Gaussian ``exp(-r^2)`` (paper sect. 4), normalised."""
    return np.exp(-0.25 * kappa * kappa)


def ellipse_kappa(kx, ky, a, q, pa):
    """``|A^T k|`` for ellipses of semi-major scale ``a``, axis ratio ``q``,
    position angle ``pa`` (radians, counter-clockwise from +x).

    ``kx``, ``ky`` broadcast against the per-object arrays (shape (n, 1, 1)).
    """
    c, s = np.cos(pa), np.sin(pa)
    ka = kx * c + ky * s
    kb = -kx * s + ky * c
    return np.sqrt((a * ka) ** 2 + (q * a * kb) ** 2)
