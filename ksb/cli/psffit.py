"""ksb-psffit SHAPES IMAGE -o PSFMODEL: star selection, q* polynomial, P*sh/P*sm table."""

import os
from dataclasses import replace

from .. import api, schema
from .. import flags as F
from .. import wcs as skywcs
from ..config import Option
from ..errors import InputError
from ..fits import read_table, split_spec
from ..measure import MeasureConfig
from ..plots import pyplot
from ..provenance import config_from_history, merge, wrap
from ..psf import FitConfig, StarSelectConfig
from ..psf.file import write as write_psfmodel
from ..psf.pixel import PixelConfig
from ..selection import REQUIRED, SelectionConfig
from .common import Tool
from .inputs import MAPS
from .measure import estimate as measure_estimate

#: ksb-measure options that matter when the stars are remeasured: all of the
#: measurement's but the header overrides (ksb-psffit has its own --saturate), and
#: the pixel maps (--hdu also for IMAGE); default: the value SHAPES' HISTORY records
#: for ksb-measure, else ksb-measure's default.
REMEASURE_OPTIONS = tuple(
    replace(o, default=None, help=o.help + ". For the remeasurement of the stars; "
            "default: as SHAPES' HISTORY records for ksb-measure")
    for o in MeasureConfig.options(exclude=("saturate", "magzp")) + MAPS)
_REMEASURE = tuple(o.name for o in REMEASURE_OPTIONS)
_MAPS = tuple(o.name for o in MAPS)
_FILES = ("mask", "weight", "flag_map")

PLOT = Option("plot", str, None, "", "write PREFIX_rhmag.png, PREFIX_whiskers.png and "
              "PREFIX_psfpix.png (needs matplotlib: pip install 'ksb[plot]')")
GAIN = Option("gain", float, None, "e-/ADU", "gain for the stars' Poisson noise in the pixel "
              "PSF fit; default: header GAIN (none: sky noise only)", gt=0.0,
              le=1e6)

OPTIONS = (SelectionConfig.options(exclude=("snr_min",)) + StarSelectConfig.options()
           + FitConfig.options() + PixelConfig.options() + (GAIN, PLOT) + REMEASURE_OPTIONS)

DESCRIPTION = (
    "Method (Erben et al. 2001, steps 3-6 of sect. 5): the cuts of step 3-4 "
    "(border, negative eigenvalue of Q, negative flux, dpos, neighbours, flags); "
    "the stellar locus found automatically in the r_h - mag diagram (the densest "
    "narrow band in log r_h among the bright objects; its faint end where the side "
    "bands fill up; saturated stars from SATURATE or the drop of their peak/flux "
    "ratio); q* = (P*sm)^-1 chi* per star at its own rg (pix^2; with ksb's moments a "
    "star has chi* = P*sm q*, and ksb-shear corrects chi^aniso = chi - P^sm q*); "
    "2-D polynomials in u = (x - XOFF)/XSCALE, v = (y - YOFF)/YSCALE (u, v in [-1, 1] "
    "over the image), the stars deviating by more than clip_nsigma sigma_q rejected "
    "and the fit repeated; the kept stars remeasured on IMAGE at every filter scale "
    "(the stars with problems at a scale dropped) and the mean, scatter and count of "
    "tr[P*sh]/tr[P*sm] stored per scale. "
    "The pixel PSF model (PSFEx-like, for ksb-metacal): a pix_side^2 image whose pixels are "
    "polynomials of order pix_order in u, v, fitted by weighted least squares to the clean "
    "locus stars after sub-pixel registration (Fourier shift), each star's sky from an "
    "annulus outside its stamp corrected for its own extrapolated wings, flux and centre "
    "refitted to the model, 5-sigma pixels and pix_clip-sigma chi^2 outliers rejected, "
    "a fraction pix_reserve of the stars (chosen with --seed) not fitted but used to "
    "validate: header PIXDE1 PIXDE2 PIXDT = mean model - star weighted ellipticity and "
    "relative size on them. "
    "Output: HDU STARS (every object in the locus box: " + schema.help_columns("stars")
    + "; used = 1 for the final fit, flags with the reasons for the others: "
    + ", ".join(f"{f.name}={f.bit}" for f in F.FLAGS if f.bit >= F.SEL_BORDER)
    + "), HDU QPOLY (" + schema.help_columns("qpoly") + "), HDU PSHPSM ("
    + schema.help_columns("pshpsm") + "), HDU QPOLYRG (" + schema.help_columns("qpolyrg")
    + "), HDU PSFPIX (" + schema.help_columns("psfpix") + "), HDU PIXSTARS ("
    + schema.help_columns("pixstars") + "; absent with the pixel model if too few clean "
    "stars: a warning). The STARS header records ORDER, NSTARS, the locus bounds (RHMIN RHMAX "
    "MAGBRI MAGFNT MAGSAT) and how each was chosen, and the counts of every cut. "
    "Too few stars for the polynomial: one-line error, exit status 2."
)


def measure_config(c, history, shapes_path, log):
    """Remeasurement options: option > SHAPES HISTORY > default.

    Returns the MeasureConfig values and the pixel-map options (hdu, mask,
    weight, flag_map, flag_bits).
    """
    recorded = config_from_history(history, "ksb-measure")
    if not recorded:
        log(f"{shapes_path}: no ksb-measure config in HISTORY; remeasuring with the "
            "ksb-measure defaults unless options say otherwise")
    values = {}
    for name in _REMEASURE:
        if c[name] is not None:
            values[name] = c[name]
        elif recorded.get(name) is not None:
            values[name] = recorded[name]
    maps = {name: values.pop(name, None) for name in _MAPS}
    for name in _FILES:
        if maps[name] and not os.path.exists(split_spec(maps[name])[0]):
            raise InputError(f"{name.replace('_', '-')} file recorded in SHAPES' HISTORY (or "
                             f"given) does not exist; give --{name.replace('_', '-')}",
                             maps[name])
    return values, maps


def run(r):
    c = r.config
    if c["plot"]:
        pyplot()  # fail now, not after the fit, when matplotlib is missing
    shapes_path, image_path = r.inputs["SHAPES"], r.inputs["IMAGE"]
    shapes, shead = read_table(shapes_path, required=REQUIRED + ("rh", "mag", "snr", "sky"),
                               nonempty=True)
    values, maps = measure_config(c, shead.get("HISTORY", []), shapes_path, r.log)
    fit = api.psffit(shapes, image_path, measure_config=values, config=c,
                     source=shapes_path, seed=c["seed"], log=r.log, **maps)
    model, stars, locus, info, mcfg = fit.model, fit.stars, fit.locus, fit.info, fit.measure
    if c["plot"]:
        from ..plots import psffit_plots, psfpix_plots
        psffit_plots(c["plot"], shapes, stars, locus, model)
        if model.pixel is not None:
            psfpix_plots(c["plot"], model, info["pixstars"])
    cards = r.cards(previous=merge(shead, fit.header))
    # the measurement actually used for the stars at every filter scale
    cards += [("HISTORY", line, "") for item in
              (f"{k} = {getattr(mcfg, k)!r}" for k in _REMEASURE if k not in _MAPS)
              for line in wrap(f"ksb-psffit remeasure: {item}")]
    cards += [("HISTORY", line, "") for name in _MAPS if name == "mask" or maps[name]
              for line in wrap(f"ksb-psffit remeasure: {name} = {maps[name]!r}")]
    cards += skywcs.cards(fit.header) if fit.sky is not None else []
    write_psfmodel(r.output, model, stars, cards, locus, info, info.get("pixstars"))
    r.log(f"{info['nstars']} stars kept of {info['ncand']} in the locus "
          f"(r_h {locus.rh_min:.3f}-{locus.rh_max:.3f} px, mag {locus.mag_bright:.2f}-"
          f"{locus.mag_faint:.2f}); sigma_q = {model.sigma_q[0]:.3g}, "
          f"{model.sigma_q[1]:.3g} pix^2 -> {r.output}")
    if model.pixel is not None:
        m = model.pixel.meta
        r.log(f"pixel PSF {model.pixel.side}^2, order {model.pixel.order}: {m['nfit']} stars "
              f"fitted, {m['nreject']} rejected; on {m['nreserve']} reserved stars model - star "
              f"de = ({m['de1']:+.1e}, {m['de2']:+.1e}), dT/T = {m['dt']:+.1e}")


TOOL = Tool(
    "ksb-psffit", "psffit",
    "Select stars, fit the PSF anisotropy kernel q*(x, y) with 2-D polynomials and "
    "tabulate <tr P*sh / tr P*sm> at filter scales rg = 1..9 px (Erben et al. 2001, "
    "IMCAT efit).",
    [("SHAPES", "FITS table from ksb-measure for the whole image."),
     ("IMAGE", ("The FITS image SHAPES was measured on (the stars are remeasured at "
                "every filter scale; FILE[EXT] or --hdu for one extension; the weight and "
                "flag maps mask pixels there)."))],
    OPTIONS, run, DESCRIPTION, seed=True,
    configs=(SelectionConfig, StarSelectConfig, FitConfig, PixelConfig),
    outputs=(("plot", ("_rhmag.png", "_whiskers.png")),),
    estimate=lambda r: measure_estimate(r, "IMAGE", "SHAPES"))


def main(argv=None):
    """Console entry point; returns the exit status."""
    return TOOL.main(argv)
