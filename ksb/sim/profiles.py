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

from .. import cache

#: geometric step of the truncation-radius ladder
C_STEP = 1.05
#: version of the tables' computation, part of their cache key (ksb.cache):
#: bump it when _nodes or _build change their numbers
TABLE_VERSION = 1


def sersic_b(n):
    """``b_n`` such that the Sersic law ``exp(-b_n r^(1/n))`` has half its light
    within r = 1 (exact, from the inverse incomplete gamma function)."""
    from scipy.special import gammaincinv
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
    The table is uniform in ``s = sqrt(kappa)`` with step ``ds = dk / 2``,
    ``dk = min(0.02, 0.5 / c_max)``: the kappa step is ``dk`` at kappa = 1
    (about 1/12 of the ringing period of the sharpest truncation), finer
    below, and grows as ``sqrt(kappa)`` above, where T decays.  T is a
    smooth even function of s, interpolated by a cubic through four nodes
    (exact for cubics, so the curvature of T at small kappa -- the second
    moment -- is not biased, as linear interpolation would bias it),
    evaluated by Horner's rule from per-interval coefficients; the index
    needs only ``kappa^2`` and two square roots.  Each Gauss-Legendre panel
    has 3 nodes per half-period of ``J0(kappa_max r)``.
    ``tests/test_skymaker_profiles.py`` checks the tables against closed
    forms (exponential, Gaussian) and quadrature.
    """

    def __init__(self, n, beta, c_min, c_max, kappa_max):
        self.n = float(n)
        self.beta = float(beta)
        m = max(int(np.ceil(np.log(c_max / c_min) / np.log(C_STEP))), 0)
        self.c = c_min * C_STEP ** np.arange(m + 1)
        self.c_min = float(self.c[0])
        self.kappa_max = float(kappa_max)
        self.dk = min(0.02, 0.5 / self.c[-1])
        self.ds = 0.5 * self.dk
        ns = int(np.ceil(np.sqrt(kappa_max) / self.ds)) + 1
        self.kappa = (self.ds * np.arange(ns + 2)) ** 2  # two guard nodes above
        # the quadrature (Gauss-Legendre nodes by eigenvalues, J0 on every
        # node) costs 0.1-1 s; a catalogue's fields under every PSF share it
        key = [TABLE_VERSION, cache.versions(), self.n, self.beta, float(c_min),
               float(c_max), self.kappa_max]
        y = cache.arrays("profile-ft", key, lambda: {"y": self._build(self.kappa)})["y"]
        y = np.concatenate([y[:, 1:2], y], axis=1)        # T(-s) = T(s)
        # cubic through nodes j-1 .. j+2 on [s_j, s_j+1], in t = s / ds - j
        ym, y0, y1, y2 = y[:, :-3], y[:, 1:-2], y[:, 2:-1], y[:, 3:]
        self._coef = [np.ascontiguousarray(c, dtype=np.float32).ravel() for c in (
            y0, -ym / 3 - y0 / 2 + y1 - y2 / 6, ym / 2 - y0 + y1 / 2,
            (y2 - ym) / 6 + (y0 - y1) / 2)]
        self.nint = ns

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
        from scipy.special import j0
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

    def __call__(self, kappa2, ic):
        """``T_c`` at squared ``kappa2 = kappa^2`` for rungs ``ic`` (broadcast)."""
        kappa2 = np.asarray(kappa2)
        if kappa2.dtype != np.float32:
            kappa2 = kappa2.astype(float)
        shape = np.broadcast_shapes(kappa2.shape, np.shape(ic))
        kappa2 = np.atleast_1d(kappa2)
        pos = np.sqrt(np.sqrt(kappa2))
        pos *= pos.dtype.type(1.0 / self.ds)
        np.minimum(pos, pos.dtype.type(self.nint - 1e-3), out=pos)
        i0 = pos.astype(np.intp)
        t = pos - i0
        base = np.asarray(ic, np.intp) * self.nint + i0
        c0, c1, c2, c3 = self._coef
        val = np.take(c3, base)
        val *= t
        val += np.take(c2, base)
        val *= t
        val += np.take(c1, base)
        val *= t
        val += np.take(c0, base)
        val[np.broadcast_to(kappa2 > self.kappa_max ** 2, val.shape)] = 0.0
        return val.reshape(shape)


def radial_integral(n, beta):
    """``int_0^inf exp(-beta r^(1/n)) r dr = n Gamma(2n) / beta^(2n)``."""
    from scipy.special import gamma
    return n * gamma(2.0 * n) / beta ** (2.0 * n)


def radius_enclosing(n, beta, fraction):
    """Radius holding ``fraction`` of the light of the untruncated law."""
    from scipy.special import gammaincinv
    return (gammaincinv(2.0 * n, fraction) / beta) ** n


def gaussian_ft(kappa2):
    """``T`` of the Gaussian ``exp(-r^2)`` (paper sect. 4) at ``kappa2 = kappa^2``."""
    return np.exp(-0.25 * kappa2)


def ellipse_kappa2(kx, ky, a, q, pa):
    """``|A^T k|^2`` for ellipses of semi-major scale ``a``, axis ratio ``q``,
    position angle ``pa`` (radians, counter-clockwise from +x).

    ``kx``, ``ky`` broadcast against the per-object arrays (shape (n, 1, 1)).
    """
    c, s = np.cos(pa), np.sin(pa)
    ka = kx * (a * c) + ky * (a * s)
    kb = ky * (q * a * c) - kx * (q * a * s)
    ka *= ka
    kb *= kb
    ka += kb
    return ka
