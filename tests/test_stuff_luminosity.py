"""Schechter function: analytic integral, rejection sampler, evolution."""

import numpy as np
import pytest
from scipy import integrate, stats

from ksb.sim import luminosity as lf
from ksb.sim.stuff import StuffConfig

CFG = StuffConfig()
TYPES = list(zip(CFG.lf_mstar, CFG.lf_alpha))  # Stuff's six types


@pytest.mark.parametrize("alpha", sorted(set(CFG.lf_alpha)) + [-1.0, -2.0, -2.3, 0.4])
@pytest.mark.parametrize("m1, m2", [(-27.0, -13.0), (-22.5, -18.0), (-19.2, -19.0)])
def test_number_is_the_integral_of_the_density(alpha, m1, m2):
    q = integrate.quad(lambda m: lf.density(m, 2.5e-3, -19.5, alpha), m1, m2,
                       epsabs=0, epsrel=1e-12, limit=200)[0]
    assert lf.number(m1, m2, 2.5e-3, -19.5, alpha) == pytest.approx(q, rel=1e-9)
    assert lf.number(m2, m1, 2.5e-3, -19.5, alpha) == 0.0


def test_upper_gamma_recurrence_against_known_values():
    from scipy import special
    x = np.array([0.01, 0.3, 1.0, 4.0])
    np.testing.assert_allclose(lf.upper_gamma(0.0, x), special.exp1(x), rtol=1e-14)
    # Gamma(-1/2, x) = 2 (exp(-x)/sqrt(x) - sqrt(pi) erfc(sqrt(x)))
    ref = 2 * (np.exp(-x) / np.sqrt(x) - np.sqrt(np.pi) * special.erfc(np.sqrt(x)))
    np.testing.assert_allclose(lf.upper_gamma(-0.5, x), ref, rtol=1e-12)
    # Gamma(-1, x) = e^-x / x - E1(x), one step down from Gamma(0, x)
    np.testing.assert_allclose(lf.upper_gamma(-1.0, x), np.exp(-x) / x - special.exp1(x),
                               rtol=1e-12)


@pytest.mark.parametrize("mstar, alpha", TYPES)
def test_sampler_follows_the_schechter_function(mstar, alpha):
    rng = np.random.default_rng(11)
    m1, m2 = -25.0, -14.0
    m = lf.sample(rng, m1, m2, mstar, alpha, batch=40000)
    assert m.min() >= m1 and m.max() <= m2
    edges = np.linspace(m1, m2, 23)
    counts = np.histogram(m, edges)[0]
    p = lf.number(edges[:-1], edges[1:], 1.0, mstar, alpha) / lf.number(m1, m2, 1.0, mstar,
                                                                        alpha)
    expect = p * len(m)
    use = expect > 5
    chi2 = (((counts - expect) ** 2 / expect)[use]).sum()
    assert stats.chi2.sf(chi2, use.sum() - 1) > 1e-3, chi2
    # and the KS distance to the analytic CDF
    cdf = lambda v: lf.number(m1, v, 1.0, mstar, alpha) / lf.number(m1, m2, 1.0, mstar, alpha)
    assert stats.kstest(m[:5000], cdf).pvalue > 1e-3


def test_sampler_per_galaxy_limits():
    rng = np.random.default_rng(2)
    m2 = np.array([-20.0, -18.0, -14.0] * 3000)
    ms = np.array([-19.5, -20.5, -21.0] * 3000)
    m = lf.sample(rng, -24.0, m2, ms, -1.3)
    assert np.all(m <= m2) and np.all(m >= -24.0)
    for k in range(3):  # each galaxy's own (M*, limit): compare the means
        mm = m[k::3]
        grid = np.linspace(-24, m2[k], 4001)
        w = lf.density(grid, 1.0, ms[k], -1.3)
        mean = np.trapezoid(grid * w, grid) / np.trapezoid(w, grid)
        assert mm.mean() == pytest.approx(mean, abs=4 * mm.std() / np.sqrt(len(mm)))


def test_evolution_laws():
    ms, ps = lf.evolve(-19.5, 5e-3, -1.0, -1.7, np.array([0.0, 1.0]))
    np.testing.assert_allclose(ms, [-19.5, -19.5 - np.log(2.0)])
    np.testing.assert_allclose(ps, [5e-3, 5e-3 * 2.0 ** -1.7])
