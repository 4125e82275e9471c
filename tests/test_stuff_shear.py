"""The exact shear of bulge and disk ellipses (ksb.sim.shear), against GalSim."""

import galsim
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from ksb.sim.shear import ellipticity, shape_matrix, shear_ellipse


def galsim_profile(kind, size, q, pa):
    """A GalSim profile with the catalogue's convention: size along the semi-major axis.

    GalSim's shear(q=...) keeps the area, so its radius is sqrt(a b) = size sqrt(q).
    """
    if kind == "disk":
        prof = galsim.Exponential(scale_radius=size * np.sqrt(q))
    else:
        hlr = size * np.sqrt(q)  # truncated at a fixed multiple of the (area) radius
        prof = galsim.DeVaucouleurs(half_light_radius=hlr, trunc=20 * hlr)
    return prof.shear(q=q, beta=pa * galsim.degrees)


def moments(prof, scale=0.05, n=600):
    """Unweighted second moments of a noise-free, unpixelised rendering (x along columns)."""
    img = prof.drawImage(nx=n, ny=n, scale=scale, method="no_pixel").array
    y, x = (np.mgrid[:n, :n] - (n - 1) / 2.0) * scale
    f = img.sum()
    return ((img * x * x).sum() / f, (img * x * y).sum() / f, (img * y * y).sum() / f)


def chi(m):
    q11, q12, q22 = m
    return np.array([q11 - q22, 2 * q12]) / (q11 + q22)


CASES = [("disk", 1.0, 0.6, 30.0, 0.05, 0.0), ("disk", 0.8, 0.3, -70.0, -0.1, 0.2),
         ("disk", 1.2, 1.0, 0.0, 0.03, -0.04), ("bulge", 0.6, 0.7, 100.0, 0.0, 0.15),
         ("bulge", 0.5, 0.45, -20.0, 0.2, 0.1)]


@pytest.mark.parametrize("kind, size, q, pa, g1, g2", CASES)
def test_sheared_parameters_render_as_galsim_shears_them(kind, size, q, pa, g1, g2):
    a2, q2, pa2 = shear_ellipse(size, q, pa, g1, g2)
    ours = galsim_profile(kind, float(a2), float(q2), float(pa2))
    theirs = galsim_profile(kind, size, q, pa).shear(g1=g1, g2=g2)
    im1 = ours.drawImage(nx=96, ny=96, scale=0.05, method="no_pixel").array
    im2 = theirs.drawImage(nx=96, ny=96, scale=0.05, method="no_pixel").array
    assert np.abs(im1 - im2).max() < 1e-6 * im2.max()
    # and in moments: the shape matrix maps as S Q S^T (moments are proportional to Q)
    m_ours, m_theirs = np.array(moments(ours)), np.array(moments(theirs))
    np.testing.assert_allclose(m_ours, m_theirs, rtol=2e-3, atol=2e-5 * m_theirs.max())


def test_round_source_gets_exactly_g():
    # the moments of a round GalSim profile, after the catalogue's shear: chi = 2g / (1 + g^2)
    for g1, g2 in [(0.05, 0.0), (0.0, -0.08), (0.12, 0.09)]:
        a, q, pa = shear_ellipse(1.0, 1.0, 0.0, g1, g2)
        assert a * a * q == pytest.approx(1.0)  # area kept
        eps = ellipticity(q, pa)
        assert eps == pytest.approx(complex(g1, g2), abs=1e-12)
        c = chi(moments(galsim_profile("disk", float(a), float(q), float(pa))))
        gsq = g1 * g1 + g2 * g2
        np.testing.assert_allclose(c, 2 * np.array([g1, g2]) / (1 + gsq), atol=3e-4)


def test_sign_convention_g1_stretches_x_and_g2_the_diagonal():
    _, q, pa = shear_ellipse(1.0, 1.0, 0.0, 0.1, 0.0)
    assert abs(pa) < 1e-12 and q < 1
    _, q, pa = shear_ellipse(1.0, 1.0, 0.0, 0.0, 0.1)
    assert pa == pytest.approx(45.0)


@settings(max_examples=200, deadline=None)
@given(q=st.floats(0.05, 1.0), pa=st.floats(-180, 180), g1=st.floats(-0.4, 0.4),
       g2=st.floats(-0.4, 0.4), a=st.floats(0.01, 10.0))
def test_ellipticity_composition_and_area(q, pa, g1, g2, a):
    a2, q2, pa2 = shear_ellipse(a, q, pa, g1, g2)
    g = complex(g1, g2)
    eps = ellipticity(q, pa)
    expect = (eps + g) / (1 + np.conj(g) * eps)  # Seitz & Schneider (1997)
    assert abs(ellipticity(q2, pa2) - expect) < 1e-9
    assert a2 ** 2 * q2 == pytest.approx(a * a * q, rel=1e-9)  # no magnification
    assert 0 < q2 <= 1 and -90 <= pa2 < 90
    # the inverse shear undoes it
    gi = -g  # GalSim: shear(-g) is the inverse of shear(g)
    a3, q3, pa3 = shear_ellipse(a2, q2, pa2, gi.real, gi.imag)
    assert a3 == pytest.approx(a, rel=1e-7)
    assert abs(ellipticity(q3, pa3) - eps) < 1e-8


def test_shape_matrix_convention():
    q11, q12, q22 = shape_matrix(2.0, 0.5, 90.0)  # major axis along y
    assert (q11, q22) == pytest.approx((1.0, 4.0)) and abs(q12) < 1e-12
    q11, q12, q22 = shape_matrix(2.0, 0.5, 45.0)
    assert q12 > 0 and q11 == pytest.approx(q22)
