"""FITS input and output for every tool, with fitsio.

* **Which HDU.**  Every input may be written ``FILE[EXT]`` as CFITSIO and
  astropy users write it: ``field.fits[2]`` is HDU 2 (0 = primary),
  ``field.fits[CCD2]`` or ``field.fits[SCI,2]`` the extension of that
  EXTNAME (and EXTVER), matched without regard to case.  A name that exists
  as a file is taken as it is, brackets and all.  Without ``[EXT]``, an
  image is the first HDU holding a 2-D image (or the one ``hdu`` names:
  the tools' ``--hdu``), a table the ``LDAC_OBJECTS`` extension of a
  SExtractor FITS_LDAC catalogue, else the first table HDU.
* **Camera headers.**  An image extension with ``INHERIT = T`` also gets
  the primary header's keywords (its own win), as multi-extension camera
  files store GAIN, MAGZP ... once.
* Reading converts to native byte order (fitsio returns big-endian arrays)
  and turns every failure into an :class:`~ksb.errors.InputError` naming the
  file.  Input files are opened read-only and never modified.
* Writing goes to a temporary file in the output's directory, which is
  renamed onto the output only when complete: ``make`` never sees half a
  file, and a crash or Ctrl-C leaves nothing behind (a ``kill -9`` leaves
  the temporary file, which the next run in that directory removes:
  :mod:`ksb.outputs`).
* Tables: lower-case column names, TUNIT (units astropy parses) and the
  column descriptions as TCOMMn from :mod:`ksb.schema`, an EXTNAME on every
  table HDU, the provenance of :mod:`ksb.provenance` in the header.
  Header values that are not finite are left out (a reader gets "no such
  key", not the string 'nan'); strings longer than a card continue on
  CONTINUE cards with ``LONGSTRN`` declared; every HDU gets CHECKSUM and
  DATASUM.
"""

import os
import re

import fitsio
import numpy as np

from . import flags, schema
from .errors import InputError
from .outputs import atomic_output

#: Header keywords read from images, and the option that overrides each.
IMAGE_KEYS = ("GAIN", "SATURATE", "MAGZP", "PIXSCALE")

#: The pixel convention, stated in every image and every table with positions
#: (short enough for one card: no CONTINUE).
PIXCONV = ("PIXCONV", "FITS", "x, y 1-based; first pixel centre = (1, 1)")

#: EXTNAME of the object table of a SExtractor FITS_LDAC catalogue.
LDAC_OBJECTS = "LDAC_OBJECTS"

_TABLES = ("BINARY_TBL", "ASCII_TBL")
#: keywords of the primary header that an INHERIT = T extension does not take
_STRUCTURE = re.compile(r"^(SIMPLE|BITPIX|NAXIS\d*|EXTEND|PCOUNT|GCOUNT|XTENSION|EXTNAME|"
                        r"EXTVER|INHERIT|CHECKSUM|DATASUM|BSCALE|BZERO|BLANK)$")
_SPEC = re.compile(r"^(?P<path>.+)\[(?P<ext>[^\[\]]*)\]$")
_EXTNAME = re.compile(r"^[A-Za-z_][A-Za-z0-9_.\-]*$")


# -- which file, which HDU -------------------------------------------------------------

def parse_ext(text, source=None):
    """An extension given as text -> HDU number, EXTNAME, or (EXTNAME, EXTVER).

    ``"2"`` -> 2; ``"sci"`` -> ``"SCI"``; ``"SCI,2"`` -> ``("SCI", 2)``;
    an int or None is returned as it is.  Raises InputError naming
    ``source`` otherwise.
    """
    if text is None or isinstance(text, (int, np.integer)) and not isinstance(text, bool):
        if text is not None and text < 0:
            raise InputError(f"HDU number {text} is negative", source)
        return None if text is None else int(text)
    raw = str(text).strip()
    if re.fullmatch(r"\+?\d+", raw):
        return int(raw)
    name, comma, ver = raw.partition(",")
    name, ver = name.strip(), ver.strip()
    if not _EXTNAME.match(name) or (comma and not re.fullmatch(r"\d+", ver)):
        raise InputError(f"cannot read the extension [{raw}]: write [N] (HDU number, "
                         "0 = primary), [EXTNAME] or [EXTNAME,EXTVER]", source)
    return (name.upper(), int(ver)) if comma else name.upper()


def split_spec(spec):
    """``"file.fits[2]"`` -> ``("file.fits", 2)``; ``"file.fits"`` -> ``(.., None)``.

    A path that exists as given is a file name even if it ends in brackets.
    See :func:`parse_ext` for the forms of the extension.
    """
    spec = os.fspath(spec)
    if not spec.endswith("]") or os.path.exists(spec):
        return spec, None
    m = _SPEC.match(spec)
    if not m or ("[" in m["path"] and not os.path.exists(m["path"])):
        raise InputError("cannot read the extension: write FILE[N] or FILE[EXTNAME] (one "
                         "extension; CFITSIO's filters are not understood)", spec)
    return m["path"], parse_ext(m["ext"], spec)


def _open(path):
    if not os.path.exists(path):
        raise InputError("no such file", path)
    if os.path.isdir(path):
        raise InputError("is a directory, not a FITS file", path)
    if not os.path.isfile(path):
        raise InputError("is not a regular file (a device, pipe or socket), not a FITS file",
                         path)
    try:
        return fitsio.FITS(path, "r")
    except (OSError, ValueError) as exc:
        raise InputError(f"not a readable FITS file ({_short(exc)})", path) from None


def _short(exc):
    text = " ".join(str(exc).split())
    return text[:120] if text else type(exc).__name__


def _names(fits):
    return ", ".join(f"{i}" + (f" {h.get_extname()}" if h.get_extname() else "")
                     for i, h in enumerate(fits))


def _find_hdu(fits, ext, spec):
    """Index of the HDU ``ext`` (number, EXTNAME or (EXTNAME, EXTVER)) in ``fits``."""
    if isinstance(ext, int):
        if ext >= len(fits):
            raise InputError(f"has no HDU {ext} (HDUs: {_names(fits)})", spec)
        return ext
    name, ver = ext if isinstance(ext, tuple) else (ext, None)
    for i, h in enumerate(fits):
        if h.get_extname().strip().upper() == name and (ver is None or h.get_extver() == ver):
            return i
    want = name if ver is None else f"{name},{ver}"
    raise InputError(f"has no extension {want!r} (HDUs: {_names(fits)})", spec)


def native(arr):
    """Return ``arr`` in native byte order (a view when it already is)."""
    arr = np.asarray(arr)
    if arr.dtype.names:
        if all(arr.dtype[n].byteorder in "=|" and arr.dtype[n].base.byteorder in "=|"
               for n in arr.dtype.names):
            return arr
        return arr.astype(_native_dtype(arr.dtype))
    if arr.dtype.byteorder in "=|":
        return arr
    return arr.astype(arr.dtype.newbyteorder("="))


def _native_dtype(dt):
    return np.dtype([(n, dt[n].base.newbyteorder("="), dt[n].shape) for n in dt.names])


# -- images -----------------------------------------------------------------------------

def read_image(path, hdu=None, raw=False):
    """Read a 2-D image.

    Parameters
    ----------
    path : str
        FITS file, optionally ``FILE[EXT]``.
    hdu : int or str, optional
        HDU number or EXTNAME when ``path`` gives none; default: the first
        HDU holding a 2-D image.
    raw : bool
        Return the pixel values in the file's own type (a flag map) instead
        of float32/float64.

    Returns
    -------
    data : ndarray, shape (NAXIS2, NAXIS1)
        float32 when the file's values fit it exactly (BITPIX -32, 8, 16),
        float64 otherwise.
        ``data[iy, ix]`` is the pixel at FITS (x, y) = (ix + 1, iy + 1).
    header : dict
        Header keywords of that HDU (upper case) -> value, plus ``HISTORY``
        as a list of strings (with the primary header's under INHERIT = T).
    """
    spec = os.fspath(path)
    path, ext = split_spec(spec)
    if ext is None:
        ext = parse_ext(hdu, "--hdu")
    with _open(path) as fits:
        return _read_image_hdu(fits, _image_hdu(fits, ext, spec), spec, raw)


def image_shape(path, hdu=None):
    """(NAXIS2, NAXIS1) of the image :func:`read_image` would read, from the
    header alone (no pixel is read): for memory estimates before the work."""
    spec = os.fspath(path)
    path, ext = split_spec(spec)
    if ext is None:
        ext = parse_ext(hdu, "--hdu")
    with _open(path) as fits:
        dims = fits[_image_hdu(fits, ext, spec)].get_dims()
    return int(dims[0]), int(dims[1])


def _image_hdu(fits, ext, spec):
    """Index of the 2-D image HDU: ``ext``, or the first one."""
    if ext is not None:
        i = _find_hdu(fits, ext, spec)
        h = fits[i]
        dims = h.get_dims() if h.get_exttype() == "IMAGE_HDU" else None
        if dims is None:
            raise InputError(f"HDU {i} is a table, not an image", spec)
        if len(dims) != 2:
            raise InputError(f"HDU {i} is a {len(dims)}-D image; a 2-D image is needed"
                             if dims else f"HDU {i} holds no image data", spec)
        return i
    other = None
    for i in range(len(fits)):
        h = fits[i]
        dims = h.get_dims() if h.get_exttype() == "IMAGE_HDU" else []
        if len(dims) == 2:
            return i
        if dims and other is None:
            other = (i, len(dims))
    if other:
        raise InputError(f"HDU {other[0]} is a {other[1]}-D image; a 2-D image is needed",
                         spec)
    raise InputError("holds no 2-D image", spec)


def table_rows(path, ext=None):
    """The number of rows of the table :func:`read_table` would read (header only)."""
    spec = os.fspath(path)
    path, given = split_spec(spec)
    ext = given if given is not None else parse_ext(ext, spec)
    with _open(path) as fits:
        return _table_hdu(fits, ext, spec).get_nrows()


def _table_hdu(fits, ext, spec):
    if ext is None:
        tables = [h for h in fits if h.get_exttype() in _TABLES]
        ldac = [h for h in tables if h.get_extname().strip().upper() == LDAC_OBJECTS]
        hdu = (ldac or tables or [None])[0]
        if hdu is None:
            raise InputError("holds no table (expected a FITS binary table in HDU 1)", spec)
        return hdu
    hdu = fits[_find_hdu(fits, ext, spec)]
    if hdu.get_exttype() not in _TABLES:
        raise InputError(f"extension {_ext_text(ext)} is not a table", spec)
    return hdu


def _read_image_hdu(fits, i, spec, raw):
    h = fits[i]
    try:
        data = h.read()
        hdr = header_dict(h.read_header())
        if i > 0 and hdr.get("INHERIT") is True:
            primary = header_dict(fits[0].read_header())
            hdr = {**{k: v for k, v in primary.items() if not _STRUCTURE.match(k)}, **hdr,
                   "HISTORY": primary["HISTORY"] + hdr["HISTORY"]}
    except (OSError, ValueError) as exc:
        raise InputError(f"cannot read image ({_short(exc)})", spec) from None
    data = native(data)
    return (data if raw else _as_float(data)), hdr


#: the largest pixel value (in magnitude) an image may hold: beyond it the
#: float32 arithmetic of the FFTs and tables overflows (NaN = a bad pixel)
PIXEL_MAX = 1e30
#: the smallest image side: a peak needs its 3 x 3 neighbourhood
MIN_SIDE = 3


def check_science_image(image, source="image"):
    """Raise InputError naming ``source`` unless ``image`` is a usable science
    image: at least MIN_SIDE pixels a side, some finite pixel, none beyond
    +-PIXEL_MAX."""
    ny, nx = image.shape
    if min(ny, nx) < MIN_SIDE:
        raise InputError(f"image is {nx} x {ny} pixels: too small (at least {MIN_SIDE} x "
                         f"{MIN_SIDE})", source)
    finite = np.isfinite(image)
    if not finite.any():
        raise InputError("image has no finite pixels", source)
    peak = float(np.max(np.abs(image[finite])))
    if peak > PIXEL_MAX:
        raise InputError(f"pixel values reach {peak:.3g}: beyond the {PIXEL_MAX:g} ksb's "
                         "float32 arithmetic carries (a corrupted image? set bad pixels to "
                         "NaN)", source)


def read_science_image(path, hdu=None):
    """:func:`read_image`, checked by :func:`check_science_image`."""
    image, header = read_image(path, hdu)
    check_science_image(image, path)
    return image, header


def _same_shape(data, shape, path, what):
    if data.shape != tuple(shape):
        raise InputError(f"{what} shape {data.shape} differs from the image's "
                         f"{tuple(shape)}", path)


def read_mask(path, shape, hdu=None):
    """A bad-pixel mask: a FITS image of ``shape``, non-zero = bad.

    Returns a boolean array; raises InputError naming the file otherwise.
    """
    mask, _ = read_image(path, hdu)
    return check_mask(mask, shape, path)


def read_weight(path, shape, hdu=None):
    """A weight map: inverse variance per pixel (ADU^-2), 0 = bad pixel.

    See :func:`check_weight`.

    Returns
    -------
    ndarray float64 (ny, nx)
    """
    w, _ = read_image(path, hdu)
    return check_weight(w, shape, path)


def check_weight(weight, shape, source="weight"):
    """A weight map as float64, validated: NaN weights count as 0; negative or
    infinite weights, a shape that is not the image's or a map that is 0
    everywhere raise InputError naming ``source``."""
    w = np.asarray(weight, dtype=np.float64)
    _same_shape(w, shape, source, "weight map")
    w = np.where(np.isnan(w), 0.0, w)
    if np.isinf(w).any():
        raise InputError("weight map has infinite values (an inverse variance is finite)",
                         source)
    if (w < 0).any():
        raise InputError("weight map has negative values (it must be an inverse variance, "
                         ">= 0)", source)
    if not (w > 0).any():
        raise InputError("weight map is zero everywhere", source)
    return w


def read_flag_map(path, shape, bits=None, hdu=None):
    """A flag map (integer image, as SExtractor's FLAG_IMAGE) -> bad-pixel mask.

    See :func:`flag_mask`.
    """
    flag, _ = read_image(path, hdu, raw=True)
    return flag_mask(flag, shape, bits, path)


def flag_mask(flag, shape, bits=None, source="flag map"):
    """Bad pixels of a flag map: ``flag & bits`` non-zero (``bits`` None: any
    non-zero flag).  Raises InputError for values that are not integers or
    a shape that is not the image's."""
    flag = np.asarray(flag)
    _same_shape(flag, shape, source, "flag map")
    if flag.dtype.kind == "f":
        if not (np.isfinite(flag).all() and (flag == np.round(flag)).all()):
            raise InputError("flag map must hold integers (BITPIX 8, 16, 32 or 64)", source)
    elif flag.dtype.kind not in "iub":
        raise InputError("flag map must hold integers (BITPIX 8, 16, 32 or 64)", source)
    flag = flag.astype(np.int64)
    return (flag != 0) if bits is None else (flag & int(bits)) != 0


def check_mask(mask, shape, source="mask"):
    """A bad-pixel mask as bool (non-zero = bad), its shape checked."""
    mask = np.asarray(mask)
    _same_shape(mask, shape, source, "mask")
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


# -- tables -----------------------------------------------------------------------------

def read_table(path, required=(), ext=None, nonempty=False, vectors=()):
    """Read a FITS binary table.

    Parameters
    ----------
    path : str
        FITS file, optionally ``FILE[EXT]``.
    required : sequence of str
        Columns that must exist (lower case).
    ext : int or str, optional
        HDU number or EXTNAME when ``path`` gives none; default the
        ``LDAC_OBJECTS`` table of a FITS_LDAC catalogue, else the first
        table HDU.
    nonempty : bool
        Raise InputError on a table with no rows.
    vectors : sequence of str
        Required columns that may hold a vector (an image) per row; the
        others must hold one number per row (:func:`check_numeric`).

    Returns
    -------
    table : structured ndarray, native byte order, lower-case names
    header : dict
    """
    spec = os.fspath(path)
    path, given = split_spec(spec)
    ext = given if given is not None else parse_ext(ext, spec)
    with _open(path) as fits:
        hdu = _table_hdu(fits, ext, spec)
        try:
            nrows = hdu.get_nrows()
            data = hdu.read() if nrows else None
            hdr = hdu.read_header()
            colnames = hdu.get_colnames()
        except (OSError, ValueError) as exc:
            raise InputError(f"cannot read table ({_short(exc)})", spec) from None
    if data is None:
        # fitsio cannot read zero rows: build the empty array from the header
        dt = []
        for i, name in enumerate(colnames, start=1):
            form = str(hdr.get(f"TFORM{i}", "D")).strip()
            dt.append((name, _tform_dtype(form)))
        data = np.zeros(0, dtype=dt)
    data = native(data)
    lower = [n.lower() for n in data.dtype.names]
    if len(set(lower)) != len(lower):
        raise InputError("table has two columns whose names differ only in case", spec)
    data.dtype.names = lower
    missing = [c for c in required if c not in data.dtype.names]
    if missing:
        raise InputError(f"table has no column {', '.join(repr(m) for m in missing)}", spec)
    check_numeric(data, [c for c in required if c not in vectors], spec)
    check_numeric(data, [c for c in required if c in vectors], spec, vectors=True)
    if nonempty and len(data) == 0:
        raise InputError("table is empty", spec)
    return data, header_dict(hdr)


def check_numeric(table, names, source, vectors=False):
    """Raise InputError naming ``source`` unless each column of ``names`` present in
    ``table`` holds numbers: one per row (not text, not a vector), or with
    ``vectors`` an array of them per row."""
    for name in names:
        if name not in table.dtype.names:
            continue
        dt = table.dtype[name]
        if dt.shape and not vectors:
            raise InputError(f"column {name!r} holds {int(np.prod(dt.shape))} values per row "
                             "(a vector); one number per row is needed", source)
        if dt.base.kind not in "iufb":
            what = "text" if dt.kind in "SUa" else f"values of type {dt}"
            raise InputError(f"column {name!r} holds {what}, not numbers", source)


def _ext_text(ext):
    if isinstance(ext, tuple):
        return f"{ext[0]},{ext[1]}"
    return repr(ext) if isinstance(ext, str) else str(ext)


def _tform_dtype(form):
    code = form.lstrip("0123456789")[:1].upper()
    return {"D": "f8", "E": "f4", "J": "i4", "K": "i8", "I": "i2", "L": "?", "B": "u1",
            "A": "S1"}.get(code, "f8")


# -- writing ----------------------------------------------------------------------------

#: longest string value that fits on one card ('...' after "KEY     = ")
_CARD_STRING = 68


def _write_header(hdu, header):
    """Write header cards: ``header`` is a list of (key, value, comment) or
    ("HISTORY", text, "") / ("COMMENT", text, "").  Non-finite numbers are
    left out; LONGSTRN is declared when a string needs CONTINUE cards."""
    long_string = False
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
                continue
            if isinstance(value, str) and len(value.replace("'", "''")) > _CARD_STRING:
                long_string = True
            hdu.write_key(key, value, comment=comment)
    return long_string


def _declare_long_strings(hdu):
    hdu.write_key("LONGSTRN", "OGIP 1.0", comment="long strings continue on CONTINUE cards")


def _checksums(fits):
    for hdu in fits:
        hdu.write_checksum()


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
        EXTNAME of the table HDU; default the table name in upper case.
    extra_hdus : sequence of (structured ndarray, extname, header, table_name)
        Further table HDUs (e.g. the PSF model's STARS, QPOLY, PSHPSM).
    primary : list of (key, value, comment)
        Cards for the (data-less) primary HDU, e.g. a file-level summary.
    """
    with atomic_output(path) as tmp:
        with fitsio.FITS(tmp, "rw", clobber=True) as fits:
            fits.write(None)  # empty primary
            if _write_header(fits[0], primary):
                _declare_long_strings(fits[0])
            for arr, ext, hdr, tname in [(table, extname, header, table_name), *extra_hdus]:
                _write_table_hdu(fits, arr, ext, hdr, tname)
            _checksums(fits)


def _write_table_hdu(fits, table, extname, header, table_name):
    table = np.asarray(table)
    names = [n.lower() for n in table.dtype.names]
    arr = table.copy()
    arr.dtype.names = names
    unit = schema.units(table_name, names)
    fits.write_table(arr, units=unit, extname=extname or (table_name or "table").upper())
    hdu = fits[-1]
    docs = schema.docs(table_name, names)
    long_string = False
    for i, doc in enumerate(docs, start=1):
        if doc:
            hdu.write_key(f"TTYPE{i}", names[i - 1], comment=doc[:47])
    for i, doc in enumerate(docs, start=1):
        if doc:
            hdu.write_key(f"TCOMM{i}", doc)
            long_string |= len(doc.replace("'", "''")) > _CARD_STRING
    long_string |= _write_header(hdu, list(header) + _convention_cards(names, header))
    if long_string:
        _declare_long_strings(hdu)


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
            if _write_header(fits[0], header):
                _declare_long_strings(fits[0])
            _checksums(fits)


def image_meta(header, overrides=None, defaults=None):
    """GAIN, SATURATE, MAGZP, PIXSCALE from the header, options winning.

    Every reader of an image (the tools and the :mod:`ksb.api` functions)
    takes these keys through here, so that they agree.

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
                value = None if value is None or isinstance(value, bool) else float(value)
            except (TypeError, ValueError):
                value = None
            if value is not None and not np.isfinite(value):
                value = None
        if value is None:
            value = defaults.get(low)
        out[low] = value
    return out
