"""ksb-shear SHAPES PSFMODEL -o SHEAR: PSF correction, shear estimators, field means."""

import contextlib
import json
import math

import numpy as np

from .. import api, memory, schema
from .. import wcs as skywcs
from ..calibration import EXTNAMES, CalibrationConfig, metacal_shear
from ..calibration import SHEARS as MCAL_SHEARS
from ..calibration import shear_table as mcal_table
from ..config import Option
from ..errors import InputError
from ..fits import atomic_output, read_table, table_rows, write_table
from ..provenance import merge
from ..psf.file import read as read_psfmodel
from ..selection import REQUIRED, SelectionConfig
from ..shear import ShearConfig
from .common import Tool

#: ksb-shear's own option (a file); the estimation's are ShearConfig's
JSON = Option("json", str, None, "", "also write the JSON summary line (as on stdout) to this "
              "file; it and SHEAR land together or not at all")

OPTIONS = (SelectionConfig.options() + ShearConfig.options() + CalibrationConfig.options()
           + (JSON,))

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
    "(keys in lower case: g1 g2 g1err ... ngal, and cuts; pixel frame). "
    "Sky frame (when SHAPES' header has the image's celestial WCS, as ksb-measure "
    "copies it): " + schema.help_columns_of(schema.SHEAR_SKY) + " after flags, and "
    "header G1SKY G2SKY G1SKYERR G2SKYERR (tensor), G1SSKY G2SSKY G1SSKYER G2SSKYER "
    "(scalar), SKYROT, SKYFLIP. Sign convention: the sky frame's first axis points "
    "west, its second north (the tangent plane seen on the sky, north up, east left; "
    "GalSim's u, v), so g1 > 0 is an elongation east-west and g2 > 0 one along NW-SE; "
    "each galaxy's g is turned from the pixel axes by the local WCS rotation alpha "
    "(SKYROT at the centre: g_sky = g e^(2i alpha), after g2 -> -g2 for a mirrored "
    "WCS, SKYFLIP). For a frame with the first axis east (RA increasing) flip the "
    "sign of g2. "
    "With --calibration metacal (SHAPES from ksb-metacal: HDUs NOSHEAR SHEAR_1P .. SHEAR_2M): the "
    "cuts above (border, eigenvalues, flux, dpos, neighbours, flags, S/N) and the galaxy "
    "cuts (r_h above the target PSF's stellar locus, RHCUT of SHAPES unless --rh-min; "
    "fainter than MAGSAT unless --mag-min) are applied to each catalogue with its own "
    "measurements; R_ij = (<chi_i>_{j+} - <chi_i>_{j-}) / (2 dg) from the weighted means of "
    "each catalogue's own selection (shear and selection response together), g = R^-1 "
    "<chi>_noshear (--mcal-response isotropic: R's component along the shear taken from "
    "the one across it, exact at large shear; NaN, with a warning, where no |g| < 1 fits), "
    "errors from nboot resamplings of spatial cells of mcal_cell pixels "
    "(--seed). Output: one row per galaxy of the noshear selection: "
    + schema.help_columns("shear_mcal") + ", then SHAPES' other columns; header G1 G2 "
    "G1ERR G2ERR, R11 R12 R21 R22 (total response), RG11 .. RG22 (shear response of the "
    "noshear selection; the selection response is R - RG), NGAL and NGAL1P .. NGAL2M; the "
    "same on stdout as one JSON line, with calibration = metacal."
)


#: the sky-frame field means: header keyword, SkyField attribute, component, text
SKY_SUMMARY = (("G1SKY", "g", 0, "tensor mean g1"), ("G2SKY", "g", 1, "tensor mean g2"),
               ("G1SKYERR", "g_err", 0, "error of G1SKY"),
               ("G2SKYERR", "g_err", 1, "error of G2SKY"),
               ("G1SSKY", "g_s", 0, "scalar mean g1"), ("G2SSKY", "g_s", 1, "scalar mean g2"),
               ("G1SSKYER", "g_s_err", 0, "error of G1SSKY"),
               ("G2SSKYER", "g_s_err", 1, "error of G2SSKY"))


def _num(v):
    v = float(v)
    return v if math.isfinite(v) else None


def estimate(r):
    """The memory of the k-nearest-neighbour weights and the table, from its rows."""
    c, path = r.config, r.inputs["SHAPES"]
    n = table_rows(path)
    k = min(c["knn"], n) + min(c["pg_knn"], n)
    return [(memory.PER_ROW * n + memory.SHEAR_PER_NEIGHBOUR * n * k,
             f"a table of {n} rows", path), (64 * c["nboot"], "the bootstrap", "--nboot")]


def write_outputs(r, table, cards, summary, **table_args):
    """SHEAR, the JSON file of --json (together or not at all) and the JSON line on
    stdout."""
    line = json.dumps(summary)
    with contextlib.ExitStack() as stack:
        if r.config["json"]:
            tmp = stack.enter_context(atomic_output(r.config["json"]))
            with open(tmp, "w") as fh:
                fh.write(line + "\n")
        write_table(r.output, table, header=cards, **table_args)
    print(line, flush=True)


def run(r):
    c = r.config
    if c["calibration"] == "metacal":
        return run_metacal(r)
    shapes_path, model_path = r.inputs["SHAPES"], r.inputs["PSFMODEL"]
    shapes, shead = read_table(shapes_path, required=REQUIRED + ("rh", "mag", "snr", "id"))
    model, _, mhead = read_psfmodel(model_path)
    result = api.shear(shapes, model, header=shead, seed=c["seed"], config=c,
                       source=model_path)
    table, fs, counts, cfg = result.table, result.field, result.counts, result.config
    nrgext = int(model.rg_outside(table["rg"]).sum()) if len(table) else 0
    summary = {key.lower(): _num(getattr(fs, attr)[k]) for key, attr, k in SUMMARY}
    summary["ngal"] = int(fs.ngal)
    summary["nobj"] = len(shapes)
    summary["nboot"] = int(cfg.nboot)
    summary["cuts"] = counts
    if fs.ngal == 0:
        r.log("warning: no galaxy survived the cuts; the field means are NaN")
    # the PSF model's HISTORY holds SHAPES' chain and the ksb-psffit step
    cards = r.cards(previous=merge(mhead, shead))
    texts = ("tensor weighted mean g1", "tensor weighted mean g2", "bootstrap error of G1",
             "bootstrap error of G2", "scalar weighted mean g1", "scalar weighted mean g2",
             "bootstrap error of G1S", "bootstrap error of G2S")
    cards += [(key, float(getattr(fs, attr)[k]), text)
              for (key, attr, k), text in zip(SUMMARY, texts)]
    cards += [("NGAL", int(fs.ngal), "galaxies used"),
              ("NOBJ", len(shapes), "objects in SHAPES"),
              ("NBOOT", int(cfg.nboot), "bootstrap resamplings"),
              ("NRGEXT", nrgext, "galaxies with rg outside the PSHPSM scales")]
    sf = result.sky_field
    if sf is not None:
        cards += [(key, float(getattr(sf, attr)[k]), f"{text} (sky frame)")
                  for key, attr, k, text in SKY_SUMMARY]
        cards += [("SKYROT", sf.rotation, "[deg] pixel -> sky (west, north) rotation, centre"),
                  ("SKYFLIP", sf.flip, "WCS mirrored: g2 -> -g2 before the rotation")]
        cards += skywcs.cards(shead)
    for name, count in counts.items():
        cards.append((f"NCUT{name[:4].upper()}", int(count), f"objects removed by '{name}'"))
    write_outputs(r, table, cards, summary, table_name="shear", extname="SHEAR")
    r.log(f"{fs.ngal} galaxies; tensor g = ({fs.g[0]:+.4f} +- {fs.g_err[0]:.4f}, "
          f"{fs.g[1]:+.4f} +- {fs.g_err[1]:.4f}), scalar g = ({fs.g_s[0]:+.4f} +- "
          f"{fs.g_s_err[0]:.4f}, {fs.g_s[1]:+.4f} +- {fs.g_s_err[1]:.4f}) -> {r.output}")


def read_metacal(path):
    """The five catalogues of a ksb-metacal file and the NOSHEAR header."""
    tables, head = {}, None
    for name in MCAL_SHEARS:
        try:
            tables[name], h = read_table(path, ext=EXTNAMES[name],
                                         required=REQUIRED + ("rh", "mag", "snr", "id"))
        except InputError as exc:
            raise InputError(f"{exc.problem} (--calibration metacal needs ksb-metacal's "
                             "output: HDUs NOSHEAR SHEAR_1P .. SHEAR_2M)", path) from None
        head = h if head is None else head
    for key in ("MCALDG", "IMNAXIS1", "IMNAXIS2"):
        if key not in head:
            raise InputError(f"NOSHEAR header has no {key} (not written by ksb-metacal?)", path)
    return tables, head


def _card(head, key):
    try:
        return float(head.get(key, "nan"))
    except (TypeError, ValueError):
        return float("nan")


def run_metacal(r):
    """ksb-shear --calibration metacal: the calibrated estimate g = <chi> / <R>."""
    c = r.config
    shapes_path, model_path = r.inputs["SHAPES"], r.inputs["PSFMODEL"]
    tables, head = read_metacal(shapes_path)
    _, _, mhead = read_psfmodel(model_path)
    selcfg = r.make(SelectionConfig)
    cfg = r.make(ShearConfig, seed=c["seed"])
    ccfg = r.make(CalibrationConfig)
    rh_min = cfg.rh_min if cfg.rh_min is not None else _card(head, "RHCUT")
    mag_min = cfg.mag_min if cfg.mag_min is not None else _card(head, "MAGSAT")
    shape = (int(head["IMNAXIS2"]), int(head["IMNAXIS1"]))
    dg = float(head["MCALDG"])
    cs = metacal_shear(tables, shape, dg, selcfg, ccfg, rh_min, mag_min, cfg.nboot,
                       np.random.default_rng(cfg.seed))
    table = schema.carry(mcal_table(tables, cs, dg, ccfg.mcal_response),
                         tables["noshear"][cs.keep["noshear"]])
    ngal = cs.ngal["noshear"]
    if ngal == 0:
        r.log("warning: no galaxy survived the cuts; the field means are NaN")
    elif not np.isfinite(cs.g).all():
        err = cs.r_err[np.isfinite(cs.r_err)]
        r.log("warning: the calibrated shear is NaN: R = "
              f"[[{cs.r[0, 0]:.3g}, {cs.r[0, 1]:.3g}], [{cs.r[1, 0]:.3g}, {cs.r[1, 1]:.3g}]]"
              + (f" (+- {err.max():.2g})" if err.size else "")
              + f" from {ngal} galaxies gives no shear with |g| < 1; more galaxies, or "
              "--mcal-response linear")
    summary = {"calibration": "metacal", "g1": _num(cs.g[0]), "g2": _num(cs.g[1]),
               "g1err": _num(cs.g_err[0]), "g2err": _num(cs.g_err[1])}
    for i in range(2):
        for j in range(2):
            summary[f"r{i + 1}{j + 1}"] = _num(cs.r[i, j])
            summary[f"rg{i + 1}{j + 1}"] = _num(cs.r_gamma[i, j])
            summary[f"r{i + 1}{j + 1}err"] = _num(cs.r_err[i, j])
    summary["ngal"] = ngal
    summary.update({f"ngal_{k}": v for k, v in cs.ngal.items() if k != "noshear"})
    summary["nobj"] = len(tables["noshear"])
    summary["nboot"] = int(cfg.nboot)
    summary["rh_min"] = _num(rh_min)
    summary["cuts"] = cs.counts
    cards = r.cards(previous=merge(mhead, head))
    cards += [("CALIB", "metacal", "g = R^-1 <chi>, response measured on the data"),
              ("MCALRESP", ccfg.mcal_response, "linear: R^-1 <chi>; isotropic: A^-1 <chi>"),
              ("G1", float(cs.g[0]), "calibrated mean shear g1"),
              ("G2", float(cs.g[1]), "calibrated mean shear g2"),
              ("G1ERR", float(cs.g_err[0]), "bootstrap error of G1 (spatial cells)"),
              ("G2ERR", float(cs.g_err[1]), "bootstrap error of G2 (spatial cells)")]
    for i in range(2):
        for j in range(2):
            cards += [(f"R{i + 1}{j + 1}", float(cs.r[i, j]), "total response R_ij"),
                      (f"RG{i + 1}{j + 1}", float(cs.r_gamma[i, j]),
                       "shear response of the noshear selection")]
    cards += [("MCALDG", dg, "shear step of the metacal images"),
              ("RHMIN", float(rh_min), "galaxies have r_h above this [pix]"),
              ("NGAL", ngal, "galaxies on the noshear image")]
    cards += [(f"NGAL{k.upper()}", v, f"galaxies on the {k} image")
              for k, v in cs.ngal.items() if k != "noshear"]
    cards += [("NOBJ", len(tables["noshear"]), "objects in SHAPES"),
              ("NBOOT", int(cfg.nboot), "bootstrap resamplings")]
    for name, count in cs.counts.items():
        cards.append((f"NCUT{name[:4].upper()}", int(count),
                      f"objects removed by '{name}' (noshear)"))
    write_outputs(r, table, cards, summary, table_name="shear_mcal")
    r.log(f"{ngal} galaxies; calibrated g = ({cs.g[0]:+.4f} +- {cs.g_err[0]:.4f}, "
          f"{cs.g[1]:+.4f} +- {cs.g_err[1]:.4f}), R = [[{cs.r[0, 0]:.3f}, {cs.r[0, 1]:+.3f}], "
          f"[{cs.r[1, 0]:+.3f}, {cs.r[1, 1]:.3f}]] -> {r.output}")


TOOL = Tool(
    "ksb-shear", "shear",
    "Correct the galaxies of SHAPES for the PSF with PSFMODEL and estimate the shear "
    "with the tensor and scalar KSB estimators (Erben et al. 2001); write one row per "
    "galaxy and the weighted field means with bootstrap errors.",
    [("SHAPES", "FITS table from ksb-measure."),
     ("PSFMODEL", "PSF model from ksb-psffit for the same image.")],
    OPTIONS, run, DESCRIPTION, seed=True,
    configs=(SelectionConfig, ShearConfig, CalibrationConfig), estimate=estimate,
    outputs=("json",))


def main(argv=None):
    """Console entry point; returns the exit status."""
    return TOOL.main(argv)
