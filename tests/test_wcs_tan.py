"""ksb.wcs.TanWCS (the plain TAN WCS evaluated with numpy) against astropy.wcs.

The tools take the numpy path for the TAN WCS ksb-skymaker writes, and
astropy.wcs for everything else; both must give the same sky positions.
"""

import numpy as np
import pytest

from ksb import wcs

astropy_wcs = pytest.importorskip("astropy.wcs")
fits = pytest.importorskip("astropy.io.fits")


def _header(crval, cd=None, pc=None, cdelt=None, **extra):
    h = {"NAXIS": 2, "NAXIS1": 2048, "NAXIS2": 2048, "CTYPE1": "RA---TAN",
         "CTYPE2": "DEC--TAN", "CRPIX1": 1024.5, "CRPIX2": 1030.25,
         "CRVAL1": crval[0], "CRVAL2": crval[1]}
    if cd is not None:
        h.update({f"CD{i + 1}_{j + 1}": cd[i][j] for i in range(2) for j in range(2)})
    if pc is not None:
        h.update({f"PC{i + 1}_{j + 1}": pc[i][j] for i in range(2) for j in range(2)})
    if cdelt is not None:
        h.update({"CDELT1": cdelt[0], "CDELT2": cdelt[1]})
    h.update(extra)
    return h


def _astropy(header, x, y):
    w = astropy_wcs.WCS(fits.Header(header))
    r, d = w.all_pix2world(x, y, 1)
    return np.mod(r, 360.0), d


s = 0.2 / 3600.0  # 0.2 arcsec pixels
c, t = np.cos(0.4), np.sin(0.4)
HEADERS = {
    "skymaker-like": _header((150.0, 2.2), cd=[[-s, 0.0], [0.0, s]], RADESYS="ICRS"),
    "rotated-cd": _header((10.0, -45.0), cd=[[-s * c, s * t], [s * t, s * c]]),
    "not-flipped": _header((200.0, 30.0), cd=[[s, 0.0], [0.0, s]]),
    "ra-across-zero": _header((0.01, 5.0), cd=[[-s * 40, 0.0], [0.0, s * 40]]),
    "near-the-pole": _header((45.0, 89.9), cd=[[-s * 20, 0.0], [0.0, s * 20]]),
    "pc-cdelt": _header((120.0, -70.0), pc=[[c, -t], [t, c]], cdelt=(-s, s)),
    "sheared-cd": _header((300.0, 60.0), cd=[[-s, 0.3 * s], [0.1 * s, 1.2 * s]]),
}


@pytest.mark.parametrize("name", sorted(HEADERS))
def test_tan_matches_astropy(name):
    h = HEADERS[name]
    tan = wcs.TanWCS.from_header(h)
    assert tan is not None
    rng = np.random.default_rng(1)
    x, y = rng.uniform(-200, 2250, 500), rng.uniform(-200, 2250, 500)
    ra, dec = wcs.from_header(h).radec(x, y)
    ra_a, dec_a = _astropy(h, x, y)
    dra = (ra - ra_a + 180.0) % 360.0 - 180.0
    assert np.max(np.abs(dra * np.cos(np.radians(dec_a)))) < 1e-10
    assert np.max(np.abs(dec - dec_a)) < 1e-10


@pytest.mark.parametrize("extra", [
    {"A_ORDER": 2, "B_ORDER": 2, "A_2_0": 1e-6, "B_0_2": 1e-6},  # SIP distortion
    {"PV1_1": 1.0},  # TPV-like terms
    {"RADESYS": "FK5", "EQUINOX": 2000.0},
    {"EQUINOX": 1950.0},  # FK4 by the equinox
    {"LONPOLE": 170.0},
    {"CROTA2": 10.0},
    {"PC1_1": 1.0},  # CD and PC both: wcslib's rules
])
def test_anything_but_a_plain_icrs_tan_goes_to_astropy(extra):
    h = _header((150.0, 2.2), cd=[[-s, 0.0], [0.0, s]], **extra)
    assert wcs.TanWCS.from_header(h) is None


def test_other_projections_go_to_astropy():
    h = _header((150.0, 2.2), cd=[[-s, 0.0], [0.0, s]])
    h["CTYPE1"], h["CTYPE2"] = "RA---SIN", "DEC--SIN"
    assert wcs.TanWCS.from_header(h) is None
    assert not isinstance(wcs.from_header(h).wcs, wcs.TanWCS)


def test_sky_rotation_of_the_numpy_path_matches_astropy():
    """The sky-frame shear depends on the local rotation: the same to 1e-6 rad."""
    h = HEADERS["rotated-cd"]
    rng = np.random.default_rng(2)
    x, y = rng.uniform(1, 2048, 200), rng.uniform(1, 2048, 200)
    a_np, f_np = wcs.sky_rotation(wcs.from_header(h), x, y)
    w = astropy_wcs.WCS(fits.Header(h))
    a_ap, f_ap = wcs.sky_rotation(wcs.SkyWCS(w, None), x, y)
    assert (f_np == f_ap).all()
    assert np.max(np.abs(a_np - a_ap)) < 1e-6
    assert abs(np.median(a_np) - 0.4) < 0.01  # the CD matrix's rotation
