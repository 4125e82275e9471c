"""ksb-findpeaks IMAGE -o PEAKS: hierarchical object detection (IMCAT hfindpeaks)."""

import contextlib

import numpy as np

from .. import api, memory, regions, schema
from .. import flags as F
from .. import scalespace as ss
from .. import wcs as skywcs
from ..config import Option
from ..detect import FindConfig, rg_per_rf
from ..fits import atomic_output, image_shape, write_table
from ..progress import Progress
from ..provenance import merge
from .common import Tool
from .inputs import MAPS, maps

#: ksb-findpeaks' own options (files); the detection's are FindConfig's
REGIONS = Option("regions", str, None, "", "also write a DS9 region file: circles of radius "
                 "rg (red: flagged)")

OPTIONS = FindConfig.options() + MAPS + (REGIONS,)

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
    "Newton-Raphson step -I'/I'' on the smoothed image (--newton); xpeak, ypeak: the "
    "integer peak pixel; rg: the Gaussian weight sigma for ksb-measure (--rg-scale): "
    f"IMCAT's {ss.IMCAT_RG_PER_RF:g} rf, or {ss.rg_per_rf():.4f} rf, which gives a circular "
    "Gaussian exp(-r^2/a^2) rg = 1.107 a = 1.566 sigma, the KSB r_g of the paper "
    "(sect. 4); rf: the "
    "filter radius at the nu maximum, interpolated between levels; flux: "
    f"{ss.flux_per_fs():.2f} * smoothed peak * rf^2, exact for a Gaussian, rough "
    "otherwise; flags: " + ", ".join(f"{f.name}={f.bit} ({f.doc})" for f in F.FLAGS
                                     if f.tool == "ksb-findpeaks") + "; 2 rf is "
    "where W_d changes sign. Rows are sorted by decreasing nu. With --weight, "
    "sigma_d varies across the image: the pixel variances 1/weight convolved with "
    "W_d^2 (exact for independent pixel noise), and SIGSKY is the median pixel "
    "sigma. An image with a celestial WCS gives ra, dec [deg] (ICRS) too, and its "
    "WCS cards are copied into the header. Header: SIGSKY, "
    "SKYLEVEL (median background), NLEVELS, SATURATE, NBADPIX."
)


def estimate(r):
    """The memory of the filter levels, from the image size (its header)."""
    ny, nx = image_shape(r.inputs["IMAGE"], r.config["hdu"])
    per = memory.FINDPEAKS_PER_PIXEL + (16 if r.config["weight"] else 0)
    return [(per * ny * nx, f"a {nx} x {ny} image", r.inputs["IMAGE"])]


def run(r):
    c = r.config
    image_path = r.inputs["IMAGE"]
    nlev = len(ss.levels(c["rf_min"], c["rf_max"], c["dlnr"]))
    with Progress(nlev, "ksb-findpeaks", quiet=r.quiet) as bar:
        found = api.find(image_path, config=c, progress=bar.update, **maps(c))
    det, cfg, header = found.detection, found.config, found.header
    peaks = found.peaks
    sky_level = float(np.median(det.sky))
    cards = r.cards(previous=merge(header))
    cards += [("SIGSKY", det.sigma_sky, "sky noise sigma used for nu [ADU]"),
              ("SKYLEVEL", sky_level, "median background subtracted [ADU]"),
              ("NLEVELS", len(det.rf), "filter levels"),
              ("RFMIN", float(det.rf[0]), "smallest filter radius [pix]"),
              ("RFMAXLEV", float(det.rf[-1]), "largest filter radius [pix]"),
              ("RGPERRF", float(rg_per_rf(cfg)), f"rg / rf (rg_scale {cfg.rg_scale})"),
              ("SATURATE", found.saturate if found.saturate is not None else "none",
               "saturation level used [ADU]"),
              ("NBADPIX", det.nbad, "NaN or masked pixels")]
    cards += skywcs.cards(header) if found.sky is not None else []
    # PEAKS and the region file land together or not at all
    with contextlib.ExitStack() as stack:
        if c["regions"]:
            tmp = stack.enter_context(atomic_output(c["regions"]))
            with open(tmp, "w") as fh:
                fh.write(regions.circles(peaks["x"], peaks["y"], peaks["rg"],
                                         labels=[str(i) for i in peaks["id"]],
                                         flagged=peaks["flags"] != 0))
        write_table(r.output, peaks, header=cards, table_name="peaks", extname="PEAKS")
    nflag = int((peaks["flags"] != 0).sum())
    r.log(f"{len(peaks)} objects with nu >= {cfg.nu_min:g} ({nflag} flagged), sigma_sky "
          f"{det.sigma_sky:.4g} ADU -> {r.output}")


TOOL = Tool(
    "ksb-findpeaks", "findpeaks",
    "Detect objects in IMAGE with Kaiser's hierarchical Mexican-hat peak finder "
    "(IMCAT hfindpeaks, step 1 of Erben et al. 2001) and write their positions, "
    "scales rg and significances nu to PEAKS.",
    [("IMAGE", ("FITS image (2-D, FILE[EXT] or --hdu for one extension of a "
      "multi-extension file; sky need not be subtracted; NaN = bad pixel; header "
      "SATURATE and the WCS used if present)."))],
    OPTIONS, run, DESCRIPTION, outputs=("regions",),
    configs=(FindConfig,), estimate=estimate)


def main(argv=None):
    """Console entry point; returns the exit status."""
    return TOOL.main(argv)
