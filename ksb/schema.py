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

F8, F4, I4, I8 = "f8", "f4", "i4", "i8"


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
    "peaks": ["id", "x", "y", "xpeak", "ypeak", "rg", "nu", "flags"],
    "shapes": [
        "id", "x", "y", "xin", "yin", "rg", "nu", "snr", "flux", "mag", "rh",
        "e1", "e2", "psm11", "psm12", "psm21", "psm22",
        "psh11", "psh12", "psh21", "psh22", "a2", "b2", "dpos", "sky", "sigsky",
        "niter", "flags",
    ],
    # ksb-skymaker --truth: every object whose stamp touches the image
    "truth": ["id", "x", "y", "mag", "flux", "is_star"],
}

#: table name -> {column: Column} with the table's own definitions first
_DEFS = {"peaks": {**COMMON, **PEAKS}, "shapes": {**COMMON, **SHAPES},
         "truth": {**COMMON, **TRUTH}}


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
