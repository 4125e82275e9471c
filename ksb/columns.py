"""Column mappings: other programs' catalogues as ksb-measure's PEAKS.

``--columns x=X_IMAGE,y=Y_IMAGE,rg=1.3296*FLUX_RADIUS`` says which column
of a table gives each of ksb's ``id``, ``x``, ``y``, ``rg`` and ``nu``,
optionally times a factor (``NAME``, ``FACTOR*NAME`` or ``NAME*FACTOR``;
names are matched without regard to case).  A mapping may start with a
preset and override parts of it: ``sextractor,x=XWIN_IMAGE,y=YWIN_IMAGE``.
The table's own columns are kept (in lower case: ``x_image``, ...) and
carried through to SHAPES.

The ``sextractor`` preset (SExtractor / Source Extractor FITS_1.0 or
FITS_LDAC catalogues, whose positions are 1-based FITS pixels as ours):
``id=NUMBER, x=X_IMAGE, y=Y_IMAGE, rg=1.3296*FLUX_RADIUS``.  The rg rule:
the KSB weight scale of Erben et al. (2001, sect. 4) is r_g = 1.107 a for
a Gaussian exp(-r^2 / a^2) (ksb-findpeaks gives the same), and that
Gaussian's half-light radius, which FLUX_RADIUS measures with the default
PHOT_FLUXFRAC = 0.5, is a sqrt(ln 2); so rg = 1.107 / sqrt(ln 2) *
FLUX_RADIUS = 1.3296 FLUX_RADIUS, exact for a circular Gaussian and close
for the near-Gaussian PSF-convolved faint galaxies that carry the shear
signal.  A vector FLUX_RADIUS (several PHOT_FLUXFRACs) gives its first
element.
"""

import re

import numpy as np

from .errors import InputError

#: 1.107 / sqrt(ln 2): rg per half-light radius of a circular Gaussian
RG_PER_RH = 1.107 / np.sqrt(np.log(2.0))

#: the columns a mapping can give, and their dtypes
TARGETS = {"id": "i8", "x": "f8", "y": "f8", "rg": "f8", "nu": "f8"}

#: a preset's mapping; a target in OPTIONAL is left out where the table lacks its column
PRESETS = {
    "sextractor": {"id": (1.0, "number"), "x": (1.0, "x_image"), "y": (1.0, "y_image"),
                   "rg": (float(RG_PER_RH), "flux_radius")},
}
OPTIONAL = {"sextractor": {"id"}}

_NAME = r"[A-Za-z_][A-Za-z0-9_.\-]*"
_NUMBER = r"[+-]?(?:\d+\.?\d*|\.\d+)(?:[eE][+-]?\d+)?"
_TERM = re.compile(rf"^\s*(?:(?P<f1>{_NUMBER})\s*\*\s*(?P<n1>{_NAME})|(?P<n2>{_NAME})\s*\*\s*"
                   rf"(?P<f2>{_NUMBER})|(?P<n3>{_NAME}))\s*$")


def parse(text, source="--columns"):
    """``"sextractor,x=XWIN_IMAGE"`` -> {target: (factor, column (lower case), optional)}.

    ``optional`` marks a preset's target that is skipped when the table has
    no such column (SExtractor's NUMBER is not always asked for).
    """
    out = {}
    for part in [p.strip() for p in str(text).split(",")]:
        if not part:
            continue
        if "=" not in part:
            if part.lower() not in PRESETS:
                raise InputError(f"{part!r} is neither a preset ({', '.join(PRESETS)}) nor "
                                 "TARGET=COLUMN", source)
            preset = part.lower()
            out.update({t: (f, c, t in OPTIONAL.get(preset, ()))
                        for t, (f, c) in PRESETS[preset].items()})
            continue
        target, _, expr = part.partition("=")
        target = target.strip().lower()
        if target not in TARGETS:
            raise InputError(f"cannot map {target!r}: the targets are "
                             f"{', '.join(TARGETS)}", source)
        m = _TERM.match(expr)
        if not m:
            raise InputError(f"{expr.strip()!r} is not COLUMN, FACTOR*COLUMN or COLUMN*FACTOR",
                             source)
        factor = float(m["f1"] or m["f2"] or 1.0)
        if not np.isfinite(factor) or factor == 0:
            raise InputError(f"the factor in {part!r} must be a finite non-zero number",
                             source)
        out[target] = (factor, (m["n1"] or m["n2"] or m["n3"]).lower(), False)
    if not out:
        raise InputError("is empty: give a preset or TARGET=COLUMN,...", source)
    return out


def apply(table, mapping, source="PEAKS"):
    """The table with the mapped columns set (added, or replacing ours).

    Parameters
    ----------
    table : structured ndarray
        Lower-case column names (as :func:`ksb.fits.read_table` gives).
    mapping : dict
        From :func:`parse`.
    source : str
        The table's file name, for errors.
    """
    names = table.dtype.names
    mapping = {t: (v + (False,))[:3] for t, v in mapping.items()}
    mapping = {t: v for t, v in mapping.items() if v[1] in names or not v[2]}
    missing = sorted({col for _, col, _ in mapping.values() if col not in names})
    if missing:
        raise InputError(f"table has no column {', '.join(repr(m) for m in missing)} for "
                         "--columns", source)
    values = {}
    for target, (factor, col, _) in mapping.items():
        v = np.asarray(table[col])
        if v.ndim > 1:  # a vector column (FLUX_RADIUS of several fractions): its first
            v = v.reshape(len(v), -1)[:, 0]
        if v.dtype.kind not in "iuf":
            raise InputError(f"column {col!r} is not numeric", source)
        if target == "id":
            if factor != 1.0 or v.dtype.kind == "f" and not np.all(v == np.round(v)):
                raise InputError(f"id must be an integer column, not {col!r} times "
                                 f"{factor:g}", source)
            values[target] = v.astype(np.int64)
        else:
            values[target] = v.astype(np.float64) * factor
    keep = [n for n in names if n not in values]
    dt = [(t, TARGETS[t]) for t in TARGETS if t in values]
    dt += [(n, table.dtype[n].base, table.dtype[n].shape) for n in keep]
    out = np.empty(len(table), dtype=dt)
    for t, v in values.items():
        out[t] = v
    for n in keep:
        out[n] = table[n]
    return out
