"""ksb-metacal IMAGE SHAPES PSFMODEL -o MCAL: the five metacalibration catalogues."""

import numpy as np

from .. import flags as F
from .. import schema
from ..config import Option, from_values
from ..errors import InputError
from ..fits import image_meta, read_mask, read_science_image, read_table, write_table
from ..measure import MeasureConfig
from ..metacal import SHEARS, MetacalConfig, metacal_objects, shear_steps, target_sigma
from ..progress import Progress
from ..provenance import config_from_history
from ..psf.file import read as read_psfmodel
from .common import Tool

MASK = Option("mask", str, None, "", "FITS image of the same shape, non-zero = bad pixel")
SATURATE = Option("saturate", float, None, "ADU", "saturation level; default: header "
                  "SATURATE")

OPTIONS = MetacalConfig.options() + (MASK, SATURATE)

#: EXTNAME of each image's catalogue
EXTNAMES = {name: name.upper() for name in SHEARS}

DESCRIPTION = (
    "Method (Huff & Mandelbaum 2017; Sheldon & Huff 2017): for every object of SHAPES a "
    "stamp around its detection position (xin, yin), sky-subtracted (SHAPES' sky), is "
    "deconvolved by PSFMODEL's pixel PSF at that position (HDU PSFPIX, from ksb-psffit), "
    "sheared by g = (0, 0), (+dg, 0), (-dg, 0), (0, +dg), (0, -dg) about its centre pixel and "
    "reconvolved by one round Gaussian target PSF (sigma target_sigma, by default the "
    "smallest whose transform stays below the PSF model's wherever that is below p_max, "
    "over the field and the sheared frequencies); the resampling is exact for band-limited "
    "images (a Fourier sum over the frequencies where the target exceeds 1e-4). With "
    "fixnoise a unit noise field (--seed) times SHAPES' sigsky goes through the same "
    "operations and is added rotated by 90 degrees. Each of the five images is measured by "
    "ksb-measure's own code with SHAPES' rg and the measurement config SHAPES' HISTORY "
    "records (centroid from the detection position sheared with the stamp, chi, "
    "polarisabilities, S/N with SHAPES' sigsky, r_h, flags); positions are given in the "
    "frame of the whole image sheared about its centre, so that the neighbour and border "
    "cuts respond to the shear. Flags from the original pixels anywhere in the stamp "
    "(EDGE, MASKED, SATURATED) and the detection flags are the same in all five. "
    "Output: five table HDUs NOSHEAR, 1P, 1M, 2P, 2M, one row per SHAPES row in the same "
    "order, columns " + schema.help_columns("shapes") + "; headers G1STEP, G2STEP (the "
    "shear of that image), MCALDG, MCALSIG (target sigma, pix), FIXNOISE, RHTARGET (median "
    "r_h of the PSF stars on the NOSHEAR image) and RHCUT = RHTARGET * RHMAX / RHLOCUS (the "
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


def run(r):
    c = r.config
    image_path = r.inputs["IMAGE"]
    shapes_path, model_path = r.inputs["SHAPES"], r.inputs["PSFMODEL"]
    image, ihead = read_science_image(image_path)
    shapes, shead = read_table(shapes_path, required=("id", "xin", "yin", "rg", "sky", "sigsky",
                                                      "flags"))
    model, stars, mhead = read_psfmodel(model_path)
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
    sigma = cfg.target_sigma or target_sigma(psf_grid(model), cfg.dg, cfg.p_max, cfg.p_floor)
    rng = np.random.default_rng(c["seed"])
    noise = rng.standard_normal(image.shape).astype(np.float32) if cfg.fixnoise else None
    with Progress(len(shapes), "ksb-metacal", quiet=r.quiet) as bar:
        tables = metacal_objects(image, shapes, model.pixel, sigma, cfg, mcfg,
                                 noise=noise, mask=mask, saturate=meta["saturate"],
                                 progress=bar.update)
    used = np.isin(tables["noshear"]["id"], stars["id"][stars["used"] == 1])
    rh_stars = tables["noshear"]["rh"][used]
    rh_target = float(np.nanmedian(rh_stars)) if np.isfinite(rh_stars).any() else np.nan
    ratio = model.meta.get("rh_max", np.nan) / model.meta.get("rh_centre", np.nan)
    ny, nx = image.shape
    common = [
        ("MCALMODE", "stamp", "one stamp per SHAPES object"),
        ("MCALDG", float(cfg.dg), "shear step dg"),
        ("MCALSIG", float(sigma), "sigma of the round Gaussian target PSF [pix]"),
        ("FIXNOISE", bool(cfg.fixnoise), "rotated noise image added"),
        ("RHTARGET", rh_target, "median r_h of the PSF stars, NOSHEAR image [pix]"),
        ("RHCUT", rh_target * ratio, "RHTARGET * RHMAX / RHLOCUS: galaxies above [pix]"),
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
    OPTIONS, run, DESCRIPTION, seed=True, configs=(MetacalConfig,))


def main(argv=None):
    """Console entry point; returns the exit status."""
    return TOOL.main(argv)
