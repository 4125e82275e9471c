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
when an image has a WCS, never at tool start-up; the plain TAN WCS that
ksb-skymaker writes (ICRS, a linear CD or PC matrix, no distortion) is
evaluated here instead (:class:`TanWCS`, the equations of Calabretta &
Greisen 2002, which wcslib evaluates too; the same positions to ~1e-12
deg), because importing astropy takes ~0.6 s, more than most tools' work
on a 2048^2 field.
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


class TanWCS:
    """A plain gnomonic (TAN) WCS in ICRS, evaluated with numpy.

    The linear part (CRPIX, then the CD matrix, or PC times CDELT) gives
    the intermediate world coordinates (xi, eta) in degrees; the TAN
    projection gives the native spherical coordinates (phi, theta) and the
    rotation with the pole at (CRVAL1, CRVAL2) and LONPOLE = 180 the
    celestial ones (Calabretta & Greisen 2002, eqs. 3, 54 and 2).
    :meth:`from_header` returns None for anything else (distortions, other
    projections or frames, CROTA2, ...): astropy.wcs then does the work.
    """

    def __init__(self, crpix, crval, cd):
        self.crpix = np.asarray(crpix, dtype=float)
        self.crval = np.asarray(crval, dtype=float)
        self.cd = np.asarray(cd, dtype=float)

    @classmethod
    def from_header(cls, header):
        """The TanWCS of a header dict, or None when it is not a plain ICRS TAN WCS."""
        def get(key, default=None):
            value = header.get(key, default)
            return value if not isinstance(value, bool) else None

        if [str(get(f"CTYPE{i}", "")).strip().upper() for i in (1, 2)] != ["RA---TAN",
                                                                             "DEC--TAN"]:
            return None
        extra = re.compile(r"^(PV[12]_\d+|[AB]P?_ORDER|[AB]P?_\d+_\d+|[AB]_DMAX|CROTA2)$")
        if any(extra.match(k) for k in header):
            return None
        if str(get("RADESYS", get("RADECSYS", ""))).strip().upper() not in ("ICRS", ""):
            return None
        if get("RADESYS") is None and get("RADECSYS") is None and (
                get("EQUINOX") is not None or get("EPOCH") is not None):
            return None  # FK4/FK5 by the equinox
        if any(str(get(f"CUNIT{i}", "deg")).strip().lower() not in ("deg", "")
               for i in (1, 2)):
            return None
        if float(get("LONPOLE", 180.0)) != 180.0:
            return None
        try:
            crpix = [float(get(f"CRPIX{i}", 0.0)) for i in (1, 2)]
            crval = [float(get(f"CRVAL{i}", 0.0)) for i in (1, 2)]
            has_cd = any(f"CD{i}_{j}" in header for i in (1, 2) for j in (1, 2))
            if has_cd and any(f"PC{i}_{j}" in header for i in (1, 2) for j in (1, 2)):
                return None  # both: wcslib's precedence rules decide
            if has_cd:
                cd = [[float(get(f"CD{i}_{j}", 0.0)) for j in (1, 2)] for i in (1, 2)]
            else:
                cdelt = [float(get(f"CDELT{i}", 1.0)) for i in (1, 2)]
                cd = [[float(get(f"PC{i}_{j}", float(i == j))) * cdelt[i - 1]
                       for j in (1, 2)] for i in (1, 2)]
        except (TypeError, ValueError):
            return None
        cd = np.array(cd)
        if not (np.isfinite(crpix).all() and np.isfinite(crval).all()
                and np.isfinite(cd).all() and np.linalg.det(cd) != 0
                and abs(crval[1]) < 90.0):
            return None  # astropy says what is wrong (or handles the pole)
        return cls(crpix, crval, cd)

    def all_pix2world(self, x, y, origin):
        """RA, Dec (deg) of pixel positions (``origin`` 1: FITS), as astropy's method."""
        p = np.asarray(x, dtype=float) - (self.crpix[0] - 1.0 + origin)
        q = np.asarray(y, dtype=float) - (self.crpix[1] - 1.0 + origin)
        xi = self.cd[0, 0] * p + self.cd[0, 1] * q
        eta = self.cd[1, 0] * p + self.cd[1, 1] * q
        # TAN: phi = arg(-eta, xi), theta = atan(180 / (pi r)) with r in degrees
        r = np.hypot(xi, eta)
        phi = np.arctan2(xi, -eta)
        theta = np.arctan2(180.0 / np.pi, r)
        # native -> celestial: the native pole at (CRVAL1, CRVAL2), phi_p = 180 deg
        a0, d0 = np.radians(self.crval)
        dphi = phi - np.pi
        st, ct = np.sin(theta), np.cos(theta)
        ra = a0 + np.arctan2(-ct * np.sin(dphi),
                             st * np.cos(d0) - ct * np.sin(d0) * np.cos(dphi))
        dec = np.arcsin(np.clip(st * np.sin(d0) + ct * np.cos(d0) * np.cos(dphi), -1.0, 1.0))
        return np.degrees(ra), np.degrees(dec)


class SkyWCS:
    """A celestial WCS of an image: pixel (1-based) <-> ICRS RA/Dec (deg).

    Built by :func:`from_header`; wraps a :class:`TanWCS` or an
    ``astropy.wcs.WCS``.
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
    tan = TanWCS.from_header(header)
    if tan is not None:
        with np.errstate(invalid="ignore"):
            r, d = tan.all_pix2world([1.0], [1.0], 1)
        if np.isfinite(r).all() and np.isfinite(d).all():
            return SkyWCS(tan, None)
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
