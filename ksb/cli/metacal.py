"""ksb-metacal IMAGE SHAPES PSFMODEL -o MCAL: the five metacalibration catalogues."""

from dataclasses import replace

import numpy as np

from .. import flags as F
from .. import memory, schema
from ..calibration import EXTNAMES
from ..config import Option, from_values
from ..detect import FindConfig
from ..errors import InputError
from ..fits import image_meta, image_shape, read_mask, read_science_image, read_table, write_table
from ..measure import MeasureConfig
from ..metacal import (SHEARS, MetacalConfig, metacal_objects, shear_steps, target_sigma,
                       unshear_positions)
from ..progress import Progress
from ..provenance import config_from_history
from ..psf.file import read as read_psfmodel
from ..sky import robust_sigma
from .common import Tool
from .measure import estimate as measure_estimate

MASK = Option("mask", str, None, "", "FITS image of the same shape, non-zero = bad pixel")
SATURATE = Option("saturate", float, None, "ADU", "saturation level; default: header "
                  "SATURATE", ge=-1e30, le=1e30)

#: ksb-findpeaks' options for the detection on each sheared image (--mode image);
#: their noise is correlated, so sigma_d is measured by default
FIND_OPTIONS = tuple(replace(o, default="measured") if o.name == "noise" else o
                     for o in FindConfig.options(exclude=("saturate", "sky", "sigma_sky")))

OPTIONS = MetacalConfig.options() + (MASK, SATURATE) + FIND_OPTIONS


DESCRIPTION = (
    "Method (Huff & Mandelbaum 2017; Sheldon & Huff 2017): each image is deconvolved by "
    "PSFMODEL's pixel PSF (HDU PSFPIX from ksb-psffit, continued by its extrapolated "
    "wings), sheared by g = (0, 0), (+dg, 0), (-dg, 0), (0, +dg), (0, -dg) and reconvolved "
    "by one round Gaussian target PSF (sigma target_sigma; by default the smallest whose "
    "transform stays below the PSF model's wherever that lies between p_max and 1e-4, over "
    "the field and the sheared frequencies); only frequencies where the target exceeds "
    "1e-4 are kept. With fixnoise a unit noise field (--seed) times the sky sigma goes "
    "through the same operations, turned by 90 degrees (noise isotropic again, variance "
    "doubled). The sky subtracted is the smooth mesh background (ksb-findpeaks' "
    "back_size, back_filter). --mode stamp (default): PSFMODEL's stars (the fitted and "
    "reserved ones of PIXSTARS, drawn by the pixel model with its wings) are subtracted "
    "from the image the galaxies are cut from, for a star's light does not shear "
    "(--no-subtract-stars keeps them); one stamp per SHAPES object, around "
    "its detection position (xin, yin), sheared about its centre pixel (the shear "
    "expanded to second order in dg, exact k-derivatives); on each image the object's "
    "peak is found again (the image smoothed by ksb-findpeaks' filter at the object's rf, "
    "the Newton step) and ksb-measure's own code measures it from there with SHAPES' rg "
    "and the measurement config SHAPES' HISTORY records (centroid, chi, polarisabilities, "
    "S/N with the sky sigma, r_h, dpos from the re-found peak, flags); positions are given "
    "in the frame of the whole image sheared about its centre, so that the neighbour and "
    "border cuts respond to the shear (--positions fixed: in the unsheared frame); flags "
    "from the original pixels anywhere in the stamp (EDGE, MASKED, SATURATED) and the "
    "detection flags are the same in all five. "
    "--mode image (metadetect, Sheldon et al. 2020): the whole image sheared about its "
    "centre in tiles of tile^2 pixels (the PSF model and its gradient at each tile's "
    "centre: deconvolved to first order in the PSF's variation; exact resampling), "
    "then ksb-findpeaks (with the options below; noise measured, the sheared "
    "noise is correlated) and ksb-measure on each of the five images: five catalogues of "
    "their own, not matched. "
    "Output: five table HDUs NOSHEAR, SHEAR_1P, SHEAR_1M, SHEAR_2P, SHEAR_2M (--mode stamp: one row per SHAPES row "
    "in the same order), columns " + schema.help_columns("shapes") + " (and PEAKS' columns "
    "in image mode); headers G1STEP, G2STEP (the shear of that image), MCALMODE, MCALDG, "
    "MCALSIG (target sigma, pix), FIXNOISE, RHTARGET (median r_h of the PSF stars on the "
    "NOSHEAR image), RHSIG (their robust scatter) and RHCUT = RHTARGET + 3 RHSIG (the "
    "stellar locus edge for the target PSF: ksb-shear --calibration metacal takes galaxies "
    "above it), MAGSAT, IMNAXIS1, IMNAXIS2."
)


def measure_config(history, log, source, saturate, magzp):
    """ksb-measure's config as SHAPES' HISTORY records it (else its defaults)."""
    recorded = config_from_history(history, "ksb-measure")
    if not recorded:
        log(f"{source}: no ksb-measure config in HISTORY; measuring with its defaults")
    values = {k: v for k, v in recorded.items() if k not in ("mask", "sky", "sigma_sky")}
    return from_values(MeasureConfig, values, saturate=saturate, magzp=magzp)


def psf_grid(model, n=5):
    """The pixel PSF at n x n points across the image (for the target)."""
    ny, nx = model.image_shape
    gx, gy = np.meshgrid(np.linspace(1, nx, n), np.linspace(1, ny, n))
    return model.pixel.image(gx.ravel(), gy.ravel())


def _near(table, stars, radius):
    """Rows of ``table`` within ``radius`` pixels of one of ``stars`` (the PSF stars)."""
    from scipy.spatial import cKDTree

    ok = np.isfinite(table["x"]) & np.isfinite(table["y"])
    out = np.zeros(len(table), dtype=bool)
    if not len(stars) or not ok.any():
        return out
    d, _ = cKDTree(np.column_stack([stars["x"], stars["y"]])).query(
        np.column_stack([table["x"][ok], table["y"][ok]]))
    out[np.flatnonzero(ok)] = d < radius
    return out


def estimate(r):
    """The memory of the image (and its noise image), the stamps and SHAPES; with
    --mode image also the detection on each sheared image."""
    parts = measure_estimate(r, "IMAGE", "SHAPES")
    ny, nx = image_shape(r.inputs["IMAGE"])
    per = 8 + (memory.FINDPEAKS_PER_PIXEL if r.config["mode"] == "image" else 0)
    parts.append((per * ny * nx, f"a {nx} x {ny} image", r.inputs["IMAGE"]))
    return parts


def _drawn_stars(model_path, pixel, shape):
    """(image of the pixel fit's stars, their ids), or None if PSFMODEL lists none."""
    from ..psf.file import read_pixstars
    from ..psf.pixel import FITTED, RESERVED, star_image

    ps = read_pixstars(model_path)
    if ps is None:
        return None
    use = np.isin(ps["role"], (FITTED, RESERVED)) & (np.nan_to_num(ps["pixflux"]) > 0)
    if not use.any():
        return None
    ps = ps[use]
    return (star_image(shape, pixel, ps["x"], ps["y"], ps["pixflux"], ps["pixdx"],
                       ps["pixdy"]), ps["id"])


def _merge(rest, stars, star_rows):
    """The five catalogues of two sets of rows back in SHAPES' order."""
    out = {}
    for name in rest:
        t = np.empty(len(star_rows), dtype=rest[name].dtype)
        t[~star_rows], t[star_rows] = rest[name], stars[name]
        out[name] = t
    return out


def run(r):
    c = r.config
    image_path = r.inputs["IMAGE"]
    shapes_path, model_path = r.inputs["SHAPES"], r.inputs["PSFMODEL"]
    image, ihead = read_science_image(image_path)
    shapes, shead = read_table(shapes_path, required=("id", "xin", "yin", "rg", "sky", "sigsky",
                                                      "flags"))
    model, stars, _ = read_psfmodel(model_path)
    if model.pixel is None:
        raise InputError("has no pixel PSF model (HDU PSFPIX): rerun ksb-psffit (it fits one "
                         "unless there are too few clean stars)", model_path)
    if tuple(model.image_shape) != tuple(image.shape):
        raise InputError(f"PSF model is for a {model.image_shape[1]}x{model.image_shape[0]} "
                         f"image, not {image.shape[1]}x{image.shape[0]}", model_path)
    meta = image_meta(ihead, {"saturate": c["saturate"]})
    mcfg = measure_config(shead.get("HISTORY", []), r.log, shapes_path, meta["saturate"],
                          shead.get("MAGZP"))
    mask = read_mask(c["mask"], image.shape) if c["mask"] else None
    cfg = r.make(MetacalConfig)
    # the criterion stops where the model's transform falls to the band limit:
    # below it the model's own noise would set the target
    sigma = cfg.target_sigma or target_sigma(psf_grid(model), cfg.dg, cfg.p_max, cfg.band)
    rng = np.random.default_rng(c["seed"])
    noise = rng.standard_normal(image.shape).astype(np.float32) if cfg.fixnoise else None
    if cfg.mode == "stamp":
        fcfg = from_values(FindConfig, {o.name: c[o.name] for o in FIND_OPTIONS})
        bad = ~np.isfinite(image) if mask is None else (mask | ~np.isfinite(image))
        if meta["saturate"] is not None:
            bad |= np.nan_to_num(image) >= meta["saturate"]
        from ..background import estimate as estimate_background

        back = estimate_background(image, mesh=fcfg.back_size, filter_size=fcfg.back_filter,
                                   mask=bad)
        with Progress(len(shapes), "ksb-metacal", quiet=r.quiet) as bar:
            def measure(img, rows):
                return metacal_objects(img, shapes[rows], model.pixel, sigma, cfg, mcfg,
                                       noise=noise, mask=mask, saturate=meta["saturate"],
                                       progress=bar.update, background=back)

            drawn = _drawn_stars(model_path, model.pixel, image.shape) \
                if cfg.subtract_stars else None
            if drawn is None:
                tables = measure(image, slice(None))
            else:
                # the galaxies on the image without the stars, the stars as they are
                star_rows = np.isin(shapes["id"], drawn[1])
                tables = _merge(measure(image - drawn[0], ~star_rows),
                                measure(image, star_rows), star_rows)
        used = np.isin(tables["noshear"]["id"], stars["id"][stars["used"] == 1])
    else:
        from ..metadetect import metadetect

        fcfg = from_values(FindConfig, {o.name: c[o.name] for o in FIND_OPTIONS},
                           saturate=None)
        with Progress(len(SHEARS), "ksb-metacal", quiet=r.quiet) as bar:
            tables = metadetect(image, model.pixel, sigma, cfg, fcfg, mcfg, noise=noise,
                                mask=mask, saturate=meta["saturate"], tile=cfg.tile,
                                progress=bar.update)
        used = _near(tables["noshear"], stars[stars["used"] == 1], 1.5)
    if cfg.positions == "fixed":
        unshear_positions(tables, image.shape, cfg.dg)
    rh_stars = tables["noshear"]["rh"][used]
    rh_stars = rh_stars[np.isfinite(rh_stars)]
    rh_target = float(np.median(rh_stars)) if rh_stars.size else np.nan
    rh_sig = robust_sigma(rh_stars) if rh_stars.size > 2 else np.nan
    ny, nx = image.shape
    common = [
        ("MCALMODE", cfg.mode, "image: metadetect; stamp: one stamp per object"),
        ("MCALTILE", int(cfg.tile), "tile side of --mode image [pix]"),
        ("MCALDG", float(cfg.dg), "shear step dg"),
        ("MCALSIG", float(sigma), "sigma of the round Gaussian target PSF [pix]"),
        ("FIXNOISE", bool(cfg.fixnoise), "rotated noise image added"),
        ("MCALPOS", cfg.positions, "x, y frame: sheared (with the sky) or fixed"),
        ("RHTARGET", rh_target, "median r_h of the PSF stars, NOSHEAR image [pix]"),
        ("RHSIG", rh_sig, "robust scatter of the PSF stars' r_h [pix]"),
        ("RHCUT", rh_target + 3.0 * rh_sig, "RHTARGET + 3 RHSIG: galaxies above [pix]"),
        ("MAGSAT", float(model.meta.get("mag_sat", np.nan)), "saturation mag (PSFMODEL)"),
        ("IMNAXIS1", int(nx), "NAXIS1 of the image"),
        ("IMNAXIS2", int(ny), "NAXIS2 of the image"),
    ]
    cards = r.cards(previous=shead.get("HISTORY", []))
    hdus = []
    for name in SHEARS:
        g1, g2 = shear_steps(cfg.dg)[name]
        hdr = [("G1STEP", g1, "shear g1 applied to this image"),
               ("G2STEP", g2, "shear g2 applied to this image")] + common
        hdus.append((tables[name], EXTNAMES[name], hdr + (cards if name == "noshear" else []),
                     "shapes"))
    first = hdus[0]
    write_table(r.output, first[0], header=first[2], table_name="shapes", extname=first[1],
                extra_hdus=hdus[1:], primary=common)
    nbad = int((tables["noshear"]["flags"] & F.mask("NOCONVERGE", "NEGFLUX", "NEGEIG") != 0)
               .sum())
    r.log(f"{len(shapes)} objects, target sigma {sigma:.3f} px, stars' r_h {rh_target:.3f} px; "
          f"{nbad} failed on the NOSHEAR image -> {r.output}")


TOOL = Tool(
    "ksb-metacal", "metacal",
    "Metacalibrate the objects of SHAPES: deconvolve each by the pixel PSF model, shear by "
    "+-dg in each component, reconvolve by a round target PSF and measure the KSB moments "
    "on the five images, for ksb-shear --calibration metacal.",
    [("IMAGE", "The FITS image SHAPES was measured on."),
     ("SHAPES", "FITS table from ksb-measure."),
     ("PSFMODEL", "PSF model from ksb-psffit, with the pixel PSF (HDU PSFPIX).")],
    OPTIONS, run, DESCRIPTION, seed=True, configs=(MetacalConfig,), estimate=estimate)


def main(argv=None):
    """Console entry point; returns the exit status."""
    return TOOL.main(argv)
