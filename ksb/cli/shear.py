"""ksb-shear SHAPES PSFMODEL -o SHEAR: PSF correction, shear estimators, field means."""

import contextlib
import json
import math

from .. import api, memory, schema
from .. import wcs as skywcs
from ..config import Option
from ..fits import atomic_output, read_table, table_rows, write_table
from ..provenance import merge
from ..psf.file import read as read_psfmodel
from ..selection import REQUIRED, SelectionConfig
from ..shear import ShearConfig
from .common import Tool

#: ksb-shear's own option (a file); the estimation's are ShearConfig's
JSON = Option("json", str, None, "", "also write the JSON summary line (as on stdout) to this "
              "file; it and SHEAR land together or not at all")

OPTIONS = SelectionConfig.options() + ShearConfig.options() + (JSON,)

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
    "|g|^2 of the knn nearest neighbours in (rg/s_rg, log10(S/N)/s_snr), s the robust "
    "(3-sigma clipped) spread of each axis over the galaxies, separately for tensor "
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
    "sign of g2."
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


def run(r):
    c = r.config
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
    line = json.dumps(summary)
    # SHEAR and the JSON file land together or not at all
    with contextlib.ExitStack() as stack:
        if c["json"]:
            tmp = stack.enter_context(atomic_output(c["json"]))
            with open(tmp, "w") as fh:
                fh.write(line + "\n")
        write_table(r.output, table, header=cards, table_name="shear", extname="SHEAR")
    print(line, flush=True)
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
    configs=(SelectionConfig, ShearConfig), estimate=estimate, outputs=("json",))


def main(argv=None):
    """Console entry point; returns the exit status."""
    return TOOL.main(argv)
