"""SkyMaker's ASCII object list: read and write.

One object per line, fields separated by blanks; lines that are empty or
start with ``#`` are comments.  The first four fields are always
``code x y mag`` (x, y in 1-based FITS pixel coordinates, the centre of the
first pixel is (1, 1); mag in the image's magnitude system).  Then, by code
(SkyMaker's ``list.c``):

* ``100`` (star): nothing more.
* ``200`` (galaxy): ``bt bulge_re bulge_q bulge_pa disk_h disk_q disk_pa z T``
  -- bulge-to-total flux ratio; de Vaucouleurs bulge effective radius
  (arcsec, semi-major axis), axis ratio b/a, position angle (deg, CCW from
  +x); exponential disk scale length (arcsec, semi-major axis), axis ratio,
  position angle; redshift; de Vaucouleurs Hubble stage T.  Stuff writes
  this format (its catalogue columns 1-13).
* ``210``: as 200 with the bulge Sersic index after ``bt``.

Trailing fields may be missing; they take SkyMaker's defaults (bt = 1,
n = 4, sizes 1", axis ratios 1, position angles uniform in [-180, 180),
z = 0, T = 0).  SkyMaker draws the missing angles at random, so the reader
does too, from the generator it is given.  Raster objects (code 300/310) are
not supported and are an error.

The table returned by :func:`read_skymaker_list` has the ``skylist`` columns
of :mod:`ksb.schema`; galaxy columns are NaN for stars.
"""

import io

import numpy as np

from ksb import schema
from ksb.errors import InputError, KsbValueError
from ksb.fits import atomic_output

STAR, GALAXY, GALAXY_SERSIC = 100, 200, 210

#: the fields after ``code x y mag`` for each code, in file order
FIELDS = {
    STAR: (),
    GALAXY: ("bt", "bulge_re", "bulge_q", "bulge_pa", "disk_h", "disk_q", "disk_pa",
             "z", "hubble_t"),
    GALAXY_SERSIC: ("bt", "bulge_n", "bulge_re", "bulge_q", "bulge_pa", "disk_h",
                    "disk_q", "disk_pa", "z", "hubble_t"),
}

#: SkyMaker's values for missing trailing fields (None: uniform random angle)
DEFAULTS = {"bt": 1.0, "bulge_n": 4.0, "bulge_re": 1.0, "bulge_q": 1.0, "bulge_pa": None,
            "disk_h": 1.0, "disk_q": 1.0, "disk_pa": None, "z": 0.0, "hubble_t": 0.0}


def parse_skymaker_list(text, source="list", rng=None):
    """Parse the text of a SkyMaker list into a ``skylist`` table.

    Parameters
    ----------
    text : str
        The whole file.
    source : str
        Name used in error messages.
    rng : numpy.random.Generator, optional
        Draws the position angles that a line leaves out (SkyMaker draws them
        at random); default ``numpy.random.default_rng(0)``.

    Returns
    -------
    numpy structured array
        One row per object, in file order; columns ``schema.names('skylist')``.

    Raises
    ------
    InputError
        A line that is not ``code x y mag ...`` with numbers, an unknown or
        unsupported object code, or more fields than the code has.
    """
    rng = np.random.default_rng(0) if rng is None else rng
    rows = []
    for lineno, line in enumerate(text.splitlines(), 1):
        words = line.split()
        if not words or words[0].startswith("#"):
            continue
        try:
            code = int(words[0])
            values = [float(w) for w in words[1:]]
        except ValueError:
            raise InputError(f"line {lineno}: not a list of numbers: {line.strip()[:60]!r}",
                             source) from None
        if code not in FIELDS:
            what = "raster objects are not supported" if code in (300, 310) else \
                "unknown object code (100 = star, 200/210 = galaxy)"
            raise InputError(f"line {lineno}: code {code}: {what}", source)
        if len(values) < 3:
            raise InputError(f"line {lineno}: needs at least 'code x y mag'", source)
        if len(values) > 3 + len(FIELDS[code]) + 1:  # SkyMaker's own output adds one field
            raise InputError(f"line {lineno}: {len(values) + 1} fields is too many for "
                             f"code {code}", source)
        rows.append((lineno, code, values))

    out = schema.empty("skylist", len(rows))
    for i, (_, code, values) in enumerate(rows):
        out["id"][i] = i + 1
        out["code"][i] = code
        out["x"][i], out["y"][i], out["mag"][i] = values[:3]
        given = dict(zip(FIELDS[code], values[3:]))
        for name in FIELDS[code] or ():
            value = given.get(name, DEFAULTS[name])
            out[name][i] = rng.uniform(-180.0, 180.0) if value is None else value
        if code == GALAXY:
            out["bulge_n"][i] = 4.0
    return out


def read_skymaker_list(path, rng=None):
    """Read a SkyMaker ASCII list file (see the module docstring).

    Parameters
    ----------
    path : str
        The list file.
    rng : numpy.random.Generator, optional
        For position angles a line leaves out.

    Returns
    -------
    numpy structured array with the ``skylist`` columns.
    """
    try:
        with open(path, encoding="ascii", errors="strict") as f:
            text = f.read()
    except FileNotFoundError:
        raise InputError("no such file", path) from None
    except (OSError, UnicodeDecodeError) as exc:
        raise InputError(f"cannot read as an ASCII list ({exc.__class__.__name__})",
                         path) from None
    return parse_skymaker_list(text, source=path, rng=rng)


def format_skymaker_list(table, comments=()):
    """The text of a SkyMaker list for ``table``.

    Parameters
    ----------
    table : numpy structured array
        A ``catalogue`` table (every row is written as a code-200 galaxy; its
        ``hubble_t`` is written as T) or a ``skylist`` table (its ``code``
        decides the line format, so stars and Sersic bulges survive a round
        trip).
    comments : sequence of str
        Lines written first, each prefixed with ``# ``.

    Returns
    -------
    str
    """
    names = table.dtype.names
    n = len(table)
    codes = table["code"] if "code" in names else np.full(n, GALAXY)
    bad = ~np.isin(codes, list(FIELDS))
    if bad.any():
        raise KsbValueError(f"cannot write object code {codes[bad][0]} to a SkyMaker "
                            f"list (codes {', '.join(map(str, FIELDS))})", "code")
    buf = io.StringIO()
    for c in comments:
        buf.write(f"# {c}\n")
    # more digits than Stuff prints: sub-0.001" bulges at high z keep their size
    fmt = {"x": "%11.4f", "y": "%11.4f", "mag": "%8.4f", "bt": "%7.5f", "bulge_n": "%6.3f",
           "bulge_re": "%10.5f", "bulge_q": "%7.5f", "bulge_pa": "%+9.4f",
           "disk_h": "%10.5f", "disk_q": "%7.5f", "disk_pa": "%+9.4f", "z": "%8.5f",
           "hubble_t": "%+5.1f"}
    lines = [None] * n
    for code, extra in FIELDS.items():
        sel = np.flatnonzero(codes == code)
        if not len(sel):
            continue
        cols = ("x", "y", "mag", *extra)
        line = " ".join([f"{code:3d}"] + [fmt[c] for c in cols]) + "\n"
        data = np.column_stack([np.asarray(table[c], dtype=float)[sel] for c in cols])
        # one formatting call per code, then the lines go back to the input's order
        for i, text in zip(sel, ((line * len(sel)) % tuple(data.ravel())).splitlines(True)):
            lines[i] = text
    buf.writelines(lines)
    return buf.getvalue()


def write_skymaker_list(path, table, comments=()):
    """Write ``table`` as a SkyMaker list file, atomically.

    See :func:`format_skymaker_list` for ``table`` and ``comments``.
    """
    text = format_skymaker_list(table, comments)
    with atomic_output(path) as tmp, open(tmp, "w", encoding="ascii") as f:
        f.write(text)
