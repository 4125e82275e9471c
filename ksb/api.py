"""ksb's Python API: each tool's work, on arrays or on files, as the tool does it.

::

    import ksb
    peaks = ksb.findpeaks("field.fits[2]", weight="field.weight.fits[2]", nu_min=5)
    shapes = ksb.measure("field.fits[2]", peaks, weight="field.weight.fits[2]")
    psf = ksb.psffit(shapes, "field.fits[2]")
    result = ksb.shear(shapes, psf.model, header=psf.header)

* An image is an array with its ``header`` (a dict, an astropy or a fitsio
  header: SATURATE, MAGZP and the WCS are read from it) or a file name,
  ``FILE[EXT]`` or ``FILE`` with ``hdu``; masks, weight maps (inverse
  variance, 0 = bad) and flag maps likewise arrays or file names.
* The tool's options are keyword arguments (``nu_min=5``), beating a config
  object (``config=FindConfig(...)``); an unknown name is a
  :class:`~ksb.errors.KsbValueError`.
* Header keywords are read by :func:`ksb.fits.image_meta`, which the tools
  use too: a function and its tool give the same table, column for column
  (``ksb.findpeaks(image)`` honours SATURATE as ``ksb-findpeaks`` does).
* Tables gain ``ra``, ``dec`` where the image has a celestial WCS
  (:mod:`ksb.wcs`); :func:`shear` also gives the sky-frame shears.

The tools (:mod:`ksb.cli`) call these same functions between reading their
command line and writing their FITS files.
"""

import os
from dataclasses import dataclass

import numpy as np

from . import columns as colmap
from . import schema
from . import wcs as skywcs
from .errors import InputError, KsbValueError
from .fits import (
    check_mask,
    check_numeric,
    check_science_image,
    check_weight,
    flag_mask,
    header_dict,
    image_meta,
    read_flag_map,
    read_mask,
    read_science_image,
    read_table,
    read_weight,
)


def _is_path(x):
    return isinstance(x, (str, os.PathLike))


def as_header(header):
    """A header as ksb's dict (KEY -> value, HISTORY a list): from None, a dict,
    an astropy ``Header`` or a fitsio ``FITSHDR``."""
    if header is None:
        return {"HISTORY": []}
    if isinstance(header, dict):
        return {"HISTORY": [], **{str(k).upper(): v for k, v in header.items()}}
    if hasattr(header, "records"):  # fitsio
        return header_dict(header)
    out = {"HISTORY": [str(v) for v in header.get("HISTORY", [])]}  # astropy
    for key, value in header.items():
        if key and key not in ("HISTORY", "COMMENT"):
            out[key.upper()] = value
    return out


def image_input(image, header=None, hdu=None):
    """(array, header dict, name for messages) from an array or ``FILE[EXT]``."""
    if _is_path(image):
        name = os.fspath(image)
        data, hdr = read_science_image(name, hdu)
        if header is not None:
            hdr = {**hdr, **{k: v for k, v in as_header(header).items() if k != "HISTORY"}}
        return data, hdr, name
    data = np.asarray(image)
    if data.ndim != 2:
        raise KsbValueError(f"image must be 2-D, not {data.ndim}-D", "image")
    check_science_image(data, "image")
    return data, as_header(header), "image"


def pixel_maps(shape, mask=None, weight=None, flag_map=None, flag_bits=None, hdu=None):
    """The bad-pixel mask (mask | flagged pixels; None if neither) and the weight map.

    Each of ``mask``, ``weight``, ``flag_map`` is an array or a file name
    (``FILE[EXT]``, or ``FILE`` read at ``hdu``).  Zero weights are bad
    pixels too: the functions that take the weight map mask them.
    """
    bad = None
    if mask is not None:
        bad = read_mask(mask, shape, hdu) if _is_path(mask) else check_mask(mask, shape)
    if flag_map is not None:
        flagged = (read_flag_map(flag_map, shape, flag_bits, hdu) if _is_path(flag_map)
                   else flag_mask(flag_map, shape, flag_bits))
        bad = flagged if bad is None else bad | flagged
    w = None
    if weight is not None:
        w = read_weight(weight, shape, hdu) if _is_path(weight) else check_weight(weight,
                                                                                  shape)
    return bad, w


def _values(classes, config, options):
    """Option values: ``config``'s, then keyword arguments (checked by name).

    ``config`` is a config object, or a mapping option name -> value (a
    tool's resolved options: None keeps the default, other names are
    ignored).
    """
    known = {o.name for cls in classes for o in cls.options()}
    unknown = sorted(set(options) - known)
    if unknown:
        raise KsbValueError(f"unknown option {', '.join(map(repr, unknown))} (options: "
                            f"{', '.join(sorted(known))})", "options")
    if config is None:
        values = {}
    elif isinstance(config, dict):
        values = {k: v for k, v in config.items() if k in known and v is not None}
    else:
        values = dict(config.values())
    values.update(options)
    return values


# -- ksb-findpeaks ----------------------------------------------------------------------

@dataclass
class Found:
    """What :func:`find` returns: the peaks and how they were found."""

    peaks: np.ndarray           # the peaks table (ra, dec with a WCS)
    detection: object           # ksb.detect.Detection
    config: object              # the FindConfig used
    saturate: float             # SATURATE used (None: none)
    sky: object                 # ksb.wcs.SkyWCS or None
    header: dict                # the image's header


def find(image, *, header=None, hdu=None, mask=None, weight=None, flag_map=None,
         flag_bits=None, config=None, progress=None, **options):
    """ksb-findpeaks' work: :func:`findpeaks` with its by-products (:class:`Found`)."""
    from .detect import FindConfig, detect

    data, hdr, name = image_input(image, header, hdu)
    bad, w = pixel_maps(data.shape, mask, weight, flag_map, flag_bits, hdu)
    values = _values([FindConfig], config, options)
    meta = image_meta(hdr, {"saturate": values.get("saturate")})
    cfg = FindConfig.from_values(values, saturate=meta["saturate"])
    sky = skywcs.from_header(hdr, name)
    try:
        det = detect(data, cfg, mask=bad, progress=progress, weight=w)
    except InputError as exc:
        if exc.source is None:
            raise InputError(exc.problem, name) from None
        raise
    peaks = skywcs.add_radec(det.peaks, sky)
    return Found(peaks, det, cfg, meta["saturate"], sky, hdr)


def findpeaks(image, **kwargs):
    """Detect objects as ksb-findpeaks does; the ``peaks`` table.

    Parameters
    ----------
    image : ndarray or str
        The image (with ``header=``) or ``FILE[EXT]``.
    **kwargs
        ``header``, ``hdu``, ``mask``, ``weight``, ``flag_map``,
        ``flag_bits``, ``config`` (a :class:`ksb.detect.FindConfig`),
        ``progress``, and any ksb-findpeaks option (``nu_min=5``).

    Returns
    -------
    structured ndarray (``peaks`` schema, 1-based x, y; ``ra``, ``dec``
    when the header has a celestial WCS)
    """
    return find(image, **kwargs).peaks


# -- ksb-measure ------------------------------------------------------------------------

@dataclass
class Measured:
    """What :func:`measure_shapes` returns."""

    shapes: np.ndarray          # the shapes table, PEAKS' columns carried through
    config: object              # the MeasureConfig used
    magzp: float
    sky: object                 # ksb.wcs.SkyWCS or None
    header: dict                # the image's header
    peaks_header: dict          # PEAKS' header (its HISTORY)


def peaks_input(peaks, columns=None, rg=None):
    """(table, header, name) of a PEAKS table or file, mapped by ``columns``."""
    if _is_path(peaks):
        name = os.fspath(peaks)
        table, hdr = read_table(name)
    else:
        name, table, hdr = "PEAKS", np.asarray(peaks), {"HISTORY": []}
        if table.dtype.names is None:
            raise KsbValueError("peaks must be a structured array (a table)", "peaks")
    if columns is not None:
        mapping = colmap.parse(columns) if isinstance(columns, str) else columns
        table = colmap.apply(table, mapping, name)
    have = table.dtype.names
    missing = [c for c in ("x", "y") if c not in have]
    if missing:
        hint = (" (a SExtractor catalogue? give --columns sextractor)"
                if "x_image" in have else "")
        raise InputError(f"table has no column {', '.join(map(repr, missing))}{hint}", name)
    if rg is None and "rg" not in have:
        raise InputError("table has no column 'rg'; give --rg PIX (or map one with "
                         "--columns rg=...)", name)
    # the columns ksb-measure reads (id and nu replace its own, flags are ORed in)
    check_numeric(table, ("x", "y", "id", "nu", "flags") + (("rg",) if rg is None else ()),
                  name)
    if "flags" in have and table.dtype["flags"].kind == "f":
        raise InputError("column 'flags' holds floating-point values; flags are integer "
                         "bit masks", name)
    if "id" in have and table.dtype["id"].kind == "f":
        ids = np.asarray(table["id"], float)
        if not (np.isfinite(ids).all() and (ids == np.round(ids)).all()):
            raise InputError("column 'id' holds numbers that are not integers", name)
    return table, hdr, name


def measure_shapes(image, peaks, *, header=None, hdu=None, rg=None, columns=None, mask=None,
                   weight=None, flag_map=None, flag_bits=None, config=None, progress=None,
                   **options):
    """ksb-measure's work: :func:`measure` with its by-products (:class:`Measured`)."""
    from .measure import DEFAULT_MAGZP, MeasureConfig
    from .measure import measure as kernel

    data, hdr, name = image_input(image, header, hdu)
    table, phdr, _ = peaks_input(peaks, columns, rg)
    bad, w = pixel_maps(data.shape, mask, weight, flag_map, flag_bits, hdu)
    values = _values([MeasureConfig], config, options)
    meta = image_meta(hdr, {"saturate": values.get("saturate"), "magzp": values.get("magzp")},
                      {"magzp": DEFAULT_MAGZP})
    cfg = MeasureConfig.from_values(values, saturate=meta["saturate"], magzp=meta["magzp"])
    sky = skywcs.from_header(hdr, name)
    rgv = rg if rg is not None else table["rg"].astype(float)
    shapes = kernel(data, table["x"], table["y"], rgv, cfg, mask=bad, progress=progress,
                    weight=w)
    shapes = skywcs.add_radec(shapes, sky)
    out = schema.carry(shapes, table, replace=("id", "nu"))
    return Measured(out, cfg, meta["magzp"], sky, hdr, phdr)


def measure(image, peaks, **kwargs):
    """Measure KSB shapes as ksb-measure does; the ``shapes`` table.

    Parameters
    ----------
    image : ndarray or str
        The image (with ``header=``) or ``FILE[EXT]``.
    peaks : structured ndarray or str
        A table with x, y (1-based) and rg, or its file (``FILE[EXT]``; a
        SExtractor FITS_LDAC catalogue's LDAC_OBJECTS is found by itself).
    **kwargs
        ``header``, ``hdu``, ``rg`` (one weight scale for all), ``columns``
        (a mapping, e.g. ``"sextractor"``: :mod:`ksb.columns`), ``mask``,
        ``weight``, ``flag_map``, ``flag_bits``, ``config`` (a
        :class:`ksb.measure.MeasureConfig`), ``progress``, and any
        ksb-measure option (``box_factor=3``).

    Returns
    -------
    structured ndarray (``shapes`` schema, ``ra``, ``dec`` with a WCS, then
    PEAKS' other columns)
    """
    return measure_shapes(image, peaks, **kwargs).shapes


# -- ksb-psffit -------------------------------------------------------------------------

@dataclass
class PSFFit:
    """What :func:`psffit` returns."""

    model: object               # ksb.psf.PSFModel
    stars: np.ndarray           # the STARS table (ra, dec with a WCS)
    locus: object               # ksb.psf.Locus
    info: dict
    header: dict                # the image's header (its WCS: for :func:`shear`)
    measure: object             # the MeasureConfig the stars were remeasured with
    sky: object                 # ksb.wcs.SkyWCS or None


def psffit(shapes, image, *, header=None, hdu=None, mask=None, weight=None, flag_map=None,
           flag_bits=None, measure_config=None, config=None, source="SHAPES", seed=0, log=None,
           **options):
    """Fit the PSF model as ksb-psffit does (:class:`PSFFit`).

    ``shapes`` is ksb-measure's table (or file); the stars are remeasured on
    ``image`` with ``measure_config`` (a MeasureConfig, or a mapping of
    ksb-measure option values; default: ksb-measure's defaults; SATURATE
    from the header), masked by ``mask``, ``flag_map`` and zero ``weight``;
    ``options`` are ksb-psffit's (selection, star selection, fit, pixel
    model, ``gain``); ``seed`` chooses the stars reserved to validate the
    pixel PSF model, ``log`` is told when that model cannot be fitted.
    """
    from .measure import MeasureConfig
    from .psf import FitConfig, StarSelectConfig, build
    from .psf.pixel import PixelConfig
    from .selection import REQUIRED, SelectionConfig

    if _is_path(shapes):
        source = os.fspath(shapes)
        shapes, _ = read_table(source, required=REQUIRED + ("rh", "mag", "snr", "sky"),
                               nonempty=True)
    data, hdr, image_name = image_input(image, header, hdu)
    _check_positions(shapes, data.shape, image_name, source)
    bad, w = pixel_maps(data.shape, mask, weight, flag_map, flag_bits, hdu)
    if w is not None:
        bad = ~(w > 0) if bad is None else bad | ~(w > 0)
    gain = options.pop("gain", None)
    if gain is None and isinstance(config, dict):
        gain = config.get("gain")
    values = _values([SelectionConfig, StarSelectConfig, FitConfig, PixelConfig], config, options)
    meta = image_meta(hdr, {"saturate": values.get("saturate"), "gain": gain})
    saturate = meta["saturate"]
    if isinstance(measure_config, MeasureConfig):
        mcfg = measure_config
    else:
        mcfg = MeasureConfig.from_values(
            {k: v for k, v in (measure_config or {}).items() if k not in ("saturate", "magzp")},
            saturate=saturate)
    sky = skywcs.from_header(hdr, source)
    model, stars, locus, info = build(
        shapes, data, SelectionConfig.from_values(values),
        StarSelectConfig.from_values(values, saturate=saturate), FitConfig.from_values(values),
        mcfg, mask=bad, source=source, pixel_cfg=PixelConfig.from_values(values),
        gain=meta["gain"], rng=np.random.default_rng(seed), log=log)
    return PSFFit(model, skywcs.add_radec(stars, sky), locus, info, hdr, mcfg, sky)


def _check_positions(table, shape, image_name, table_name):
    """Refuse an image that is not the one the table was measured on: most of the
    table's positions off it (a 1 x 1 image, a chip of another size).  The
    image is blamed: the table's positions are what it was measured with."""
    x, y = np.asarray(table["x"], float), np.asarray(table["y"], float)
    ok = np.isfinite(x) & np.isfinite(y)
    if not ok.any():
        return
    ny, nx = shape
    on = (x[ok] >= 0.5) & (x[ok] <= nx + 0.5) & (y[ok] >= 0.5) & (y[ok] <= ny + 0.5)
    if on.mean() < 0.5:
        raise InputError(f"{nx} x {ny} pixels, but {int((~on).sum())} of the {int(ok.sum())} "
                         f"objects of {table_name} lie off it (x up to {x[ok].max():.0f}, y up "
                         f"to {y[ok].max():.0f}): not the image {table_name} was measured on",
                         image_name)


# -- ksb-shear --------------------------------------------------------------------------

@dataclass
class Shear:
    """What :func:`shear` returns."""

    table: np.ndarray           # one row per galaxy (sky-frame columns with a WCS)
    field: object               # ksb.shear.FieldShear (pixel frame)
    counts: dict                # objects removed by each cut
    sky_field: object           # SkyField (None without a WCS)
    config: object              # the ShearConfig used


@dataclass
class SkyField:
    """Field means in the sky frame (:mod:`ksb.wcs`), with bootstrap errors."""

    g: np.ndarray               # (2,) tensor
    g_err: np.ndarray
    g_s: np.ndarray             # (2,) scalar
    g_s_err: np.ndarray
    rotation: float             # alpha at the field centre (deg)
    flip: bool


def shear(shapes, model, *, header=None, seed=0, config=None, source="PSFMODEL", **options):
    """Estimate the shear as ksb-shear does (:class:`Shear`).

    ``shapes``: ksb-measure's table or file; ``model``: a
    :class:`ksb.psf.PSFModel` or its file; ``header``: SHAPES' header, whose
    WCS cards (copied there from the image by ksb-measure) give the
    sky-frame shears (default: the header of the SHAPES file).
    """
    from .psf.file import read as read_psfmodel
    from .selection import REQUIRED, SelectionConfig
    from .shear import ShearConfig, estimate

    if _is_path(shapes):
        shapes_path = os.fspath(shapes)
        shapes, shead = read_table(shapes_path, required=REQUIRED + ("rh", "mag", "snr", "id"))
        header = shead if header is None else header
    if _is_path(model):
        source = os.fspath(model)
        model, _, _ = read_psfmodel(source)
    if not np.isfinite(model.coef).all():
        raise InputError("q* coefficients are not finite", source)
    values = _values([SelectionConfig, ShearConfig], config, options)
    if values.get("q_scale") == "rg" and (
            model.q_scales is None or not np.isfinite(model.q_coef).all(axis=(1, 2)).any()):
        raise InputError("has no per-scale q* fits (HDU QPOLYRG) for --q-scale rg", source)
    cfg = ShearConfig.from_values(values, seed=seed)
    hdr = as_header(header)
    sky = skywcs.from_header(hdr, "SHAPES")
    table, fs, counts = estimate(shapes, model, SelectionConfig.from_values(values), cfg)
    sky_field = None
    if sky is not None:
        table, sky_field = _sky_frame(table, fs, sky, model, cfg)
    return Shear(table, fs, counts, sky_field, cfg)


def _sky_frame(table, fs, sky, model, cfg):
    """The shear table with its sky-frame columns, and the sky-frame field means."""
    from .shear import bootstrap_error, bootstrap_means, weighted_mean

    alpha, flip = skywcs.sky_rotation(sky, table["x"], table["y"])
    g = np.column_stack(skywcs.to_sky(table["g1"], table["g2"], alpha, flip))
    g_s = np.column_stack(skywcs.to_sky(table["g1_scalar"], table["g2_scalar"], alpha, flip))
    extra = schema.EXTRA["shear"]
    names = table.dtype.names
    cut = names.index("flags") + 1  # after the shear schema's own columns
    fields = [(n, table.dtype[n]) for n in names]
    out = np.empty(len(table), dtype=fields[:cut] + [(c.name, c.dtype) for c in extra]
                   + fields[cut:])
    for n in names:
        out[n] = table[n]
    out["g1_sky"], out["g2_sky"] = g[:, 0], g[:, 1]
    out["g1_scalar_sky"], out["g2_scalar_sky"] = g_s[:, 0], g_s[:, 1]
    ny, nx = model.image_shape
    a0, f0 = skywcs.sky_rotation(sky, np.array([(nx + 1) / 2]), np.array([(ny + 1) / 2]))
    if len(table) == 0:
        nan = np.full(2, np.nan)
        return out, SkyField(nan, nan, nan, nan, float(np.degrees(a0[0])), bool(f0[0]))
    # the same bootstrap draws as the pixel-frame errors (same seed, same galaxies)
    boot = bootstrap_means([(g, fs.w), (g_s, fs.w_s)], cfg.nboot,
                           np.random.default_rng(cfg.seed))
    return out, SkyField(weighted_mean(g, fs.w), bootstrap_error(boot[0]),
                         weighted_mean(g_s, fs.w_s), bootstrap_error(boot[1]),
                         float(np.degrees(a0[0])), bool(f0[0]))
