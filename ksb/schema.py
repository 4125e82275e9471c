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


def _cols(*specs):
    return {c[0]: Column(*c) for c in specs}


#: Columns shared by several tables.
COMMON = _cols(
    ("id", I8, "", "object number"),
    ("x", F8, "pix", "x position, 1-based FITS pixel coordinates"),
    ("y", F8, "pix", "y position, 1-based FITS pixel coordinates"),
    ("flags", I4, "", "bit mask, see ksb.flags / README"),
    ("mag", F8, "mag", "magnitude, MAGZP - 2.5 log10(flux)"),
    ("flux", F8, "ADU", "flux"),
)

PEAKS = _cols(
    ("xpeak", I4, "pix", "integer pixel of the peak (x)"),
    ("ypeak", I4, "pix", "integer pixel of the peak (y)"),
    ("rg", F8, "pix", "object scale: sigma of the Gaussian weight for ksb-measure"),
    ("nu", F8, "", "detection significance nu = peak / sigma_d"),
    ("rf", F8, "pix", "filter radius (sigma of W_d's inner Gaussian) at the nu maximum"),
    ("flux", F8, "ADU", "rough flux, 15.29 fs rf^2 (exact for a circular Gaussian)"),
)

SHAPES = _cols(
    ("xin", F8, "pix", "input (detection) position x, from PEAKS"),
    ("yin", F8, "pix", "input (detection) position y, from PEAKS"),
    ("rg", F8, "pix", "sigma of the Gaussian weight W(r) = exp(-r^2 / 2 rg^2)"),
    ("nu", F8, "", "detection significance (from PEAKS, NaN if absent)"),
    ("snr", F8, "", "S/N with the weight function (Erben et al. eq. SNratio)"),
    ("flux", F8, "ADU", "sky-subtracted flux in a circle of radius box_factor * rg"),
    ("rh", F8, "pix", "half-light radius of that flux"),
    ("e1", F8, "", "chi_1 = (Q11 - Q22) / (Q11 + Q22)"),
    ("e2", F8, "", "chi_2 = 2 Q12 / (Q11 + Q22)"),
    ("psm11", F8, "pix-2", "smear polarisability P^sm_11"),
    ("psm12", F8, "pix-2", "smear polarisability P^sm_12"),
    ("psm21", F8, "pix-2", "smear polarisability P^sm_21"),
    ("psm22", F8, "pix-2", "smear polarisability P^sm_22"),
    ("psh11", F8, "", "shear polarisability P^sh_11"),
    ("psh12", F8, "", "shear polarisability P^sh_12"),
    ("psh21", F8, "", "shear polarisability P^sh_21"),
    ("psh22", F8, "", "shear polarisability P^sh_22"),
    ("a2", F8, "pix2", "larger eigenvalue A^2 of Q_ij / sum(I W) (eq. ellipseparameq)"),
    ("b2", F8, "pix2", "smaller eigenvalue B^2 of Q_ij / sum(I W)"),
    ("dpos", F8, "pix", "distance from input position to weighted centroid"),
    ("sky", F8, "ADU", "local sky level subtracted"),
    ("sigsky", F8, "ADU", "sky noise sigma used for snr"),
    ("niter", I4, "", "centroid iterations"),
)

CATALOGUE = _cols(
    ("mag", F8, "mag", "apparent magnitude in the observed band (bulge + disk)"),
    ("type", I4, "", ("Hubble type index into the configured types (0 = E, 1 = S0, "
     "2 = Sab, 3 = Sbc, 4 = Scd, 5 = Sdm/Irr by default)")),
    ("hubble_t", F8, "", "de Vaucouleurs Hubble stage T of the type (E -6 ... Irr 10)"),
    ("z", F8, "", "redshift"),
    ("absmag", F8, "mag", ("absolute magnitude in the reference band as seen at the "
                           "galaxy's inclination (Stuff's LF variable), for the configured H0")),
    ("bt", F8, "", "bulge-to-total flux ratio in the observed band"),
    ("incl", F8, "deg", "disk inclination (0 = face-on)"),
    ("bulge_re", F8, "arcsec", ("bulge effective radius, semi-major axis, as rendered "
     "(sheared)")),
    ("bulge_q", F8, "", "bulge axis ratio b/a, as rendered (sheared)"),
    ("bulge_pa", F8, "deg", "bulge position angle, CCW from +x, as rendered (sheared)"),
    ("disk_h", F8, "arcsec", ("disk exponential scale length, semi-major axis, as "
     "rendered (sheared)")),
    ("disk_q", F8, "", "disk axis ratio b/a, as rendered (sheared)"),
    ("disk_pa", F8, "deg", "disk position angle, CCW from +x, as rendered (sheared)"),
    ("bulge_re0", F8, "arcsec", ("intrinsic (unsheared) bulge effective radius, "
     "semi-major axis")),
    ("bulge_q0", F8, "", "intrinsic bulge axis ratio b/a"),
    ("bulge_pa0", F8, "deg", "intrinsic bulge position angle, CCW from +x"),
    ("disk_h0", F8, "arcsec", "intrinsic disk scale length, semi-major axis"),
    ("disk_q0", F8, "", "intrinsic disk axis ratio b/a"),
    ("disk_pa0", F8, "deg", "intrinsic disk position angle, CCW from +x"),
)

SKYLIST = _cols(
    ("id", I8, "", "line number of the object in the list (1-based, data lines only)"),
    ("code", I4, "", ("SkyMaker object code: 100 = star, 200 = galaxy (de Vaucouleurs "
     "bulge + exponential disk), 210 = galaxy with a Sersic bulge")),
    ("bulge_n", F8, "", "bulge Sersic index (4 for code 200)"),
)  # the bulge_ and disk_ columns are CATALOGUE's

#: ksb-psffit, HDU STARS: the stellar-locus candidates and the stars used
STARS = _cols(
    ("rg", F8, "pix", "weight scale of the star's own measurement (from SHAPES)"),
    ("snr", F8, "", "S/N with the weight function (from SHAPES)"),
    ("rh", F8, "pix", "half-light radius (from SHAPES)"),
    ("e1", F8, "", "chi*_1 measured at the star's own rg"),
    ("e2", F8, "", "chi*_2 measured at the star's own rg"),
    ("psm11", F8, "pix-2", "P*sm_11 at the star's own rg"),
    ("psm12", F8, "pix-2", "P*sm_12"),
    ("psm21", F8, "pix-2", "P*sm_21"),
    ("psm22", F8, "pix-2", "P*sm_22"),
    ("peak", F8, "ADU", "highest sky-subtracted pixel within 2 px of the centroid"),
    ("q1", F8, "pix2", "q*_1 of (P*sm)^-1 chi* (Erben et al. sect. shearestsec)"),
    ("q2", F8, "pix2", "q*_2 of (P*sm)^-1 chi*"),
    ("q1fit", F8, "pix2", "q*_1(x, y) of the final polynomial at the star"),
    ("q2fit", F8, "pix2", "q*_2(x, y) of the final polynomial at the star"),
    ("dq1", F8, "pix2", "residual q1 - q1fit"),
    ("dq2", F8, "pix2", "residual q2 - q2fit"),
    ("e1cor", F8, "", "chi*_1 - (P*sm q*(x, y))_1: anisotropy-corrected"),
    ("e2cor", F8, "", "chi*_2 - (P*sm q*(x, y))_2: anisotropy-corrected"),
    ("nscale", I4, "", "filter scales at which the star entered the PSHPSM table"),
    ("used", I2, "", "1 = used in the final q* fit, 0 = not"),
)

#: ksb-psffit, HDU QPOLY: q*_a(x, y) = sum_ij c_a,ij u^i v^j,
#: u = (x - XOFF) / XSCALE, v = (y - YOFF) / YSCALE (header keywords)
QPOLY = _cols(
    ("xpow", I4, "", "power i of u = (x - XOFF) / XSCALE"),
    ("ypow", I4, "", "power j of v = (y - YOFF) / YSCALE"),
    ("q1", F8, "pix2", "coefficient of u^i v^j in q*_1(x, y)"),
    ("q2", F8, "pix2", "coefficient of u^i v^j in q*_2(x, y)"),
)

#: ksb-psffit, HDU QPOLYRG: q* polynomials of the stars remeasured at each filter scale
#: (for ksb-shear --q-scale rg, after Hoekstra et al. 1998)
QPOLYRG = _cols(
    ("rg", F8, "pix", "filter scale the stars were measured with"),
    QPOLY["xpow"],
    QPOLY["ypow"],
    ("q1", F8, "pix2", "coefficient of u^i v^j in q*_1(x, y; rg)"),
    ("q2", F8, "pix2", "coefficient of u^i v^j in q*_2(x, y; rg)"),
)

#: ksb-psffit, HDU PSHPSM: the stars remeasured at each filter scale
PSHPSM = _cols(
    ("rg", F8, "pix", "filter scale: sigma of the Gaussian weight"),
    ("pshpsm", F8, "pix2", "mean over stars of tr[P*sh] / tr[P*sm]"),
    ("pshpsm_sig", F8, "pix2", "scatter (standard deviation) of tr[P*sh] / tr[P*sm]"),
    ("pshpsm_err", F8, "pix2", "error of the mean, pshpsm_sig / sqrt(nstar)"),
    ("nstar", I4, "", "stars without problems at this scale"),
)

#: ksb-shear: one row per selected galaxy
SHEAR = _cols(
    ("rg", F8, "pix", "sigma of the Gaussian weight (from SHAPES)"),
    ("snr", F8, "", "S/N with the weight function (from SHAPES)"),
    ("rh", F8, "pix", "half-light radius (from SHAPES)"),
    ("e1", F8, "", "observed chi_1 (from SHAPES)"),
    ("e2", F8, "", "observed chi_2 (from SHAPES)"),
    ("q1", F8, "pix2", "PSF model q*_1(x, y) at the galaxy"),
    ("q2", F8, "pix2", "PSF model q*_2(x, y) at the galaxy"),
    ("e1_aniso", F8, "", "chi^aniso_1 = (chi - P^sm q*)_1"),
    ("e2_aniso", F8, "", "chi^aniso_2 = (chi - P^sm q*)_2"),
    ("pshpsm", F8, "pix2", "<tr P*sh / tr P*sm> interpolated to the galaxy's rg"),
    ("pg11", F8, "", "P^g_11 = (P^sh - P^sm <tr P*sh / tr P*sm>)_11"),
    ("pg12", F8, "", "P^g_12"),
    ("pg21", F8, "", "P^g_21"),
    ("pg22", F8, "", "P^g_22"),
    ("pg", F8, "", "scalar P^g_s = tr(P^g) / 2"),
    ("g1", F8, "", "tensor estimate ((P^g)^-1 chi^aniso)_1"),
    ("g2", F8, "", "tensor estimate ((P^g)^-1 chi^aniso)_2"),
    ("g1_scalar", F8, "", "scalar estimate chi^aniso_1 / P^g_s"),
    ("g2_scalar", F8, "", "scalar estimate chi^aniso_2 / P^g_s"),
    ("weight", F8, "", "U = 1 / sigma_g^2 of the tensor estimate (kNN in rg, S/N)"),
    ("weight_scalar", F8, "", "U = 1 / sigma_g^2 of the scalar estimate"),
)

TRUTH = _cols(
    ("id", I8, "", "catalogue id (internal stars: numbered after the catalogue)"),
    ("x", F8, "pix", "true position x (light centroid), 1-based FITS pixel coordinates"),
    ("y", F8, "pix", "true position y (light centroid), 1-based FITS pixel coordinates"),
    ("mag", F8, "mag", "true magnitude, MAGZP - 2.5 log10(flux)"),
    ("flux", F8, "ADU", "true total flux, before noise and saturation"),
    ("is_star", "?", "", "true for stars (point sources)"),
)

#: table name -> ordered column list (the minimum a tool writes)
TABLES = {
    "peaks": ["id", "x", "y", "xpeak", "ypeak", "rg", "nu", "rf", "flux", "flags"],
    "shapes": [
        "id", "x", "y", "xin", "yin", "rg", "nu", "snr", "flux", "mag", "rh",
        "e1", "e2", "psm11", "psm12", "psm21", "psm22",
        "psh11", "psh12", "psh21", "psh22", "a2", "b2", "dpos", "sky", "sigsky",
        "niter", "flags",
    ],
    # ksb-stuff; header keys G1, G2 (applied reduced shear), SEED, ROTATE (deg)
    "catalogue": [
        "id", "x", "y", "mag", "type", "hubble_t", "z", "absmag", "bt", "incl",
        "bulge_re", "bulge_q", "bulge_pa", "disk_h", "disk_q", "disk_pa",
        "bulge_re0", "bulge_q0", "bulge_pa0", "disk_h0", "disk_q0", "disk_pa0",
    ],
    # SkyMaker's ASCII list (ksb.sim.skylist); galaxy columns NaN for stars
    "skylist": [
        "id", "code", "x", "y", "mag", "bt", "bulge_n", "bulge_re", "bulge_q", "bulge_pa",
        "disk_h", "disk_q", "disk_pa", "z", "hubble_t",
    ],
    # ksb-psffit HDUs STARS, QPOLY, QPOLYRG, PSHPSM; ksb-shear
    "stars": [
        "id", "x", "y", "mag", "flux", "rh", "rg", "snr", "e1", "e2",
        "psm11", "psm12", "psm21", "psm22", "peak", "q1", "q2", "q1fit", "q2fit",
        "dq1", "dq2", "e1cor", "e2cor", "nscale", "used", "flags",
    ],
    "qpoly": ["xpow", "ypow", "q1", "q2"],
    "qpolyrg": ["rg", "xpow", "ypow", "q1", "q2"],
    "pshpsm": ["rg", "pshpsm", "pshpsm_sig", "pshpsm_err", "nstar"],
    "shear": [
        "id", "x", "y", "rg", "snr", "mag", "rh", "e1", "e2", "q1", "q2",
        "e1_aniso", "e2_aniso", "pshpsm", "pg11", "pg12", "pg21", "pg22", "pg",
        "g1", "g2", "g1_scalar", "g2_scalar", "weight", "weight_scalar", "flags",
    ],
    # ksb-skymaker --truth: every object whose stamp touches the image
    "truth": ["id", "x", "y", "mag", "flux", "is_star"],
}

#: table name -> {column: Column} with the table's own definitions first
_DEFS = {
    "peaks": {**COMMON, **PEAKS},
    "shapes": {**COMMON, **SHAPES},
    "catalogue": {**COMMON, **CATALOGUE},
    "skylist": {**COMMON, **CATALOGUE, **SKYLIST},
    "stars": {**COMMON, **STARS},
    "qpoly": QPOLY,
    "qpolyrg": QPOLYRG,
    "pshpsm": PSHPSM,
    "shear": {**COMMON, **SHEAR},
    "truth": {**COMMON, **TRUTH},
}


def column(table, name):
    """The :class:`Column` called ``name`` in ``table`` (or a common one)."""
    defs = _DEFS.get(table, COMMON)
    if name in defs:
        return defs[name]
    if name in COMMON:
        return COMMON[name]
    raise KeyError(f"column {name!r} is not defined for table {table!r}")


def dtype(table, names=None):
    """numpy dtype of ``table`` (all its columns, or ``names``)."""
    names = TABLES[table] if names is None else names
    return np.dtype([(n, column(table, n).dtype) for n in names])


def empty(table, n, names=None):
    """A structured array of ``n`` rows; floats NaN, integers 0."""
    arr = np.zeros(n, dtype=dtype(table, names))
    for name in arr.dtype.names:
        if arr.dtype[name].kind == "f":
            arr[name] = np.nan
    return arr


def units(table, names):
    """TUNIT strings for the given column names ('' where unknown)."""
    out = []
    for n in names:
        try:
            out.append(column(table, n).unit)
        except KeyError:
            out.append("")
    return out


def docs(table, names):
    """Descriptions for the given column names ('' where unknown)."""
    out = []
    for n in names:
        try:
            out.append(column(table, n).doc)
        except KeyError:
            out.append("")
    return out
