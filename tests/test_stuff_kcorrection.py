"""K-corrections, zero-points, reddening and IGM (ksb.sim.kcorrection)."""

import galsim
import numpy as np
import pytest

from ksb.errors import ConfigError
from ksb.sim import kcorrection as K

Z = np.expm1(np.linspace(0.0, np.log(8.0), 120))


@pytest.fixture(scope="module")
def bands():
    return {"i": K.Band("LSST_i", "AB"), "I": K.Band("ACS_wfc_F814W", "vega"),
            "r": K.Band("LSST_r", "AB"), "bj": K.Band("B_J", "vega"), "bjab": K.Band("B_J", "AB")}


def flat_fnu(wave):
    return 1.0 / wave  # photon density of f_nu = const


def test_flat_fnu_source_in_ab_has_k_equal_minus_2p5_log_1pz(bands):
    # the textbook case (Hogg et al. 2002): K = -2.5 log10(1 + z) in any AB band pair
    t = K.KTable(flat_fnu, bands["i"], bands["bjab"], Z, [0.0, 0.5], igm=False)
    np.testing.assert_allclose(t.k[0], -2.5 * np.log10(1 + Z), atol=1e-6)
    np.testing.assert_allclose(t(Z[5:40] * 1.0001, np.zeros(35)),
                               -2.5 * np.log10(1 + Z[5:40] * 1.0001), atol=2e-4)


@pytest.mark.parametrize("sed", list(K.CWW))
def test_rest_frame_colours_match_galsim(sed, bands):
    # z = 0: K' = m_X - m_R, which GalSim computes with its own integrator and zero-points
    g = galsim.SED(K.CWW[sed], wave_type="Angstrom", flux_type="flambda")
    for x, r in [("i", "bj"), ("I", "bj"), ("r", "i")]:
        t = K.KTable(sed, bands[x], bands[r], [0.0, 0.1], [0.0, 0.5], igm=False)
        colour = (g.calculateMagnitude(bands[x].bandpass.withZeropoint(bands[x].magsys))
                  - g.calculateMagnitude(bands[r].bandpass.withZeropoint(bands[r].magsys)))
        assert t.k[0, 0] == pytest.approx(colour, abs=2e-3)


@pytest.mark.parametrize("sed", ["E", "Scd"])
def test_redshifted_colour_matches_galsim(sed, bands):
    # GalSim's atRedshift keeps photons/nm and only stretches: same as our S(lam/(1+z))
    g = galsim.SED(K.CWW[sed], wave_type="Angstrom", flux_type="flambda")
    t = K.KTable(sed, bands["i"], bands["bj"], Z, [0.0, 0.5], igm=False)
    zero = g.calculateMagnitude(bands["bj"].bandpass.withZeropoint("vega"))
    for z in (0.3, 1.2, 2.5):
        m = g.atRedshift(z).calculateMagnitude(bands["i"].bandpass.withZeropoint("AB"))
        assert t(np.array([z]), np.array([0.0]))[0] == pytest.approx(m - zero, abs=5e-3)


def test_extinction_grid_dims_the_reference_band_by_d(bands):
    # observed = reference band at z = 0: K' = 0 for every d (normalised to the dimmed flux),
    # and the A_V found really dims the reference band by d
    dm = np.array([0.0, 0.3, 1.0, 1.6])
    t = K.KTable("Sbc", bands["bj"], bands["bj"], [0.0, 0.5], dm, igm=False)
    np.testing.assert_allclose(t.k[:, 0], 0.0, atol=1e-5)  # A_V(d) by interpolation
    s = K.sed_photons("Sbc", bands["bj"].wave)
    law = K.ccm89(bands["bj"].wave)
    for d, av in zip(dm, t.av):
        n = bands["bj"].weights @ (s * 10 ** (-0.4 * av * law))
        assert -2.5 * np.log10(n / (bands["bj"].weights @ s)) == pytest.approx(d, abs=2e-3)
    # dust reddens: a dimmed galaxy is relatively brighter in the redder i band
    ti = K.KTable("Sbc", bands["i"], bands["bj"], [0.0], dm, igm=False)
    assert np.all(np.diff(ti.k[:, 0]) < 0)


def test_ccm89_normalisation_and_continuity():
    assert K.ccm89(np.array([1000.0 / 1.82]))[0] == pytest.approx(1.0, abs=1e-12)  # V
    for x in (1.1, 3.3, 8.0):  # the law is continuous across its pieces
        lo, hi = K.ccm89(1000.0 / np.array([x - 1e-7, x + 1e-7]))
        assert lo == pytest.approx(hi, rel=0.02), x
    lam = np.linspace(300.0, 2000.0, 300)
    assert np.all(np.diff(K.ccm89(lam)) < 0)  # monotonic through optical and IR
    bump = K.ccm89(np.array([217.5, 180.0, 260.0]))
    assert bump[0] > bump[2]  # the 2175 A bump


def test_madau_igm():
    z = 3.0
    lam = np.linspace(30.0, 800.0, 2000)
    t = K.madau_transmission(lam, z)
    assert np.all(t[lam > 121.567 * (1 + z)] == 1.0)
    assert np.all(t[lam < 60.0 * (1 + z)] == 0.0)
    assert np.all((t >= 0) & (t <= 1))
    # Lyman alpha forest alone just blue of Ly alpha: tau = 3.6e-3 (lam/121.567)^3.46
    x = 110.0 * (1 + z)
    assert K.madau_transmission(x, z) == pytest.approx(np.exp(-3.6e-3 * (x / 121.567) ** 3.46))
    # continuous across the Lyman limit; more absorption at higher z for the same lam
    ll = 91.18 * (1 + z)
    a, b = K.madau_transmission(np.array([ll - 1e-6, ll + 1e-6]), z)
    assert a == pytest.approx(b, rel=1e-4)
    assert K.madau_transmission(500.0, 4.0) < K.madau_transmission(500.0, 3.5)
    # i-band dropouts: beyond z ~ 7 a galaxy has no i-band flux left
    assert K.madau_transmission(np.linspace(690, 820, 50), 7.5).max() < 2e-3


def test_unknown_band_sed_magsys_are_config_errors():
    with pytest.raises(ConfigError, match="no GalSim bandpass"):
        K.Band("Johnson_Q")
    with pytest.raises(ConfigError, match="magnitude system"):
        K.Band("LSST_i", "STMAG?")
    with pytest.raises(ConfigError, match="no GalSim SED"):
        K.sed_photons("Sxx", np.array([500.0]))
