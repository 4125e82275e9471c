"""Sky coordinates: the image's WCS, RA/Dec columns, shears in the sky frame.

* ksb-skymaker writes a gnomonic (TAN) WCS: the pointing ``wcs.ra``,
  ``wcs.dec`` at the image centre (CRPIX = ((NAXIS1 + 1) / 2, (NAXIS2 + 1)
  / 2)), and a CD matrix from PIXSCALE and ``wcs.rotation`` (AIPS's CROTA2:
  north lies ``rotation`` degrees counter-clockwise from +y; 0 = north up,
  east left).  :func:`tan_cards`.
* The analysis tools read any celestial WCS of their image with
  astropy.wcs (TAN, SIP, TPV, ...: :func:`from_header`), add ``ra``,
  ``dec`` (degrees, ICRS; other frames are converted) to their tables
  (:func:`add_radec`) and copy the WCS cards into the table headers
  (:func:`cards`), so that a later step without the image (ksb-shear)
  still has the WCS.
* **Sky-frame shear.**  The sky frame has its first axis to the west and
  its second to the north: the tangent plane seen on the sky with north
  up and east left (GalSim's (u, v)).  A standard image (CD1_1 < 0, north
  up) has pixel frame = sky frame.  In general the local Jacobian
  J = d(u, v)/d(x, y) at each object, reduced to its rotation (its nearest
  similarity, after a flip of y when det J < 0), turns an ellipse at angle
  phi from +x into one at angle phi + alpha from west towards north, so
  g_sky = g e^(2 i alpha) (with g -> conj(g) first for a flipped image).
  Component 1 > 0 is elongation east-west, 2 > 0 along NW-SE.  Catalogues
  with the first axis to the east (RA increasing) have g2 of the opposite
  sign.  :func:`sky_rotation`, :func:`to_sky`.

astropy.wcs (and, for a non-ICRS frame, astropy.coordinates) is imported
when an image has a WCS, never at tool start-up.
"""

import re
import warnings

import numpy as np

from . import schema
from .errors import InputError

#: keywords of a celestial WCS copied from the image into table headers
WCS_KEY = re.compile(r"^(WCSAXES|WCSNAME|CTYPE[12]|CUNIT[12]|CRPIX[12]|CRVAL[12]|CDELT[12]|"
                     r"CROTA2|CD[12]_[12]|PC[12]_[12]|PV[12]_\d+|RADESYS|RADECSYS|EQUINOX|"
                     r"EPOCH|LONPOLE|LATPOLE|[AB]P?_ORDER|[AB]P?_\d+_\d+|[AB]_DMAX)$")


def tan_cards(nx, ny, pixscale, ra, dec, rotation=0.0):
    """FITS cards of a TAN WCS centred on the image (ksb-skymaker).

    Parameters
    ----------
    nx, ny : int
        NAXIS1, NAXIS2.
    pixscale : float
        arcsec per pixel.
    ra, dec : float
        Pointing (deg, ICRS) at the image centre.
    rotation : float
        Degrees from +y to north, counter-clockwise (CROTA2).
    """
    s = pixscale / 3600.0
    c, n = np.cos(np.radians(rotation)), np.sin(np.radians(rotation))
    # Calabretta & Greisen (2002), eq. 189, with CDELT1 = -s (east left), CDELT2 = s
    cd = ((-s * c, -s * n), (-s * n, s * c))
    cards = [("WCSAXES", 2, "number of WCS axes"),
             ("CTYPE1", "RA---TAN", "right ascension, gnomonic projection"),
             ("CTYPE2", "DEC--TAN", "declination, gnomonic projection"),
             ("CUNIT1", "deg", "unit of CRVAL1 and CD1_j"),
             ("CUNIT2", "deg", "unit of CRVAL2 and CD2_j"),
             ("CRPIX1", (nx + 1) / 2.0, "reference pixel x (image centre)"),
             ("CRPIX2", (ny + 1) / 2.0, "reference pixel y (image centre)"),
             ("CRVAL1", float(ra), "[deg] RA at the reference pixel"),
             ("CRVAL2", float(dec), "[deg] Dec at the reference pixel")]
    for i in (1, 2):
        for j in (1, 2):
            cards.append((f"CD{i}_{j}", float(cd[i - 1][j - 1]), "[deg/pix] linear transform"))
    cards += [("RADESYS", "ICRS", "celestial reference frame"),
              ("LONPOLE", 180.0, "[deg] native longitude of the celestial pole")]
    return cards


def cards(header):
    """The WCS cards of an image header dict, to copy into a table header."""
    return [(k, v, "image WCS") for k, v in header.items()
            if WCS_KEY.match(k) and v is not None and not isinstance(v, bool)]


def _has_celestial_ctype(header):
    types = [str(header.get(f"CTYPE{i}", "")).upper() for i in (1, 2)]
    return any(t[:4] in ("RA--", "DEC-", "GLON", "GLAT", "ELON", "ELAT") for t in types)


class SkyWCS:
    """A celestial WCS of an image: pixel (1-based) <-> ICRS RA/Dec (deg).

    Built by :func:`from_header`; wraps an ``astropy.wcs.WCS``.
    """

    def __init__(self, wcs, frame):
        self.wcs = wcs
        self._frame = frame  # None for ICRS

    def radec(self, x, y):
        """RA, Dec (deg, ICRS) of 1-based pixel positions (NaN where x, y are)."""
        x = np.asarray(x, dtype=float)
        y = np.asarray(y, dtype=float)
        ok = np.isfinite(x) & np.isfinite(y)
        ra = np.full(x.shape, np.nan)
        dec = np.full(x.shape, np.nan)
        if ok.any():
            with warnings.catch_warnings(), np.errstate(invalid="ignore"):
                warnings.simplefilter("ignore")
                r, d = self.wcs.all_pix2world(x[ok], y[ok], 1)
            if self._frame is not None:
                r, d = self._to_icrs(r, d)
            ra[ok], dec[ok] = np.mod(r, 360.0), d
        return ra, dec

    def _to_icrs(self, ra, dec):
        from astropy import units as u
        from astropy.coordinates import SkyCoord

        c = SkyCoord(ra * u.deg, dec * u.deg, frame=self._frame).icrs
        return c.ra.deg, c.dec.deg


def from_header(header, source=None):
    """The celestial WCS of an image header dict, or None if it has none.

    Raises
    ------
    InputError
        The header has celestial CTYPEs that astropy.wcs cannot use.
    """
    if not _has_celestial_ctype(header):
        return None
    from astropy.io import fits
    from astropy.wcs import WCS

    hdr = fits.Header()
    for key, value in header.items():
        if key in ("HISTORY", "COMMENT", "") or isinstance(value, (list, dict)):
            continue
        if WCS_KEY.match(key) or key in ("NAXIS", "NAXIS1", "NAXIS2", "DATE-OBS", "MJD-OBS"):
            hdr[key] = value
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # FITSFixedWarning: astropy repairs old headers
            w = WCS(hdr, naxis=2, relax=True)
            celestial = w.has_celestial and w.naxis == 2
            frame = _frame(w) if celestial else None
            if celestial:
                r, d = w.all_pix2world([1.0], [1.0], 1)
    except Exception as exc:  # noqa: BLE001 -- astropy/wcslib raise many types for a bad WCS
        # wcslib's messages start "ERROR n in wcsset() at line n of file ...: "
        text = re.sub(r"ERROR \d+ in \S+ at line \d+ of file \S+: ", "",
                      " ".join(str(exc).split())).strip()
        text = text.split(". ")[0].rstrip(".")[:120]
        raise InputError(f"the header's WCS is not usable ({text})", source) from None
    if not celestial:
        return None
    if not (np.isfinite(r).all() and np.isfinite(d).all()):
        raise InputError("the header's WCS gives no finite sky position for pixel (1, 1)",
                         source)
    return SkyWCS(w, frame)


def _frame(w):
    """The astropy frame of a WCS, or None when it is ICRS (no conversion needed)."""
    radesys = str(w.wcs.radesys or "").strip().upper()
    equatorial = str(w.wcs.ctype[0]).upper().startswith("RA")
    if equatorial and (radesys == "ICRS" or (radesys == "" and not np.isfinite(w.wcs.equinox))):
        return None
    from astropy.wcs.utils import wcs_to_celestial_frame

    return wcs_to_celestial_frame(w)


def add_radec(table, sky, x="x", y="y"):
    """``table`` with columns ``ra``, ``dec`` (of its ``x``, ``y``) appended.

    Existing ``ra``, ``dec`` columns are replaced (the positions were
    re-measured).  With ``sky`` None the table is returned unchanged.
    """
    if sky is None:
        return table
    ra, dec = sky.radec(table[x], table[y])
    keep = [n for n in table.dtype.names if n not in ("ra", "dec")]
    out = np.empty(len(table), dtype=[(n, table.dtype[n]) for n in keep]
                   + [(c.name, c.dtype) for c in schema.SKY_POSITION])
    for n in keep:
        out[n] = table[n]
    out["ra"], out["dec"] = ra, dec
    return out


def _tangent_offsets(ra0, dec0, ra, dec):
    """(u, v) of (ra, dec) about (ra0, dec0) on the tangent plane: u west, v north."""
    a0, d0, a, d = (np.radians(v) for v in (ra0, dec0, ra, dec))
    cosc = np.sin(d0) * np.sin(d) + np.cos(d0) * np.cos(d) * np.cos(a - a0)
    u = -np.cos(d) * np.sin(a - a0) / cosc
    v = (np.cos(d0) * np.sin(d) - np.sin(d0) * np.cos(d) * np.cos(a - a0)) / cosc
    return u, v


def jacobian(sky, x, y, h=0.5):
    """J = d(u, v)/d(x, y) (radians per pixel) at 1-based positions, (N, 2, 2).

    u points west, v north; central differences of +-h pixels.
    """
    x = np.asarray(x, dtype=float)
    y = np.asarray(y, dtype=float)
    ra0, dec0 = sky.radec(x, y)
    out = np.empty(x.shape + (2, 2))
    for k, (dx, dy) in enumerate(((h, 0.0), (0.0, h))):
        rp, dp = sky.radec(x + dx, y + dy)
        rm, dm = sky.radec(x - dx, y - dy)
        up, vp = _tangent_offsets(ra0, dec0, rp, dp)
        um, vm = _tangent_offsets(ra0, dec0, rm, dm)
        out[..., 0, k] = (up - um) / (2 * h)
        out[..., 1, k] = (vp - vm) / (2 * h)
    return out


def sky_rotation(sky, x, y):
    """Rotation alpha (radians) and flip of the pixel frame into the sky frame.

    Returns
    -------
    alpha : ndarray
        A pixel-frame direction at angle phi from +x points at angle
        phi + alpha from west towards north (phi -> -phi first where flipped).
    flip : ndarray of bool
        det J < 0: the image is mirrored (east to the right of north).
    """
    j = jacobian(sky, x, y)
    det = j[..., 0, 0] * j[..., 1, 1] - j[..., 0, 1] * j[..., 1, 0]
    flip = det < 0
    # nearest similarity of J (or of J diag(1, -1) when flipped)
    a = np.where(flip, j[..., 0, 0] - j[..., 1, 1], j[..., 0, 0] + j[..., 1, 1])
    b = np.where(flip, j[..., 1, 0] + j[..., 0, 1], j[..., 1, 0] - j[..., 0, 1])
    return np.arctan2(b, a), flip


def to_sky(g1, g2, alpha, flip):
    """Spin-2 pixel-frame components (g1, g2) in the sky frame (see the module doc)."""
    g2 = np.where(flip, -np.asarray(g2, dtype=float), g2)
    c, s = np.cos(2 * alpha), np.sin(2 * alpha)
    return c * g1 - s * g2, s * g1 + c * g2
