"""ksb-shear SHAPES PSFMODEL -o SHEAR: PSF correction, shear estimators, field means."""

import json
import math

import numpy as np

from .. import schema
from ..errors import InputError
from ..fits import read_table, write_table
from ..psf.file import read as read_psfmodel
from ..selection import REQUIRED, SelectionConfig
from ..shear import ShearConfig, estimate
from .common import Tool

OPTIONS = SelectionConfig.options() + ShearConfig.options()

#: header keyword -> (FieldShear attribute, component)
SUMMARY = (("G1", "g", 0), ("G2", "g", 1), ("G1ERR", "g_err", 0), ("G2ERR", "g_err", 1),
           ("G1S", "g_s", 0), ("G2S", "g_s", 1), ("G1SERR", "g_s_err", 0),
           ("G2SERR", "g_s_err", 1))

DESCRIPTION = (
    "Method (Erben et al. 2001, sect. 2.1 and steps 3, 4, 7, 8 of sect. 5): the cuts of "
    "step 3-4 (as ksb-psffit), galaxies = objects with r_h above the stellar locus; "
    "anisotropy correction chi^aniso = chi - P^sm q*(x, y) with q* from PSFMODEL "
    "(ksb's sign: a star has chi* = P*sm q*); P^g = P^sh - P^sm <tr P*sh/tr P*sm>(rg), "
    "the ratio linearly interpolated in PSFMODEL's PSHPSM table at the galaxy's rg "
    "(the end values outside it); tensor estimate g = (P^g)^-1 chi^aniso and scalar "
    "g = chi^aniso / P^g_s, P^g_s = tr(P^g)/2; weights U = 1/sigma_g^2, sigma_g^2 = mean "
    "|g|^2 of the knn nearest neighbours (the galaxy itself included) in (rg, S/N), the "
    "paper's distance on rg in pixels and S/N (--knn-scale spread: each axis over its "
    "robust spread; --snr-axis log: log10(S/N)), separately for tensor "
    "and scalar; field means sum(g U)/sum(U), errors the standard deviation of "
    "nboot bootstrap resamplings of the galaxies (weights fixed; --seed). "
    "Output: one row per galaxy: " + schema.help_columns("shear") + ", then SHAPES' other "
    "columns; header G1 G2 G1ERR G2ERR (tensor), G1S G2S G1SERR G2SERR (scalar), NGAL and the "
    "counts removed by each cut (NCUT...). stdout: the same summary as one JSON line "
    "(keys in lower case: g1 g2 g1err ... ngal, and cuts)."
)


def _num(v):
    v = float(v)
    return v if math.isfinite(v) else None


def run(r):
    c = r.config
    shapes_path, model_path = r.inputs["SHAPES"], r.inputs["PSFMODEL"]
    shapes, shead = read_table(shapes_path, required=REQUIRED + ("rh", "mag", "snr", "id"))
    model, _, mhead = read_psfmodel(model_path)
    if not np.isfinite(model.coef).all():
        raise InputError("q* coefficients are not finite", model_path)
    selcfg = r.make(SelectionConfig)
    if c["q_scale"] == "rg" and (model.q_scales is None
                                 or not np.isfinite(model.q_coef).all(axis=(1, 2)).any()):
        raise InputError("has no per-scale q* fits (HDU QPOLYRG) for --q-scale rg", model_path)
    cfg = r.make(ShearConfig, seed=c["seed"])
    table, fs, counts = estimate(shapes, model, selcfg, cfg)
    nrgext = int(model.rg_outside(table["rg"]).sum()) if len(table) else 0
    summary = {key.lower(): _num(getattr(fs, attr)[k]) for key, attr, k in SUMMARY}
    summary["ngal"] = int(fs.ngal)
    summary["nobj"] = len(shapes)
    summary["nboot"] = int(cfg.nboot)
    summary["cuts"] = counts
    if fs.ngal == 0:
        r.log("warning: no galaxy survived the cuts; the field means are NaN")
    # the PSF model's HISTORY holds SHAPES' chain and the ksb-psffit step
    cards = r.cards(previous=mhead.get("HISTORY") or shead.get("HISTORY", []))
    texts = ("tensor weighted mean g1", "tensor weighted mean g2", "bootstrap error of G1",
             "bootstrap error of G2", "scalar weighted mean g1", "scalar weighted mean g2",
             "bootstrap error of G1S", "bootstrap error of G2S")
    cards += [(key, float(getattr(fs, attr)[k]), text)
              for (key, attr, k), text in zip(SUMMARY, texts)]
    cards += [("NGAL", int(fs.ngal), "galaxies used"),
              ("NOBJ", len(shapes), "objects in SHAPES"),
              ("NBOOT", int(cfg.nboot), "bootstrap resamplings"),
              ("NRGEXT", nrgext, "galaxies with rg outside the PSHPSM scales")]
    for name, count in counts.items():
        cards.append((f"NCUT{name[:4].upper()}", int(count), f"objects removed by '{name}'"))
    write_table(r.output, table, header=cards, table_name="shear")
    print(json.dumps(summary), flush=True)
    r.log(f"{fs.ngal} galaxies; tensor g = ({fs.g[0]:+.4f} +- {fs.g_err[0]:.4f}, "
          f"{fs.g[1]:+.4f} +- {fs.g_err[1]:.4f}), scalar g = ({fs.g_s[0]:+.4f} +- "
          f"{fs.g_s_err[0]:.4f}, {fs.g_s[1]:+.4f} +- {fs.g_s_err[1]:.4f}) -> {r.output}")


TOOL = Tool(
    "ksb-shear", "shear",
    "Correct the galaxies of SHAPES for the PSF with PSFMODEL and estimate the shear "
    "with the tensor and scalar KSB estimators (Erben et al. 2001); write one row per "
    "galaxy and the weighted field means with bootstrap errors.",
    [("SHAPES", "FITS table from ksb-measure."),
     ("PSFMODEL", "PSF model from ksb-psffit for the same image.")],
    OPTIONS, run, DESCRIPTION, seed=True,
    configs=(SelectionConfig, ShearConfig))


def main(argv=None):
    """Console entry point; returns the exit status."""
    return TOOL.main(argv)
