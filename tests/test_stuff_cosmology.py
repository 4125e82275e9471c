"""ksb.sim.cosmology against astropy's own distances."""

import numpy as np
import pytest

from ksb.sim.cosmology import Cosmology

Z = np.array([0.003, 0.02, 0.1, 0.5, 1.0, 2.0, 3.5, 6.0, 10.0, 19.5])


@pytest.mark.parametrize("h0, om, ol", [(65.0, 0.3, 0.7), (70.0, 0.3, 0.5), (70.0, 1.0, 0.0),
                                        (60.0, 0.25, 0.9)])
def test_distances_match_astropy(h0, om, ol):
    c = Cosmology(h0, om, ol, zmax=20.0)
    a = c.astropy
    assert a.H0.value == h0 and a.Om0 == om and a.Ode0 == ol
    for ours, theirs in [(c.comoving_distance, a.comoving_distance),
                         (c.transverse_distance, a.comoving_transverse_distance),
                         (c.luminosity_distance, a.luminosity_distance),
                         (c.angular_distance, a.angular_diameter_distance)]:
        np.testing.assert_allclose(ours(Z), theirs(Z).value, rtol=2e-6)
    np.testing.assert_allclose(c.distmod(Z), a.distmod(Z).value, atol=1e-5)
    # astropy's volume is for the whole sky
    np.testing.assert_allclose(c.comoving_volume(Z) * 4 * np.pi, a.comoving_volume(Z).value,
                               rtol=2e-5)


def test_slices_have_constant_comoving_depth_and_add_up():
    c = Cosmology(65.0, 0.3, 0.7, zmax=20.0)
    depth = 5.0 / c.h
    zlo, zhi, vol = c.slices(depth, zmax=6.0)
    assert zlo[0] == 0.0 and zhi[-1] == 6.0
    np.testing.assert_array_equal(zlo[1:], zhi[:-1])
    dchi = c.astropy.comoving_distance(zhi).value - c.astropy.comoving_distance(zlo).value
    np.testing.assert_allclose(dchi[:-1], depth, rtol=1e-5)
    assert 0 < dchi[-1] <= depth * (1 + 1e-6)
    total = c.astropy.comoving_volume(6.0).value / (4 * np.pi)
    assert vol.sum() == pytest.approx(total, rel=1e-6)
    # one slice's volume: the shell between its edges
    i = len(vol) // 2
    shell = np.diff(c.astropy.comoving_volume([zlo[i], zhi[i]]).value)[0] / (4 * np.pi)
    assert vol[i] == pytest.approx(shell, rel=1e-5)


def test_outside_the_table_is_an_error():
    c = Cosmology(zmax=3.0)
    with pytest.raises(ValueError):
        c.comoving_distance(3.5)
