"""ksb-findpeaks IMAGE -o PEAKS: hierarchical object detection (IMCAT hfindpeaks)."""

import contextlib

import numpy as np

from .. import flags as F
from .. import regions, schema
from .. import scalespace as ss
from ..config import Option
from ..detect import FindConfig, detect
from ..errors import InputError
from ..fits import atomic_output, image_meta, read_mask, read_science_image, write_table
from ..progress import Progress
from .common import MASK, Tool

#: ksb-findpeaks' own options (files); the detection's are FindConfig's
REGIONS = Option("regions", str, None, "", "also write a DS9 region file: circles of radius "
                 "rg (red: flagged)")

OPTIONS = FindConfig.options() + (MASK, REGIONS)

DESCRIPTION = (
    "Method (Erben et al. 2001, step 1; Kaiser's hfindpeaks): a background "
    "mesh (clipped mode per back_size cell, median-filtered, bicubic spline) is "
    "subtracted and NaN/masked pixels are set to it; the image is smoothed by "
    "FFT with the Mexican hat W_d (a unit Gaussian of sigma rf minus one of "
    "sigma 2 rf) at rf = rf_min exp(i dlnr) (defaults: 19 levels, 0.5 to "
    "18.3 px); nu = smoothed value / sigma_d, sigma_d = sigma_sky sqrt(sum "
    "W_d^2); local maxima of every level are linked into trajectories across "
    "levels and each trajectory gives one object at its maximum of nu in scale "
    "(not at either end of the trajectory). "
    "Output columns: " + schema.help_columns("peaks") + ". x, y: the peak refined by the "
    "Newton-Raphson step -I'/I'' on the smoothed image; xpeak, ypeak: the "
    "integer peak pixel; rg: the Gaussian weight sigma for ksb-measure, "
    f"rg = {ss.rg_per_rf():.4f} rf, chosen so that a circular Gaussian "
    "exp(-r^2/a^2) gets rg = 1.107 a = 1.566 sigma, the KSB r_g of the paper "
    "(sect. 4); IMCAT's own 'rg' column would be 0.66 rf; rf: the "
    "filter radius at the nu maximum, interpolated between levels; flux: "
    f"{ss.flux_per_fs():.2f} * smoothed peak * rf^2, exact for a Gaussian, rough "
    "otherwise; flags: " + ", ".join(f"{f.name}={f.bit} ({f.doc})" for f in F.FLAGS
                                     if f.tool == "ksb-findpeaks") + "; 2 rf is "
    "where W_d changes sign. Rows are sorted by decreasing nu. Header: SIGSKY, "
    "SKYLEVEL (median background), NLEVELS, SATURATE, NBADPIX."
)


def run(r):
    c = r.config
    image_path = r.inputs["IMAGE"]
    image, header = read_science_image(image_path)
    mask = read_mask(c["mask"], image.shape) if c["mask"] else None
    meta = image_meta(header, {"saturate": c["saturate"]})
    cfg = r.make(FindConfig, saturate=meta["saturate"])
    nlev = len(ss.levels(cfg.rf_min, cfg.rf_max, cfg.dlnr))
    try:
        with Progress(nlev, "ksb-findpeaks", quiet=r.quiet) as bar:
            det = detect(image, cfg, mask=mask, progress=bar.update)
    except InputError as exc:
        if exc.source is None:
            raise InputError(exc.problem, image_path) from None
        raise
    peaks = det.peaks
    sky_level = float(np.median(det.sky))
    cards = r.cards(previous=header.get("HISTORY", []))
    cards += [("SIGSKY", det.sigma_sky, "sky noise sigma used for nu [ADU]"),
              ("SKYLEVEL", sky_level, "median background subtracted [ADU]"),
              ("NLEVELS", len(det.rf), "filter levels"),
              ("RFMIN", float(det.rf[0]), "smallest filter radius [pix]"),
              ("RFMAXLEV", float(det.rf[-1]), "largest filter radius [pix]"),
              ("RGPERRF", float(ss.rg_per_rf(cfg.ratio)), "rg / rf (1.107 a for a Gaussian)"),
              ("SATURATE", meta["saturate"] if meta["saturate"] is not None else "none",
               "saturation level used [ADU]"),
              ("NBADPIX", det.nbad, "NaN or masked pixels")]
    # PEAKS and the region file land together or not at all
    with contextlib.ExitStack() as stack:
        if c["regions"]:
            tmp = stack.enter_context(atomic_output(c["regions"]))
            with open(tmp, "w") as fh:
                fh.write(regions.circles(peaks["x"], peaks["y"], peaks["rg"],
                                         labels=[str(i) for i in peaks["id"]],
                                         flagged=peaks["flags"] != 0))
        write_table(r.output, peaks, header=cards, table_name="peaks")
    nflag = int((peaks["flags"] != 0).sum())
    r.log(f"{len(peaks)} objects with nu >= {cfg.nu_min:g} ({nflag} flagged), sigma_sky "
          f"{det.sigma_sky:.4g} ADU -> {r.output}")


TOOL = Tool(
    "ksb-findpeaks", "findpeaks",
    "Detect objects in IMAGE with Kaiser's hierarchical Mexican-hat peak finder "
    "(IMCAT hfindpeaks, step 1 of Erben et al. 2001) and write their positions, "
    "scales rg and significances nu to PEAKS.",
    [("IMAGE", ("FITS image (2-D; sky need not be subtracted; NaN = bad pixel; header "
      "SATURATE used if present)."))],
    OPTIONS, run, DESCRIPTION, outputs=("regions",),
    configs=(FindConfig,))


def main(argv=None):
    """Console entry point; returns the exit status."""
    return TOOL.main(argv)
