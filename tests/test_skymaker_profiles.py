"""ksb.sim.profiles: Hankel tables of truncated Sersic laws against closed forms."""

import numpy as np
import pytest
from scipy.integrate import quad
from scipy.special import j0

from ksb.sim.profiles import (
    TruncatedProfileFT,
    ellipse_kappa2,
    gaussian_ft,
    radial_integral,
    radius_enclosing,
    sersic_b,
)


def test_sersic_b():
    assert sersic_b(4) == pytest.approx(7.669249443, abs=1e-8)
    assert sersic_b(1) == pytest.approx(1.678346990, abs=1e-8)
    # half the light inside r = 1
    assert radius_enclosing(4, sersic_b(4), 0.5) == pytest.approx(1.0)
    assert radial_integral(1, 1.0) == pytest.approx(1.0)       # int e^-r r dr


def test_exponential_untruncated_closed_form():
    # e^-r truncated at 40 scale lengths: (1 + kappa^2)^-3/2 to 1e-8
    t = TruncatedProfileFT(1.0, 1.0, 40.0, 40.0, 60.0)
    kap = np.concatenate([np.linspace(0, 3, 301), np.geomspace(3, 60, 200)])
    np.testing.assert_allclose(t(kap ** 2, 0), (1 + kap ** 2) ** -1.5, atol=2e-7)


def test_gaussian_as_sersic_half():
    # exp(-r^2) is the n = 1/2 law with beta = 1: T = exp(-kappa^2 / 4)
    t = TruncatedProfileFT(0.5, 1.0, 7.0, 7.0, 12.0)
    kap = np.linspace(0, 12, 997)
    np.testing.assert_allclose(t(kap ** 2, 0), gaussian_ft(kap ** 2), atol=1e-8)


@pytest.mark.parametrize("n,c", [(4.0, 8.0), (4.0, 19.3), (1.0, 4.7), (2.5, 11.0)])
def test_truncated_law_against_quadrature(n, c):
    beta = sersic_b(n)
    t = TruncatedProfileFT(n, beta, c, c * 1.5, 40.0)
    ic = t.index(c)
    assert t.c[ic] == pytest.approx(c)
    f = lambda r, k: np.exp(-beta * r ** (1 / n)) * j0(k * r) * r
    norm = quad(f, 0, c, args=(0.0,), limit=400, epsabs=0, epsrel=1e-12)[0]
    # beyond kappa ~ 10 the ringing of the truncation edge is sampled coarsely
    # (1 % steps); there the PSF has already cut a galaxy's transform down
    for k, tol in ((0.0, 1e-10), (0.137, 3e-6), (0.61, 3e-6), (1.93, 3e-6), (4.4, 3e-6),
                   (11.7, 1e-5), (33.0, 2e-5)):
        pts = np.linspace(0, c, 200)[1:-1]
        ref = quad(f, 0, c, args=(k,), limit=2000, points=pts, epsabs=1e-13)[0] / norm
        assert t(np.array(k * k), ic) == pytest.approx(ref, abs=tol), k


def test_rungs_and_out_of_range():
    t = TruncatedProfileFT(1.0, 1.0, 4.0, 9.0, 10.0)
    assert t.c[0] == 4.0 and t.c[-1] >= 9.0
    np.testing.assert_allclose(np.diff(np.log(t.c)), np.log(1.05))
    assert t.index(1.0) == 0 and t.index(100.0) == len(t.c) - 1
    assert t.index(4.0 * 1.05 ** 3 * 1.01) == 3
    assert t(np.array(10.5 ** 2), 0) == 0.0       # beyond kappa_max: no power


def test_cubic_interpolation_keeps_curvature():
    # T(kappa) = 1 - kappa^2 <r^2> / 4 + ...: the small-kappa curvature (the
    # second moment) must survive interpolation between nodes: linear
    # interpolation would bias 1 - T by ~dk^2 <r^2> / 8 = 2e-3 here, a pedestal
    # under the whole stamp
    n, beta, c = 4.0, sersic_b(4.0), 11.0
    t = TruncatedProfileFT(n, beta, c, c, 5.0)
    g = lambda u, k: np.exp(-beta * u) * n * u ** (2 * n - 1) * j0(k * u ** n)
    norm = quad(g, 0, c ** 0.25, args=(0.0,), epsabs=0, epsrel=1e-13, limit=200)[0]
    for k in (np.arange(1, 6) + 0.37) * t.dk / 3:              # between the nodes
        ref = 1 - quad(g, 0, c ** 0.25, args=(k,), epsabs=0, epsrel=1e-13, limit=200)[0] / norm
        assert 1 - t(np.array(k * k), 0) == pytest.approx(ref, abs=1e-6), k


def test_ellipse_kappa2():
    kx = np.array([[[1.0, 0.0, 0.6]]])
    ky = np.array([[[0.0, 1.0, 0.8]]])
    a, q, pa = np.array([[[2.0]]]), np.array([[[0.5]]]), np.array([[[np.pi / 2]]])
    # major axis along y: k along y sees a, along x sees q a
    np.testing.assert_allclose(ellipse_kappa2(kx, ky, a, q, pa)[0, 0],
                               [1.0, 4.0, (0.6 * 1.0) ** 2 + (0.8 * 2.0) ** 2])
