"""The Schechter (1976) luminosity function in magnitudes: density, integral, sampler.

Per unit absolute magnitude M the comoving number density is

    phi(M) = 0.4 ln(10) phi* x^(alpha + 1) exp(-x),   x = 10^(0.4 (M* - M)),

and the number between a bright limit M1 and a faint limit M2 is
phi* [Gamma(alpha + 1, x2) - Gamma(alpha + 1, x1)] with the upper incomplete
gamma function (x1 = x(M1) > x2 = x(M2)).  Stuff evolves the function with
redshift as M*(z) = M* + Q ln(1 + z) and phi*(z) = phi* (1 + z)^P (its
LF_MSTAREVOL and LF_PHISTAREVOL) and draws absolute magnitudes by rejection
sampling; so do we, vectorised over galaxies with their own limits.
"""

import numpy as np

LN10_04 = 0.4 * np.log(10.0)  # 0.921034...


def evolve(mstar, phistar, mstar_evol, phistar_evol, z):
    """M*(z) and phi*(z) for Stuff's evolution laws.

    Parameters
    ----------
    mstar, phistar : float or array
        Values at z = 0.
    mstar_evol : float or array
        Q = dM* / dln(1 + z).
    phistar_evol : float or array
        P = dln(phi*) / dln(1 + z).
    z : float or array

    Returns
    -------
    mstar_z, phistar_z : arrays
    """
    lzp1 = np.log1p(np.asarray(z, dtype=float))
    return mstar + mstar_evol * lzp1, phistar * np.exp(phistar_evol * lzp1)


def density(m, phistar, mstar, alpha):
    """phi(M): number per unit volume and per unit magnitude."""
    x = 10.0 ** (0.4 * (np.asarray(mstar) - np.asarray(m)))
    return LN10_04 * phistar * x ** (np.asarray(alpha) + 1.0) * np.exp(-x)


def upper_gamma(a, x):
    """Upper incomplete gamma function Gamma(a, x) for any real a, x > 0.

    scipy's ``gammaincc`` is regularised and needs a > 0; for a <= 0 we step
    up with Gamma(a, x) = (Gamma(a + 1, x) - x^a exp(-x)) / a, down to
    Gamma(0, x) = E1(x) when a is an integer.
    """
    a, x = np.broadcast_arrays(np.asarray(a, dtype=float), np.asarray(x, dtype=float))
    out = np.empty(a.shape)
    for ai in np.unique(a):  # a few distinct alphas: vectorise over x
        sel = a == ai
        out[sel] = _upper_gamma_x(ai, x[sel])
    return out if out.ndim else float(out)


def _upper_gamma_x(a, x):
    from scipy import special
    if a > 0:
        return special.gammaincc(a, x) * special.gamma(a)
    if abs(a - round(a)) < 1e-12:
        # a is a non-positive integer: start from Gamma(0, x) = E1(x)
        g, b, steps = special.exp1(x), 0.0, round(-a)
    else:
        b = a + int(np.floor(-a)) + 1  # the first a + n > 0
        g, steps = special.gammaincc(b, x) * special.gamma(b), int(np.floor(-a)) + 1
    for _ in range(steps):  # Gamma(b - 1) = (Gamma(b) - x^(b-1) e^-x) / (b - 1)
        b -= 1.0
        g = (g - x ** b * np.exp(-x)) / b
    return g


def number(m_bright, m_faint, phistar, mstar, alpha):
    """Number density between two absolute magnitudes (analytic).

    Parameters
    ----------
    m_bright, m_faint : float or array
        Bright (M1) and faint (M2) limits, M1 < M2.
    phistar, mstar, alpha : float or array
        Schechter parameters (phi* in the unit wanted for the result).

    Returns
    -------
    array
        phi* [Gamma(alpha + 1, x2) - Gamma(alpha + 1, x1)], 0 where M2 <= M1.
    """
    x1 = 10.0 ** (0.4 * (np.asarray(mstar) - np.asarray(m_bright)))
    x2 = 10.0 ** (0.4 * (np.asarray(mstar) - np.asarray(m_faint)))
    a = np.asarray(alpha, dtype=float) + 1.0
    n = phistar * (upper_gamma(a, x2) - upper_gamma(a, x1))
    return np.where(np.asarray(m_faint) > np.asarray(m_bright), n, 0.0)


def sample(rng, m_bright, m_faint, mstar, alpha, batch=None):
    """Absolute magnitudes drawn from the Schechter function by rejection.

    Each galaxy has its own limits and M* (arrays of one length, or
    scalars broadcast to it); alpha likewise.  Candidates are uniform in
    [M1, M2] and kept with probability phi(M) / max(phi on [M1, M2]); the
    maximum is at x = alpha + 1 when alpha > -1 and that lies inside,
    otherwise at the faint end (alpha <= -1) or at the nearer limit.

    Parameters
    ----------
    rng : numpy.random.Generator
    m_bright, m_faint, mstar, alpha : float or array
        Per-galaxy limits (M1 < M2) and parameters.
    batch : int, optional
        Number of galaxies when every argument is a scalar.

    Returns
    -------
    array of absolute magnitudes.
    """
    arrs = np.broadcast_arrays(*[np.asarray(v, dtype=float)
                                 for v in (m_bright, m_faint, mstar, alpha)])
    if arrs[0].ndim == 0:
        arrs = [np.full(int(batch or 1), float(v)) for v in arrs]
    m1, m2, ms, al = (np.ascontiguousarray(v).ravel() for v in arrs)
    a = al + 1.0
    x1 = 10.0 ** (0.4 * (ms - m1))
    x2 = 10.0 ** (0.4 * (ms - m2))
    xpk = np.where(a > 0, np.clip(a, x2, x1), x2)
    with np.errstate(divide="ignore"):
        lpmax = a * np.log(xpk) - xpk  # log of the unnormalised maximum
    out = np.empty(len(m1))
    todo = np.arange(len(m1))
    while len(todo):
        m = m1[todo] + (m2[todo] - m1[todo]) * rng.random(len(todo))
        x = 10.0 ** (0.4 * (ms[todo] - m))
        lp = a[todo] * np.log(x) - x
        keep = np.log(rng.random(len(todo))) <= lp - lpmax[todo]
        out[todo[keep]] = m[keep]
        todo = todo[~keep]
    return out
