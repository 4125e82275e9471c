"""Every table column of the chain, defined once: name, dtype, unit, meaning.

Positions are 1-based FITS pixel coordinates (x along NAXIS1, the centre of
the first pixel is (1, 1)), as SExtractor's X_IMAGE and DS9.  Sizes are in
pixels unless the unit says otherwise; angles in degrees counter-clockwise
from +x; ellipticity component 1 is along the x/y axes, 2 along the
diagonals.

Tools create their output with :func:`empty` and write it with
:func:`ksb.fits.write_table`, which takes units and descriptions from here.
Columns that a step does not know (carried through from its input, as IMCAT
does) keep whatever unit the input had.
"""

from collections import namedtuple

import numpy as np

Column = namedtuple("Column", "name dtype unit doc")

F8, F4, I2, I4, I8 = "f8", "f4", "i2", "i4", "i8"

#: Columns shared by several tables (and the fallback for carried-through ones).
ID = Column("id", I8, "", "object number")
X = Column("x", F8, "pix", "x position, 1-based FITS pixel coordinates")
Y = Column("y", F8, "pix", "y position, 1-based FITS pixel coordinates")
FLAGS = Column("flags", I4, "", "bit mask, see ksb.flags / README")
MAG = Column("mag", F8, "mag", "magnitude, MAGZP - 2.5 log10(flux)")
FLUX = Column("flux", F8, "adu", "flux")
#: Sky position of x, y through the image's WCS (ksb.wcs); a table has them
#: when its image has a celestial WCS.
RA = Column("ra", F8, "deg", "right ascension (ICRS) of x, y through the image WCS")
DEC = Column("dec", F8, "deg", "declination (ICRS) of x, y through the image WCS")
SKY_POSITION = (RA, DEC)
COMMON = {c.name: c for c in (ID, X, Y, FLAGS, MAG, FLUX, RA, DEC)}


def _col(table, name):
    """A column defined by an earlier table, reused."""
    return next(c for c in TABLES[table] if c.name == name)


#: table name -> its columns, in order: the minimum a tool writes.  Each
#: column is defined once, where it first appears; later tables reuse it.
TABLES = {}

# ksb-findpeaks
TABLES["peaks"] = (
    ID,
    X,
    Y,
    Column("xpeak", I4, "pix", "integer pixel of the peak (x)"),
    Column("ypeak", I4, "pix", "integer pixel of the peak (y)"),
    Column("rg", F8, "pix", "object scale: sigma of the Gaussian weight for ksb-measure"),
    Column("nu", F8, "", "detection significance nu = peak / sigma_d"),
    Column("rf", F8, "pix", "filter radius (sigma of W_d's inner Gaussian) at the nu maximum"),
    Column("flux", F8, "adu", "rough flux, 15.29 fs rf^2 (exact for a circular Gaussian)"),
    FLAGS,
)

# ksb-measure
TABLES["shapes"] = (
    ID,
    X,
    Y,
    Column("xin", F8, "pix", "input (detection) position x, from PEAKS"),
    Column("yin", F8, "pix", "input (detection) position y, from PEAKS"),
    Column("rg", F8, "pix", "sigma of the Gaussian weight W(r) = exp(-r^2 / 2 rg^2)"),
    Column("nu", F8, "", "detection significance (from PEAKS, NaN if absent)"),
    Column("snr", F8, "", "weighted S/N (Erben et al. 2001, eq. (17))"),
    Column("flux", F8, "adu", "sky-subtracted flux in a circle of radius box_factor * rg"),
    MAG,
    Column("rh", F8, "pix", "half-light radius of that flux"),
    Column("e1", F8, "", "chi_1 = (Q11 - Q22) / (Q11 + Q22)"),
    Column("e2", F8, "", "chi_2 = 2 Q12 / (Q11 + Q22)"),
    Column("psm11", F8, "pix-2", "smear polarisability P^sm_11"),
    Column("psm12", F8, "pix-2", "smear polarisability P^sm_12"),
    Column("psm21", F8, "pix-2", "smear polarisability P^sm_21"),
    Column("psm22", F8, "pix-2", "smear polarisability P^sm_22"),
    Column("psh11", F8, "", "shear polarisability P^sh_11"),
    Column("psh12", F8, "", "shear polarisability P^sh_12"),
    Column("psh21", F8, "", "shear polarisability P^sh_21"),
    Column("psh22", F8, "", "shear polarisability P^sh_22"),
    Column("a2", F8, "pix2", "larger eigenvalue A^2 of Q / sum(I W), eq. (21)"),
    Column("b2", F8, "pix2", "smaller eigenvalue B^2 of Q_ij / sum(I W)"),
    Column("dpos", F8, "pix", "peak-to-centroid offset: IMCAT's |d| or the iterated shift"),
    Column("sky", F8, "adu", "local sky level subtracted"),
    Column("sigsky", F8, "adu", "sky noise sigma used for snr"),
    Column("niter", I4, "", "centroid iterations"),
    FLAGS,
)

# ksb-stuff; header keys G1, G2 (applied reduced shear), SEED, ROTATE (deg)
TABLES["catalogue"] = (
    ID,
    X,
    Y,
    Column("mag", F8, "mag", "apparent magnitude in the observed band (bulge + disk)"),
    Column("type", I4, "", ("Hubble type index into the configured types (0 = E, 1 = S0, 2 = Sab, "
        "3 = Sbc, 4 = Scd, 5 = Sdm/Irr by default)")),
    Column("hubble_t", F8, "", "de Vaucouleurs Hubble stage T of the type (E -6 ... Irr 10)"),
    Column("z", F8, "", "redshift"),
    Column("absmag", F8, "mag", ("absolute magnitude in the reference band as seen at the "
        "galaxy's inclination (Stuff's LF variable), for the configured H0")),
    Column("bt", F8, "", "bulge-to-total flux ratio in the observed band"),
    Column("incl", F8, "deg", "disk inclination (0 = face-on)"),
    Column("bulge_re", F8, "arcsec", ("bulge effective radius, semi-major axis, as rendered "
        "(sheared)")),
    Column("bulge_q", F8, "", "bulge axis ratio b/a, as rendered (sheared)"),
    Column("bulge_pa", F8, "deg", "bulge position angle, CCW from +x, as rendered (sheared)"),
    Column("disk_h", F8, "arcsec", ("disk exponential scale length, semi-major axis, as rendered "
        "(sheared)")),
    Column("disk_q", F8, "", "disk axis ratio b/a, as rendered (sheared)"),
    Column("disk_pa", F8, "deg", "disk position angle, CCW from +x, as rendered (sheared)"),
    Column("bulge_re0", F8, "arcsec", ("intrinsic (unsheared) bulge effective radius, semi-major "
        "axis")),
    Column("bulge_q0", F8, "", "intrinsic bulge axis ratio b/a"),
    Column("bulge_pa0", F8, "deg", "intrinsic bulge position angle, CCW from +x"),
    Column("disk_h0", F8, "arcsec", "intrinsic disk scale length, semi-major axis"),
    Column("disk_q0", F8, "", "intrinsic disk axis ratio b/a"),
    Column("disk_pa0", F8, "deg", "intrinsic disk position angle, CCW from +x"),
)

# SkyMaker's ASCII list (ksb.sim.skylist); galaxy columns NaN for stars
TABLES["skylist"] = (
    Column("id", I8, "", "line number of the object in the list (1-based, data lines only)"),
    Column("code", I4, "", ("SkyMaker object code: 100 = star, 200 = galaxy (de Vaucouleurs bulge "
        "+ exponential disk), 210 = galaxy with a Sersic bulge")),
    X,
    Y,
    _col("catalogue", "mag"),
    _col("catalogue", "bt"),
    Column("bulge_n", F8, "", "bulge Sersic index (4 for code 200)"),
    _col("catalogue", "bulge_re"),
    _col("catalogue", "bulge_q"),
    _col("catalogue", "bulge_pa"),
    _col("catalogue", "disk_h"),
    _col("catalogue", "disk_q"),
    _col("catalogue", "disk_pa"),
    _col("catalogue", "z"),
    _col("catalogue", "hubble_t"),
)

# ksb-psffit, HDU STARS: the stellar-locus candidates and the stars used
TABLES["stars"] = (
    ID,
    X,
    Y,
    MAG,
    FLUX,
    Column("rh", F8, "pix", "half-light radius (from SHAPES)"),
    Column("rg", F8, "pix", "weight scale of the star's own measurement (from SHAPES)"),
    Column("snr", F8, "", "S/N with the weight function (from SHAPES)"),
    Column("e1", F8, "", "chi*_1 measured at the star's own rg"),
    Column("e2", F8, "", "chi*_2 measured at the star's own rg"),
    Column("psm11", F8, "pix-2", "P*sm_11 at the star's own rg"),
    Column("psm12", F8, "pix-2", "P*sm_12"),
    Column("psm21", F8, "pix-2", "P*sm_21"),
    Column("psm22", F8, "pix-2", "P*sm_22"),
    Column("peak", F8, "adu", "highest sky-subtracted pixel within 2 px of the centroid"),
    Column("q1", F8, "pix2", "q*_1 = ((P*sm)^-1 chi*)_1, eq. (5)"),
    Column("q2", F8, "pix2", "q*_2 of (P*sm)^-1 chi*"),
    Column("q1fit", F8, "pix2", "q*_1(x, y) of the final polynomial at the star"),
    Column("q2fit", F8, "pix2", "q*_2(x, y) of the final polynomial at the star"),
    Column("dq1", F8, "pix2", "residual q1 - q1fit"),
    Column("dq2", F8, "pix2", "residual q2 - q2fit"),
    Column("e1cor", F8, "", "chi*_1 - (P*sm q*(x, y))_1: anisotropy-corrected"),
    Column("e2cor", F8, "", "chi*_2 - (P*sm q*(x, y))_2: anisotropy-corrected"),
    Column("nscale", I4, "", "filter scales at which the star entered the PSHPSM table"),
    Column("used", I2, "", "1 = used in the final q* fit, 0 = not"),
    FLAGS,
)

# ksb-psffit, HDU QPOLY: q*_a(x, y) = sum_ij c_a,ij u^i v^j,
# u = (x - XOFF) / XSCALE, v = (y - YOFF) / YSCALE (header keywords)
TABLES["qpoly"] = (
    Column("xpow", I4, "", "power i of u = (x - XOFF) / XSCALE"),
    Column("ypow", I4, "", "power j of v = (y - YOFF) / YSCALE"),
    Column("q1", F8, "pix2", "coefficient of u^i v^j in q*_1(x, y)"),
    Column("q2", F8, "pix2", "coefficient of u^i v^j in q*_2(x, y)"),
)

# ksb-psffit, HDU QPOLYRG: q* polynomials of the stars remeasured at each filter
# scale (for ksb-shear --q-scale rg, after Hoekstra et al. 1998)
TABLES["qpolyrg"] = (
    Column("rg", F8, "pix", "filter scale the stars were measured with"),
    _col("qpoly", "xpow"),
    _col("qpoly", "ypow"),
    Column("q1", F8, "pix2", "coefficient of u^i v^j in q*_1(x, y; rg)"),
    Column("q2", F8, "pix2", "coefficient of u^i v^j in q*_2(x, y; rg)"),
)

# ksb-psffit, HDU PSHPSM: the stars remeasured at each filter scale
TABLES["pshpsm"] = (
    Column("rg", F8, "pix", "filter scale: sigma of the Gaussian weight"),
    Column("pshpsm", F8, "pix2", "mean over stars of tr[P*sh] / tr[P*sm]"),
    Column("pshpsm_sig", F8, "pix2", "scatter (standard deviation) of tr[P*sh] / tr[P*sm]"),
    Column("pshpsm_err", F8, "pix2", "error of the mean, pshpsm_sig / sqrt(nstar)"),
    Column("nstar", I4, "", "stars without problems at this scale"),
)

# ksb-psffit, HDU PSFPIX: the pixel PSF model (ksb.psf.pixel), one row per term:
# P(x, y) = sum_rows image u^xpow v^ypow, u, v as for QPOLY (header keywords)
TABLES["psfpix"] = (
    _col("qpoly", "xpow"),
    _col("qpoly", "ypow"),
    Column("image", F8, "", "coefficient image of u^xpow v^ypow (PIXSIDE^2 pixels, centre "
           "at the middle pixel)"),
)

# ksb-psffit, HDU PIXSTARS: the stars offered to the pixel PSF fit
TABLES["pixstars"] = (
    ID,
    X,
    Y,
    Column("role", I2, "", "0 unusable (bad pixels), 1 fitted, 2 reserved for validation, "
           "3 rejected (chi^2 or shape outlier)"),
    Column("pixflux", F8, "adu", "flux fitted with the pixel model"),
    Column("pixdx", F8, "pix", "fitted centre minus the nearest pixel centre, x"),
    Column("pixdy", F8, "pix", "fitted centre minus the nearest pixel centre, y"),
    Column("pixchi2", F8, "", "reduced chi^2 of star - flux * model"),
    Column("e1star", F8, "", "weighted chi_1 of the star (Gaussian weight PIXWSIG)"),
    Column("e2star", F8, "", "weighted chi_2 of the star"),
    Column("e1model", F8, "", "weighted chi_1 of the model at the star"),
    Column("e2model", F8, "", "weighted chi_2 of the model at the star"),
    Column("tstar", F8, "pix2", "weighted size Tr Q / M00 of the star"),
    Column("tmodel", F8, "pix2", "weighted size Tr Q / M00 of the model at the star"),
)

# ksb-shear: one row per selected galaxy
TABLES["shear"] = (
    ID,
    X,
    Y,
    Column("rg", F8, "pix", "sigma of the Gaussian weight (from SHAPES)"),
    _col("stars", "snr"),
    MAG,
    _col("stars", "rh"),
    Column("e1", F8, "", "observed chi_1 (from SHAPES)"),
    Column("e2", F8, "", "observed chi_2 (from SHAPES)"),
    Column("q1", F8, "pix2", "PSF model q*_1(x, y) at the galaxy"),
    Column("q2", F8, "pix2", "PSF model q*_2(x, y) at the galaxy"),
    Column("e1_aniso", F8, "", "chi^aniso_1 = (chi - P^sm q*)_1"),
    Column("e2_aniso", F8, "", "chi^aniso_2 = (chi - P^sm q*)_2"),
    Column("pshpsm", F8, "pix2", "<tr P*sh / tr P*sm> interpolated to the galaxy's rg"),
    Column("pg11", F8, "", "P^g_11 = (P^sh - P^sm <tr P*sh / tr P*sm>)_11"),
    Column("pg12", F8, "", "P^g_12"),
    Column("pg21", F8, "", "P^g_21"),
    Column("pg22", F8, "", "P^g_22"),
    Column("pg", F8, "", "scalar P^g_s = tr(P^g) / 2"),
    Column("g1", F8, "", "tensor estimate ((P^g)^-1 chi^aniso)_1"),
    Column("g2", F8, "", "tensor estimate ((P^g)^-1 chi^aniso)_2"),
    Column("g1_scalar", F8, "", "scalar estimate chi^aniso_1 / P^g_s"),
    Column("g2_scalar", F8, "", "scalar estimate chi^aniso_2 / P^g_s"),
    Column("weight", F8, "", "U = 1 / sigma_g^2 of the tensor estimate (kNN in rg, S/N)"),
    Column("weight_scalar", F8, "", "U = 1 / sigma_g^2 of the scalar estimate"),
    FLAGS,
)

# ksb-shear --calibration metacal: one row per galaxy selected on the noshear image
TABLES["shear_mcal"] = (
    ID,
    X,
    Y,
    _col("shear", "rg"),
    _col("stars", "snr"),
    MAG,
    _col("stars", "rh"),
    Column("e1", F8, "", "chi_1 measured on the noshear metacalibration image"),
    Column("e2", F8, "", "chi_2 measured on the noshear metacalibration image"),
    Column("r11", F8, "", "the galaxy's shear response d chi_1 / d g1 (matched catalogues)"),
    Column("r12", F8, "", "d chi_1 / d g2"),
    Column("r21", F8, "", "d chi_2 / d g1"),
    Column("r22", F8, "", "d chi_2 / d g2"),
    Column("g1", F8, "", "(R^-1 chi)_1 with the field's total response R"),
    Column("g2", F8, "", "(R^-1 chi)_2"),
    Column("weight", F8, "", "weight of the calibrated mean (from the S/N)"),
    FLAGS,
)

#: ksb-shear's shears in the sky frame (images with a celestial WCS): the
#: pixel-frame g turned by the local WCS rotation (ksb.wcs.sky_rotation) to
#: the (west, north) axes; component 1 > 0 east-west, 2 > 0 along NW-SE.
SHEAR_SKY = (
    Column("g1_sky", F8, "", "tensor estimate g_1 in the sky frame (1: west-east, 2: NW-SE)"),
    Column("g2_sky", F8, "", "tensor estimate g_2 in the sky frame"),
    Column("g1_scalar_sky", F8, "", "scalar estimate g_1 in the sky frame"),
    Column("g2_scalar_sky", F8, "", "scalar estimate g_2 in the sky frame"),
)

# ksb-skymaker --truth: every object whose stamp touches the image
TABLES["truth"] = (
    Column("id", I8, "", "catalogue id (internal stars: numbered after the catalogue)"),
    Column("x", F8, "pix", "true position x (light centroid), 1-based FITS pixel coordinates"),
    Column("y", F8, "pix", "true position y (light centroid), 1-based FITS pixel coordinates"),
    Column("mag", F8, "mag", "true magnitude, MAGZP - 2.5 log10(flux)"),
    Column("flux", F8, "adu", "true total flux, before noise and saturation"),
    Column("is_star", "?", "", "true for stars (point sources)"),
)


#: columns a table gains when the image has a celestial WCS
EXTRA = {"shear": SHEAR_SKY}


def _defs(table):
    return {c.name: c for c in TABLES.get(table, ()) + EXTRA.get(table, ())}


def names(table):
    """The ordered column names of ``table``."""
    return [c.name for c in TABLES[table]]


def column(table, name):
    """The :class:`Column` called ``name`` in ``table`` (or a common one)."""
    defs = _defs(table)
    if name in defs:
        return defs[name]
    if name in COMMON:
        return COMMON[name]
    raise KeyError(f"column {name!r} is not defined for table {table!r}")


def dtype(table, names=None):
    """numpy dtype of ``table`` (all its columns, or ``names``)."""
    cols = TABLES[table] if names is None else [column(table, n) for n in names]
    return np.dtype([(c.name, c.dtype) for c in cols])


def empty(table, n, names=None):
    """A structured array of ``n`` rows; floats NaN, integers 0."""
    arr = np.zeros(n, dtype=dtype(table, names))
    for name in arr.dtype.names:
        if arr.dtype[name].kind == "f":
            arr[name] = np.nan
    return arr


def carry(out, inp, replace=(), skip=("x", "y")):
    """IMCAT's carry-through: a step's table keeps the columns of its input.

    Parameters
    ----------
    out : structured ndarray
        The step's own columns (first, as they are).
    inp : structured ndarray
        The input table, row for row with ``out``.
    replace : sequence of str
        Columns of ``out`` whose values come from ``inp`` where it has them
        (ksb-measure takes ``id`` and ``nu`` from PEAKS).
    skip : sequence of str
        Input columns not carried (positions the step has re-measured).

    Returns
    -------
    structured ndarray
        ``out``'s columns, then every column of ``inp`` that ``out`` lacks;
        ``flags`` of both ORed, so a bit set upstream stays visible.
    """
    have = inp.dtype.names
    for name in replace:
        if name in have:
            out[name] = inp[name]
    if "flags" in have and "flags" in out.dtype.names:
        out["flags"] |= inp["flags"].astype(out.dtype["flags"])
    extra = [n for n in have if n not in out.dtype.names and n not in skip]
    if not extra:
        return out
    merged = np.empty(len(out), dtype=out.dtype.descr + [(n, inp.dtype[n]) for n in extra])
    for name in out.dtype.names:
        merged[name] = out[name]
    for name in extra:
        merged[name] = inp[name]
    return merged


def all_units():
    """Every TUNIT string of the schema (for the check that astropy parses them)."""
    cols = [c for t in TABLES.values() for c in t] + list(COMMON.values())
    cols += [c for t in EXTRA.values() for c in t]
    return sorted({c.unit for c in cols if c.unit})


def help_columns(table):
    """The columns of ``table`` for --help: ``name [unit]``, in order."""
    return help_columns_of(TABLES[table])


def help_columns_of(cols):
    """``name [unit], ...`` of a sequence of :class:`Column`."""
    return ", ".join(f"{c.name} [{c.unit}]" if c.unit else c.name for c in cols)


def units(table, names):
    """TUNIT strings for the given column names ('' where unknown)."""
    return [_lookup(table, n).unit for n in names]


def docs(table, names):
    """Descriptions for the given column names ('' where unknown)."""
    return [_lookup(table, n).doc for n in names]


def _lookup(table, name):
    try:
        return column(table, name)
    except KeyError:
        return Column(name, None, "", "")
