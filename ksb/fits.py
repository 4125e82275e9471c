"""FITS input and output for every tool, with fitsio.

* Reading converts to native byte order (fitsio returns big-endian arrays)
  and turns every failure into an :class:`~ksb.errors.InputError` naming the
  file.  Input files are opened read-only and never modified.
* Writing goes to a temporary file in the output's directory, which is
  renamed onto the output only when complete: ``make`` never sees half a
  file, and a crash or Ctrl-C leaves nothing behind.
* Tables go in HDU 1 with lower-case column names and TUNIT from
  :mod:`ksb.schema`; headers carry the provenance of :mod:`ksb.provenance`.
"""

import contextlib
import os
import tempfile

import fitsio
import numpy as np

from . import flags, schema
from .errors import InputError

#: Header keywords read from images, and the option that overrides each.
IMAGE_KEYS = ("GAIN", "SATURATE", "MAGZP", "PIXSCALE")

#: The pixel convention, stated in every image and every table with positions.
PIXCONV = ("PIXCONV", "FITS", "x, y are 1-based; centre of first pixel = (1, 1)")


def _open(path):
    if not os.path.exists(path):
        raise InputError("no such file", path)
    if os.path.isdir(path):
        raise InputError("is a directory, not a FITS file", path)
    try:
        return fitsio.FITS(path, "r")
    except (OSError, ValueError) as exc:
        raise InputError(f"not a readable FITS file ({_short(exc)})", path) from None


def _short(exc):
    text = " ".join(str(exc).split())
    return text[:120] if text else type(exc).__name__


def native(arr):
    """Return ``arr`` in native byte order (a view when it already is)."""
    arr = np.asarray(arr)
    if arr.dtype.names:
        if all(arr.dtype[n].byteorder in "=|" for n in arr.dtype.names):
            return arr
        return arr.astype(arr.dtype.newbyteorder("="))
    if arr.dtype.byteorder in "=|":
        return arr
    return arr.astype(arr.dtype.newbyteorder("="))


def read_image(path, hdu=None):
    """Read a 2-D image.

    Parameters
    ----------
    path : str
        FITS file.
    hdu : int, optional
        HDU number; default: the first HDU holding a 2-D image.

    Returns
    -------
    data : ndarray, shape (NAXIS2, NAXIS1)
        float32 when the file's values fit it exactly (BITPIX -32, 8, 16),
        float64 otherwise.
        ``data[iy, ix]`` is the pixel at FITS (x, y) = (ix + 1, iy + 1).
    header : dict
        Header keywords of that HDU (upper case) -> value, plus ``HISTORY``
        as a list of strings.
    """
    with _open(path) as fits:
        if hdu is not None and hdu >= len(fits):
            raise InputError(f"has no HDU {hdu}", path)
        other = None
        for i in range(len(fits)) if hdu is None else [hdu]:
            h = fits[i]
            dims = h.get_dims() if h.get_exttype() == "IMAGE_HDU" else []
            if len(dims) == 2:
                try:
                    data = h.read()
                    hdr = h.read_header()
                except (OSError, ValueError) as exc:
                    raise InputError(f"cannot read image ({_short(exc)})", path) from None
                return _as_float(native(data)), header_dict(hdr)
            if dims and other is None:
                other = (i, len(dims))
        if other:
            raise InputError(f"HDU {other[0]} is a {other[1]}-D image; a 2-D image is needed",
                             path)
        raise InputError("holds no 2-D image", path)


def read_science_image(path):
    """:func:`read_image`, refusing an image with no finite pixel."""
    image, header = read_image(path)
    if not np.isfinite(image).any():
        raise InputError("image has no finite pixels", path)
    return image, header


def read_mask(path, shape):
    """A bad-pixel mask: a FITS image of ``shape``, non-zero = bad.

    Returns a boolean array; raises InputError naming the file otherwise.
    """
    if not os.path.exists(path):
        raise InputError("no such mask file", path)
    mask, _ = read_image(path)
    if mask.shape != tuple(shape):
        raise InputError(f"mask shape {mask.shape} differs from the image's {tuple(shape)}",
                         path)
    return mask != 0


def _as_float(data):
    if data.dtype == np.float32 or (data.dtype.kind in "iu" and data.dtype.itemsize <= 2):
        return data.astype(np.float32, copy=False)
    return data.astype(np.float64, copy=False)


def header_dict(hdr):
    """fitsio header -> {KEY: value}, with HISTORY collected as a list."""
    out = {"HISTORY": []}
    for rec in hdr.records():
        name = (rec.get("name") or "").upper()
        if name == "HISTORY":
            out["HISTORY"].append(str(rec.get("value", "")).rstrip())
        elif name and name not in ("COMMENT", "CONTINUE"):
            out[name] = rec.get("value")
    return out


def read_table(path, required=(), ext=None, nonempty=False):
    """Read a FITS binary table (HDU 1 by default, or the named extension).

    Parameters
    ----------
    path : str
        FITS file.
    required : sequence of str
        Columns that must exist (lower case).
    ext : int or str, optional
        HDU number or EXTNAME; default the first table HDU.
    nonempty : bool
        Raise InputError on a table with no rows.

    Returns
    -------
    table : structured ndarray, native byte order, lower-case names
    header : dict
    """
    with _open(path) as fits:
        hdu = None
        if ext is None:
            for h in fits:
                if h.get_exttype() in ("BINARY_TBL", "ASCII_TBL"):
                    hdu = h
                    break
        else:
            try:
                hdu = fits[ext]
            except (OSError, ValueError, KeyError, IndexError):
                raise InputError(f"has no extension {ext!r}", path) from None
            if hdu.get_exttype() not in ("BINARY_TBL", "ASCII_TBL"):
                raise InputError(f"extension {ext!r} is not a table", path)
        if hdu is None:
            raise InputError("holds no table (expected a FITS binary table in HDU 1)", path)
        try:
            nrows = hdu.get_nrows()
            data = hdu.read() if nrows else None
            hdr = hdu.read_header()
            colnames = hdu.get_colnames()
        except (OSError, ValueError) as exc:
            raise InputError(f"cannot read table ({_short(exc)})", path) from None
    if data is None:
        # fitsio cannot read zero rows: build the empty array from the header
        dt = []
        for i, name in enumerate(colnames, start=1):
            form = str(hdr.get(f"TFORM{i}", "D")).strip()
            dt.append((name, _tform_dtype(form)))
        data = np.zeros(0, dtype=dt)
    data = native(data)
    data.dtype.names = [n.lower() for n in data.dtype.names]
    missing = [c for c in required if c not in data.dtype.names]
    if missing:
        raise InputError(f"table has no column {', '.join(repr(m) for m in missing)}", path)
    if nonempty and len(data) == 0:
        raise InputError("table is empty", path)
    return data, header_dict(hdr)


def _tform_dtype(form):
    code = form.lstrip("0123456789")[:1].upper()
    return {"D": "f8", "E": "f4", "J": "i4", "K": "i8", "I": "i2", "L": "?", "B": "u1",
            "A": "S1"}.get(code, "f8")


@contextlib.contextmanager
def atomic_output(path):
    """Yield a temporary path in ``path``'s directory; rename it on success.

    On any exception (including KeyboardInterrupt) the temporary file is
    removed and ``path`` is left as it was.
    """
    path = os.fspath(path)
    directory = os.path.dirname(os.path.abspath(path))
    if not os.path.isdir(directory):
        raise InputError("output directory does not exist", path)
    fd, tmp = tempfile.mkstemp(prefix="." + os.path.basename(path) + ".", suffix=".tmp",
                               dir=directory)
    os.close(fd)
    os.unlink(tmp)  # fitsio wants to create the file itself
    try:
        yield tmp
        os.replace(tmp, path)
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)


def _write_header(hdu, header):
    """Write header cards: ``header`` is a list of (key, value, comment) or
    ("HISTORY", text, "") / ("COMMENT", text, "")."""
    for key, value, comment in header:
        key = key.upper()
        if key == "HISTORY":
            hdu.write_history(value)
        elif key == "COMMENT":
            hdu.write_comment(value)
        else:
            if isinstance(value, (np.floating, np.integer, np.bool_)):
                value = value.item()
            if isinstance(value, float) and not np.isfinite(value):
                value = str(value)
            hdu.write_key(key, value, comment=comment)


def write_table(path, table, header=(), table_name="", extname=None, extra_hdus=(),
                primary=()):
    """Write ``table`` to HDU 1 of a new FITS file, atomically.

    Parameters
    ----------
    path : str
        Output file (replaced if it exists).
    table : structured ndarray
        Column names are written in lower case.
    header : list of (key, value, comment)
        Cards for the table HDU (provenance, summary keywords).
    table_name : str
        Schema table name used for TUNIT and column descriptions.
    extname : str, optional
        EXTNAME of the table HDU.
    extra_hdus : sequence of (structured ndarray, extname, header, table_name)
        Further table HDUs (e.g. the PSF model's STARS, QPOLY, PSHPSM).
    primary : list of (key, value, comment)
        Cards for the (data-less) primary HDU, e.g. a file-level summary.
    """
    with atomic_output(path) as tmp:
        with fitsio.FITS(tmp, "rw", clobber=True) as fits:
            fits.write(None)  # empty primary
            _write_header(fits[0], primary)
            for arr, ext, hdr, tname in [(table, extname, header, table_name), *extra_hdus]:
                _write_table_hdu(fits, arr, ext, hdr, tname)


def _write_table_hdu(fits, table, extname, header, table_name):
    table = np.asarray(table)
    names = [n.lower() for n in table.dtype.names]
    arr = table.copy()
    arr.dtype.names = names
    unit = schema.units(table_name, names)
    fits.write_table(arr, units=unit, extname=extname)
    hdu = fits[-1]
    for i, doc in enumerate(schema.docs(table_name, names), start=1):
        if doc:
            hdu.write_key(f"TTYPE{i}", names[i - 1], comment=doc[:47])
    _write_header(hdu, list(header) + _convention_cards(names, header))


def _convention_cards(names, header):
    """The cards every table with positions or flags states: PIXCONV, FLAGnn."""
    given = {card[0].upper() for card in header}
    cards = []
    if "x" in names and "PIXCONV" not in given:
        cards.append(PIXCONV)
    if "flags" in names:
        cards += [card for card in flags.header_cards() if card[0] not in given]
    return cards


def write_image(path, data, header=()):
    """Write a 2-D float32 image to the primary HDU, atomically."""
    data = np.asarray(data, dtype=np.float32)
    header = list(header)
    if "PIXCONV" not in {card[0].upper() for card in header}:
        header.append(PIXCONV)
    with atomic_output(path) as tmp:
        with fitsio.FITS(tmp, "rw", clobber=True) as fits:
            fits.write(data)
            _write_header(fits[0], header)


def image_meta(header, overrides=None, defaults=None):
    """GAIN, SATURATE, MAGZP, PIXSCALE from the header, options winning.

    Parameters
    ----------
    header : dict
        From :func:`read_image`.
    overrides : dict, optional
        ``{"gain": 36.0, ...}`` values given by the user; ``None`` = not given.
    defaults : dict, optional
        Values used when neither the option nor the header gives one.

    Returns
    -------
    dict with lower-case keys ``gain``, ``saturate``, ``magzp``, ``pixscale``
    (``None`` where unknown).
    """
    overrides = overrides or {}
    defaults = defaults or {}
    out = {}
    for key in IMAGE_KEYS:
        low = key.lower()
        value = overrides.get(low)
        if value is None:
            value = header.get(key)
            try:
                value = None if value is None else float(value)
            except (TypeError, ValueError):
                value = None
        if value is None:
            value = defaults.get(low)
        out[low] = value
    return out
