"""The PSF model file written by ksb-psffit and read by ksb-shear.

Layout (one FITS file, tables from :mod:`ksb.schema`)::

    HDU 0          empty primary
    HDU 1 STARS    the stellar-locus objects; ``used`` marks the stars of the
                   final fit.  Header: provenance, ORDER, NSTARS (kept),
                   the locus bounds and how they were chosen, the image
                   size, the q* normalisation, SIGQ1/SIGQ2, diagnostics.
    HDU 2 QPOLY    one row per term u^i v^j: xpow, ypow, q1, q2
                   (coefficients of q*_1 and q*_2); header ORDER and the
                   normalisation u = (x - XOFF) / XSCALE,
                   v = (y - YOFF) / YSCALE.
    HDU 3 PSHPSM   one row per filter scale: rg, pshpsm (mean of
                   tr[P*sh] / tr[P*sm]), pshpsm_sig, pshpsm_err, nstar.
    HDU 4 QPOLYRG  the q* polynomials of the same stars measured at each
                   filter scale: rg, xpow, ypow, q1, q2 (for ksb-shear
                   --q-scale rg; NaN where a scale had too few stars).
    HDU 5 PSFPIX   the pixel PSF model (:mod:`ksb.psf.pixel`), one row per
                   term u^xpow v^ypow with its coefficient image (PSFEx's
                   PSF_MASK layout); header PIXSIDE, PIXORDER, the same
                   u, v normalisation as QPOLY, and the diagnostics of the
                   fit and of the reserved stars (PIXDE1 PIXDE2 PIXDT ...).
    HDU 6 PIXSTARS the stars offered to the pixel fit: role (fitted,
                   reserved, rejected), fitted flux and centre, chi^2, and
                   the weighted ellipticity and size of star and model.

HDUs 5 and 6 are absent when the pixel model could not be fitted (too few
clean stars); :func:`read` then gives ``model.pixel = None``.

Keywords of the STARS header that ksb-shear uses: RHMAX (upper edge of
the locus: galaxies lie above it), MAGSAT (saturation magnitude, when the
star selection found one), IMNAXIS1 / IMNAXIS2 (the image size, for the
border cut).
"""

import numpy as np

from .. import schema
from ..errors import InputError
from ..fits import PIXCONV, read_table, write_table
from .model import Normalisation, PSFModel, PshPsmTable, poly_terms


def _f(v):
    return float(v) if v is not None and np.isfinite(v) else float("nan")


def model_cards(model, locus=None, info=None):
    """Header cards describing the model (for the STARS HDU)."""
    m = model.meta
    ny, nx = model.image_shape
    cards = [
        ("ORDER", int(model.order), "order of the q* polynomials"),
        ("NSTARS", int(m.get("nstars", 0)), "stars kept in the final q* fit"),
        ("SIGQ1", _f(model.sigma_q[0]), "sigma of q*_1 about the fit [pix2]"),
        ("SIGQ2", _f(model.sigma_q[1]), "sigma of q*_2 about the fit [pix2]"),
        ("IMNAXIS1", int(nx), "NAXIS1 of the image measured"),
        ("IMNAXIS2", int(ny), "NAXIS2 of the image measured"),
        ("XOFF", model.norm.xoff, "u = (x - XOFF) / XSCALE"),
        ("XSCALE", model.norm.xscale, "u = (x - XOFF) / XSCALE"),
        ("YOFF", model.norm.yoff, "v = (y - YOFF) / YSCALE"),
        ("YSCALE", model.norm.yscale, "v = (y - YOFF) / YSCALE"),
        ("RHLOCUS", _f(m.get("rh_centre")), "r_h at the centre of the stellar locus [pix]"),
        ("RHMIN", _f(m.get("rh_min")), "lower r_h edge of the stellar locus [pix]"),
        ("RHMAX", _f(m.get("rh_max")), "upper r_h edge; galaxies lie above [pix]"),
        ("MAGBRI", _f(m.get("mag_bright")), "bright magnitude limit of the stars"),
        ("MAGFNT", _f(m.get("mag_faint")), "faint magnitude limit of the stars"),
        ("MAGSAT", _f(m.get("mag_sat")), "faintest saturated star (nan: none found)"),
        ("SATLEVEL", _f(m.get("sat_level")), "saturation level used/estimated [ADU]"),
    ]
    if locus is not None:
        how = locus.how
        cards += [
            ("RHSRC", how.get("rh", ""), "how the r_h band was chosen"),
            ("MAGBSRC", how.get("mag_bright", ""), "how MAGBRI was chosen"),
            ("MAGFSRC", how.get("mag_faint", ""), "how MAGFNT was chosen"),
            ("SATSRC", how.get("saturation", ""), "where saturation came from"),
        ]
    if info is not None:
        cards += [
            ("NCAND", int(info["ncand"]), "objects inside the locus box"),
            ("NUSABLE", int(info["nusable"]), "clean, unsaturated locus objects"),
            ("NSATSTAR", int(info["nsat"]), "locus objects rejected as saturated"),
            ("NCLIP", int(info["nclip"]), "stars removed by the q* clipping"),
            ("E1STAR", _f(info["e_mean"][0]), "mean chi*_1 of the stars used"),
            ("E2STAR", _f(info["e_mean"][1]), "mean chi*_2 of the stars used"),
            ("E1COR", _f(info["ecor_mean"][0]), "mean corrected chi*_1 of the stars used"),
            ("E2COR", _f(info["ecor_mean"][1]), "mean corrected chi*_2 of the stars used"),
            ("E1CORERR", _f(info["ecor_err"][0]), "error of E1COR"),
            ("E2CORERR", _f(info["ecor_err"][1]), "error of E2COR"),
        ]
        for name, count in info["counts"].items():
            cards.append((f"NCUT{name[:4].upper()}", int(count),
                          f"objects removed by the '{name}' cut"))
    cards.append(PIXCONV)  # also in the primary header: XOFF, YOFF are 1-based pixels
    return cards


def qpoly_table(model):
    """The QPOLY table of ``model``."""
    t = schema.empty("qpoly", len(model.terms))
    t["xpow"] = [i for i, _ in model.terms]
    t["ypow"] = [j for _, j in model.terms]
    t["q1"] = model.coef[:, 0]
    t["q2"] = model.coef[:, 1]
    return t


def pshpsm_table(model):
    """The PSHPSM table of ``model``."""
    p = model.pshpsm
    t = schema.empty("pshpsm", len(p.rg))
    t["rg"], t["pshpsm"], t["pshpsm_sig"] = p.rg, p.mean, p.sigma
    t["pshpsm_err"], t["nstar"] = p.err, p.nstar
    return t


def qpolyrg_table(model):
    """The QPOLYRG table of ``model`` (one row per scale and term)."""
    s, nterm = len(model.q_scales), len(model.terms)
    t = schema.empty("qpolyrg", s * nterm)
    t["rg"] = np.repeat(model.q_scales, nterm)
    t["xpow"] = np.tile([i for i, _ in model.terms], s)
    t["ypow"] = np.tile([j for _, j in model.terms], s)
    t["q1"] = model.q_coef[:, :, 0].ravel()
    t["q2"] = model.q_coef[:, :, 1].ravel()
    return t


#: PSFPIX header keyword -> (key of PixelPSF.meta, comment)
PIXEL_CARDS = (
    ("NPIXFIT", "nfit", "stars fitted by the pixel PSF model"),
    ("NPIXRES", "nreserve", "stars reserved for validation (not fitted)"),
    ("NPIXREJ", "nreject", "stars rejected as chi^2 outliers"),
    ("PIXWSIG", "weight_sigma", "sigma of the weight of e, T diagnostics [pix]"),
    ("PIXDE1", "de1", "reserved stars: mean e1(model) - e1(star)"),
    ("PIXDE2", "de2", "reserved stars: mean e2(model) - e2(star)"),
    ("PIXDT", "dt", "reserved stars: mean (T(model) - T(star))/T(star)"),
    ("PIXSDE1", "sde1", "reserved stars: scatter of e1 residuals"),
    ("PIXSDE2", "sde2", "reserved stars: scatter of e2 residuals"),
    ("PIXSDT", "sdt", "reserved stars: scatter of dT/T"),
    ("PIXEDE1", "ede1", "error of PIXDE1"),
    ("PIXEDE2", "ede2", "error of PIXDE2"),
    ("PIXEDT", "edt", "error of PIXDT"),
    ("PIXCHI2", "chi2", "reserved stars: median reduced chi^2"),
    ("PIXSKYS", "sigma_sky", "sky sigma of the star stamps [ADU]"),
    ("PIXWING", "wing", "own-wing level in the sky annulus / flux [pix-2]"),
    ("WINGAMP", "wing_amp", "stars' wings beyond the model: A of A r^-alpha / flux"),
    ("WINGSLOP", "wing_slope", "stars' wings beyond the model: alpha of A r^-alpha"),
)


def psfpix_table(pixel):
    """The PSFPIX table of a :class:`ksb.psf.pixel.PixelPSF`."""
    side = pixel.side
    t = np.zeros(len(pixel.terms), dtype=[("xpow", "i4"), ("ypow", "i4"),
                                         ("image", "f8", (side, side))])
    t["xpow"] = [a for a, _ in pixel.terms]
    t["ypow"] = [b for _, b in pixel.terms]
    t["image"] = pixel.coef
    return t


def pixstars_table(rows, pf):
    """The PIXSTARS table: the stars offered to the pixel fit and how they fared."""
    t = schema.empty("pixstars", len(rows))
    t["id"], t["x"], t["y"] = rows["id"], rows["x"], rows["y"]
    t["role"] = pf.role
    t["pixflux"], t["pixdx"], t["pixdy"], t["pixchi2"] = pf.flux, pf.dx, pf.dy, pf.chi2
    t["e1star"], t["e2star"] = pf.e_star[:, 0], pf.e_star[:, 1]
    t["e1model"], t["e2model"] = pf.e_model[:, 0], pf.e_model[:, 1]
    t["tstar"], t["tmodel"] = pf.t_star, pf.t_model
    return t


def pixel_cards(pixel):
    """Header cards of the PSFPIX HDU."""
    norm, m = pixel.norm, pixel.meta
    cards = [("PIXSIDE", int(pixel.side), "side of the model images [pix]"),
             ("PIXORDER", int(pixel.order), "order of the polynomial of each pixel"),
             ("XOFF", norm.xoff, "u = (x - XOFF) / XSCALE"),
             ("XSCALE", norm.xscale, "u = (x - XOFF) / XSCALE"),
             ("YOFF", norm.yoff, "v = (y - YOFF) / YSCALE"),
             ("YSCALE", norm.yscale, "v = (y - YOFF) / YSCALE")]
    cards += [(key, _f(m.get(name)) if name not in ("nfit", "nreserve", "nreject")
               else int(m.get(name, 0)), text) for key, name, text in PIXEL_CARDS]
    cards.append(("COMMENT", ("PSF(x, y) = sum over rows of image u^xpow v^ypow, normalised "
                              "to unit sum; pixel response included; centre at the middle "
                              "pixel"), ""))
    return cards


def write(path, model, stars, cards=(), locus=None, info=None, pixstars=None):
    """Write the PSF model file (atomically).

    Parameters
    ----------
    path : str
    model : ksb.psf.model.PSFModel
    stars : structured ndarray, ``stars`` schema
    cards : list of (key, value, comment)
        Provenance (and other) cards for the STARS header.
    locus, info : optional
        From :func:`ksb.psf.fit.build`, recorded in the header.
    """
    # the file-level summary (order, stars kept, locus, mean star ellipticities)
    # in the STARS header and in the primary header, where a user looks first
    summary = model_cards(model, locus, info)
    head = list(cards) + summary
    if "KSBTOOL" not in {c[0].upper() for c in head}:  # the mark read() looks for
        head.insert(0, ("KSBTOOL", "ksb-psffit", "ksb tool that wrote this file"))
    norm = model.norm
    qcards = [("ORDER", int(model.order), "order of the q* polynomials"),
              ("XOFF", norm.xoff, "u = (x - XOFF) / XSCALE"),
              ("XSCALE", norm.xscale, "u = (x - XOFF) / XSCALE"),
              ("YOFF", norm.yoff, "v = (y - YOFF) / YSCALE"),
              ("YSCALE", norm.yscale, "v = (y - YOFF) / YSCALE"),
              ("COMMENT", "q*_a(x, y) = sum over rows of q_a u^xpow v^ypow [pix2]", "")]
    pcards = [("NSCALE", len(model.pshpsm.rg), "filter scales"),
              ("COMMENT", "mean over stars of tr[P*sh]/tr[P*sm] at each filter scale rg", "")]
    extra = [(qpoly_table(model), "QPOLY", qcards, "qpoly"),
             (pshpsm_table(model), "PSHPSM", pcards, "pshpsm")]
    if model.q_scales is not None:
        extra.append((qpolyrg_table(model), "QPOLYRG",
                      [("COMMENT", ("q* polynomials of the stars measured at each "
                                    "filter scale rg (same u, v as QPOLY)"), "")], "qpolyrg"))
    if model.pixel is not None:
        extra.append((psfpix_table(model.pixel), "PSFPIX", pixel_cards(model.pixel), "psfpix"))
        if pixstars is not None:
            extra.append((pixstars, "PIXSTARS", [], "pixstars"))
    write_table(path, stars, header=head, table_name="stars", extname="STARS",
                extra_hdus=extra, primary=summary)


def _key(header, key, path, cast=float, hdu="STARS"):
    if key not in header:
        raise InputError(f"PSF model header ({hdu}) has no {key} (not written by "
                         "ksb-psffit?)", path)
    value = header[key]
    try:
        if isinstance(value, (bool, str)):
            raise TypeError
        out = cast(value)
    except (TypeError, ValueError, OverflowError):
        raise InputError(f"PSF model header ({hdu}) {key} = {value!r} is not a number",
                         path) from None
    if not np.isfinite(out):
        raise InputError(f"PSF model header ({hdu}) {key} = {value!r} is not finite", path)
    return out


def _bad(path, hdu, problem):
    return InputError(f"not a PSF model as ksb-psffit writes it: HDU {hdu}: {problem}", path)


def _finite(table, cols, path, hdu, rows=None):
    for c in cols:
        v = np.asarray(table[c], dtype=float)
        bad = ~np.isfinite(v) if rows is None else rows & ~np.isfinite(v)
        if bad.any():
            i = int(np.argmax(bad))
            raise _bad(path, hdu, f"row {i + 1}: {c} = {v[i]:g} is not finite")


def _check_stars(stars, head, path):
    """The STARS HDU: written by ksb-psffit (KSBTOOL), its header cards valid."""
    tool = head.get("KSBTOOL")
    if tool != "ksb-psffit":
        raise _bad(path, "STARS", f"KSBTOOL is {tool!r}, not 'ksb-psffit'")
    order = _key(head, "ORDER", path, int)
    if not 0 <= order <= 6:
        raise _bad(path, "STARS", f"ORDER = {order} is not 0 ... 6")
    for key in ("IMNAXIS1", "IMNAXIS2"):
        if _key(head, key, path, int) < 1:
            raise _bad(path, "STARS", f"{key} = {head[key]} is not a positive image size")
    if not _key(head, "RHMAX", path) > 0:
        raise _bad(path, "STARS", f"RHMAX = {head['RHMAX']} is not a positive radius")
    for key in ("NSTARS",):
        if _key(head, key, path, int) < 0:
            raise _bad(path, "STARS", f"{key} = {head[key]} is negative")
    return order


def _check_qpoly(qpoly, qhead, order, path):
    """QPOLY: one row per term u^i v^j, i + j <= ORDER, each once; finite coefficients;
    the normalisation cards finite, the scales positive."""
    if _key(qhead, "ORDER", path, int, "QPOLY") != order:
        raise _bad(path, "QPOLY", f"ORDER = {qhead['ORDER']} differs from STARS' {order}")
    norm = [_key(qhead, k, path, float, "QPOLY") for k in ("XOFF", "XSCALE", "YOFF", "YSCALE")]
    if not (norm[1] > 0 and norm[3] > 0):
        raise _bad(path, "QPOLY", "XSCALE and YSCALE must be positive")
    _finite(qpoly, ("xpow", "ypow", "q1", "q2"), path, "QPOLY")
    terms = [(int(i), int(j)) for i, j in zip(qpoly["xpow"], qpoly["ypow"])]
    if sorted(terms) != sorted(poly_terms(order)):
        raise _bad(path, "QPOLY", f"its rows (xpow, ypow) are not the {len(poly_terms(order))} "
                   f"terms u^i v^j, i + j <= {order}, each once")
    return Normalisation(*norm), terms


def _check_pshpsm(pshpsm, path):
    """PSHPSM: rg positive and increasing, nstar >= 0, the mean finite where a scale
    has stars (NaN where none), sigma and error finite where it has two or more."""
    _finite(pshpsm, ("rg", "nstar"), path, "PSHPSM")
    rg = pshpsm["rg"].astype(float)
    nstar = pshpsm["nstar"].astype(float)
    if (rg <= 0).any():
        raise _bad(path, "PSHPSM", "rg must be positive")
    if (np.diff(rg) <= 0).any():
        raise _bad(path, "PSHPSM", "rg must increase from row to row")
    if (nstar < 0).any() or (nstar != np.round(nstar)).any():
        raise _bad(path, "PSHPSM", "nstar must be a count (integer >= 0)")
    _finite(pshpsm, ("pshpsm",), path, "PSHPSM", rows=nstar > 0)
    _finite(pshpsm, ("pshpsm_sig", "pshpsm_err"), path, "PSHPSM", rows=nstar > 1)
    if not (nstar > 0).any():
        raise _bad(path, "PSHPSM", "no filter scale has a star")


def _check_qpolyrg(qrg, terms, path):
    """QPOLYRG: for each scale rg the terms of QPOLY, each once; coefficients finite,
    or NaN for the whole of a scale that had too few stars."""
    _finite(qrg, ("rg", "xpow", "ypow"), path, "QPOLYRG")
    scales = np.unique(qrg["rg"].astype(float))
    want = sorted(terms)
    coef = np.column_stack([qrg["q1"], qrg["q2"]]).astype(float)
    for s in scales:
        rows = qrg["rg"].astype(float) == s
        got = sorted((int(i), int(j)) for i, j in zip(qrg["xpow"][rows], qrg["ypow"][rows]))
        if got != want:
            raise _bad(path, "QPOLYRG", f"the rows of rg = {s:g} are not QPOLY's terms, "
                       "each once")
        c = coef[rows]
        if not (np.isfinite(c).all() or np.isnan(c).all()):
            raise _bad(path, "QPOLYRG", f"the coefficients of rg = {s:g} are neither all "
                       "finite nor all NaN (a scale without enough stars)")
    return scales


def read(path):
    """Read a PSF model file, validating every HDU ksb-psffit writes.

    STARS (KSBTOOL = ksb-psffit; ORDER, IMNAXIS1/2, RHMAX, NSTARS valid), QPOLY
    (exactly the polynomial's terms, finite coefficients and normalisation),
    PSHPSM (rg increasing, the means finite wherever a scale has stars) and,
    when present, QPOLYRG (every scale with QPOLY's terms): a file that is not
    what ksb-psffit writes (rows reordered, NaN where a number belongs) is
    refused rather than giving a wrong shear without a word.

    Returns
    -------
    model : ksb.psf.model.PSFModel
    stars : structured ndarray
    header : dict (STARS header)

    Raises
    ------
    InputError
        Not a PSF model file, a part missing or not valid.
    """
    stars, head = read_table(path, ext="STARS", required=("x", "y", "used"))
    order = _check_stars(stars, head, path)
    qpoly, qhead = read_table(path, ext="QPOLY", required=("xpow", "ypow", "q1", "q2"),
                              nonempty=True)
    norm, terms = _check_qpoly(qpoly, qhead, order, path)
    pshpsm, _ = read_table(path, ext="PSHPSM", required=("rg", "pshpsm", "pshpsm_sig",
                                                          "pshpsm_err", "nstar"),
                           nonempty=True)
    _check_pshpsm(pshpsm, path)
    coef = np.column_stack([qpoly["q1"], qpoly["q2"]]).astype(float)
    table = PshPsmTable(rg=pshpsm["rg"].astype(float), mean=pshpsm["pshpsm"].astype(float),
                        sigma=pshpsm["pshpsm_sig"].astype(float),
                        err=pshpsm["pshpsm_err"].astype(float),
                        nstar=pshpsm["nstar"].astype(np.int32))
    shape = (_key(head, "IMNAXIS2", path, int), _key(head, "IMNAXIS1", path, int))
    meta = {}
    for key, name in (("RHMIN", "rh_min"), ("RHMAX", "rh_max"), ("RHLOCUS", "rh_centre"),
                      ("MAGBRI", "mag_bright"), ("MAGFNT", "mag_faint"),
                      ("MAGSAT", "mag_sat"), ("SATLEVEL", "sat_level"), ("NSTARS", "nstars")):
        try:
            meta[name] = float(head.get(key, "nan"))
        except (TypeError, ValueError):
            meta[name] = float("nan")
    sigma_q = np.array([float(head.get("SIGQ1", "nan")), float(head.get("SIGQ2", "nan"))])
    q_scales = q_coef = None
    try:
        qrg, _ = read_table(path, ext="QPOLYRG", required=("rg", "xpow", "ypow", "q1", "q2"))
    except InputError as exc:
        if "has no extension" not in exc.problem:
            raise
        qrg = None   # an older model without per-scale fits
    if qrg is not None and len(qrg):
        q_scales = _check_qpolyrg(qrg, terms, path)
        index = {t: k for k, t in enumerate(terms)}
        q_coef = np.full((len(q_scales), len(terms), 2), np.nan)
        si = np.searchsorted(q_scales, qrg["rg"].astype(float))
        k = np.array([index[(int(i), int(j))] for i, j in zip(qrg["xpow"], qrg["ypow"])])
        q_coef[si, k, 0], q_coef[si, k, 1] = qrg["q1"], qrg["q2"]
    model = PSFModel(order=order, terms=terms, coef=coef, norm=norm, pshpsm=table,
                     image_shape=shape, sigma_q=sigma_q, meta=meta, q_scales=q_scales,
                     q_coef=q_coef, pixel=read_pixel(path))
    return model, stars, head


def read_pixstars(path):
    """The stars of the pixel fit (HDU PIXSTARS), or None if the file has none."""
    try:
        tab, _ = read_table(path, ext="PIXSTARS",
                            required=("id", "x", "y", "role", "pixflux", "pixdx", "pixdy"))
    except InputError as exc:
        if "has no extension" not in exc.problem:
            raise
        return None
    return tab


def read_pixel(path):
    """The pixel PSF model of a PSF model file (HDU PSFPIX), or None if it has none."""
    from .pixel import PixelPSF

    try:
        tab, head = read_table(path, ext="PSFPIX", required=("xpow", "ypow", "image"),
                               nonempty=True, vectors=("image",))
    except InputError as exc:
        if "has no extension" not in exc.problem:
            raise   # a PSFPIX that is there but not valid is refused, not ignored
        return None
    coef = np.asarray(tab["image"], dtype=float)
    if coef.ndim != 3 or coef.shape[1] != coef.shape[2] or coef.shape[1] % 2 == 0:
        raise InputError(f"PSFPIX images have shape {coef.shape[1:]}, not odd squares", path)
    if not np.isfinite(coef).all():
        raise _bad(path, "PSFPIX", "its coefficient images are not finite")
    _finite(tab, ("xpow", "ypow"), path, "PSFPIX")
    terms = [(int(a), int(b)) for a, b in zip(tab["xpow"], tab["ypow"])]
    order = max(a + b for a, b in terms)
    if sorted(terms) != sorted(poly_terms(order)):
        raise _bad(path, "PSFPIX", "its rows (xpow, ypow) are not the terms u^i v^j, "
                   f"i + j <= {order}, each once")
    if "PIXSIDE" in head and _key(head, "PIXSIDE", path, int, "PSFPIX") != coef.shape[1]:
        raise _bad(path, "PSFPIX", f"PIXSIDE = {head['PIXSIDE']} is not the images' side "
                   f"{coef.shape[1]}")
    norm = Normalisation(*(_key(head, k, path, float, "PSFPIX")
                           for k in ("XOFF", "XSCALE", "YOFF", "YSCALE")))
    if not (norm.xscale > 0 and norm.yscale > 0):
        raise _bad(path, "PSFPIX", "XSCALE and YSCALE must be positive")
    meta = {}
    for key, name, _ in PIXEL_CARDS:
        try:
            meta[name] = float(head.get(key, "nan"))
        except (TypeError, ValueError):
            meta[name] = float("nan")
    return PixelPSF(coef=coef, terms=terms, norm=norm, meta=meta)
