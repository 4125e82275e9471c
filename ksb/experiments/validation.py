"""The validation page: our table 4 beside the paper's, cell by cell (``make validation``).

From a SkyMaker grid's :class:`ksb.experiments.skytable.SkyTable` (every
cell's pasted weighted means and their bootstrap errors) and the paper's
numbers (:mod:`ksb.paper`), one Markdown page:

* the run: date, commit, grid (PSFs, shears, images per cell), command and
  wall time;
* the acceptance checks per PSF: galaxies per arcmin^2 against the paper's
  (within 25 %), the stars' r_h (within 0.1 px), and per estimator the
  median relative error over the six strong shears (all but (0.01, 0.007))
  against the paper's (within 5 percentage points);
* the full table: per PSF and estimator our relative error and its
  bootstrap error in every cell, the paper's below it;
* the figures, copied beside the page (recovered vs input shear, position
  angles, the dpos histograms of ``make posdiff`` when present).
"""

import os
import shutil

import numpy as np

from .. import paper
from ..fits import atomic_output
from . import grid as layout
from .skytable import ESTIMATORS

#: acceptance bounds (issue: "the paper's table, cell by cell")
DENSITY_TOL = 0.25
RH_TOL = 0.1
MEDIAN_TOL = 5.0

#: figures copied beside the page when the grid has them: file -> caption
FIGURES = (("shear_psf.png", "Recovered minus input shear per PSF (figs. 14 and 15)"),
           ("angles.png", "Position angle of the recovered shear (fig. 16)"),
           ("posdiff.png", ("Peak-to-centroid offset dpos per magnitude bin (fig. 10); the "
                            "paper cuts at 0.1 px")))


def relative_errors(t, p, name):
    """Our relative errors (per cent) and their bootstrap errors: two lists of 2 x shears
    (NaN for a cell none of whose fields finished)."""
    rel, err = [], []
    for k in t.shears:
        g1, g2, e1, e2 = t.cells[p, k][name][:4] if (p, k) in t.cells else (np.nan,) * 4
        g1t, g2t = t.gtrue[k]
        rel += [100 * (g1 - g1t) / g1t, 100 * (g2 - g2t) / g2t]
        err += [100 * e1 / abs(g1t), 100 * e2 / abs(g2t)]
    return rel, err


def paper_row(t, p, name):
    """The paper's relative errors for the grid's shears (NaN where it has none)."""
    row = paper.SKY_RELERR.get((int(p), name))
    out = []
    for k in t.shears:
        k = int(k)
        if row is None or not 1 <= k <= len(row) // 2:
            out += [np.nan, np.nan]
        else:
            out += list(row[2 * k - 2:2 * k])
    return out


def _strong(t, values):
    """Median of ``values`` (2 per shear) over the grid's shears other than shear 1."""
    v = [x for k, a, b in zip(t.shears, values[0::2], values[1::2]) if int(k) != 1
         for x in (a, b)]
    v = np.asarray(v, dtype=float)
    v = v[np.isfinite(v)]
    return float(np.median(v)) if len(v) else np.nan


def checks(t):
    """Per PSF: dict of our and the paper's density, r_h and strong-shear medians."""
    out = {}
    for p in t.psfs:
        c = {"density": t.density.get(p, np.nan),
             "density_paper": paper.SKY_DENSITY.get(int(p), np.nan),
             "rh": t.rh_star.get(p, np.nan), "rh_paper": paper.SKY_RH_STAR.get(int(p), np.nan)}
        for name, *_ in ESTIMATORS:
            rel, _ = relative_errors(t, p, name)
            c[name] = _strong(t, rel)
            c[name + "_paper"] = _strong(t, paper_row(t, p, name))
        out[p] = c
    return out


def _mark(ok):
    return "yes" if ok else "**no**"


def _f(v, fmt="{:.1f}"):
    return fmt.format(v) if np.isfinite(v) else "-"


def page(t, run):
    """The page's Markdown text.

    Parameters
    ----------
    t : ksb.experiments.skytable.SkyTable
    run : dict
        ``date``, ``commit``, ``command``, ``wall`` (str each; shown as given).
    """
    ring = any(str(i).endswith("r") for i in t.reals)
    lines = [
        "# Validation: the SkyMaker table of Erben et al. (2001), cell by cell",
        "",
        (f"Made {run.get('date', '?')} at commit {run.get('commit', '?')} by "
         f"`{run.get('command', '?')}`; grid wall time {run.get('wall', '?')}."),
        "",
        (f"Grid: PSFs {' '.join(t.psfs)}; shears {' '.join(t.shears)} (table 3); "
         f"{len(t.reals)} images per cell ({' '.join(t.reals)}"
         f"{'; Ir is the 90-degree ring twin of image I' if ring else ''}), pasted together "
         "as the paper does. Relative errors (g - g_true) / g_true in per cent; the error "
         "after +- is the bootstrap error of the cell's pasted catalogue (200 resamplings of "
         "its galaxies, weights fixed), in the same units."),
        "",
        "## Acceptance",
        "",
        (f"Density within {100 * DENSITY_TOL:.0f} % of the paper's, stellar r_h within "
         f"{RH_TOL:g} px, and per estimator the median over the strong shears (all but "
         f"(0.01, 0.007)) within {MEDIAN_TOL:g} percentage points of the paper's median."),
        "",
        ("| PSF | galaxies/arcmin^2 (paper) | ok | r_h stars (paper) | ok "
         "| scalar median (paper) | ok | tensor median (paper) | ok "
         "| tensor - scalar (paper) |"),
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for p, c in checks(t).items():
        dens_ok = abs(c["density"] / c["density_paper"] - 1) <= DENSITY_TOL
        rh_ok = abs(c["rh"] - c["rh_paper"]) <= RH_TOL
        row = [f"PSF_{p}", f"{_f(c['density'])} ({c['density_paper']:g})", _mark(dens_ok),
               f"{_f(c['rh'], '{:.2f}')} ({c['rh_paper']:.2f})", _mark(rh_ok)]
        for name, *_ in ESTIMATORS:
            ok = abs(c[name] - c[name + "_paper"]) <= MEDIAN_TOL
            row += [f"{_f(c[name])} ({_f(c[name + '_paper'])})", _mark(ok)]
        row.append(f"{_f(c['tensor'] - c['scalar'])} "
                   f"({_f(c['tensor_paper'] - c['scalar_paper'])})")
        lines.append("| " + " | ".join(row) + " |")
    lines += ["", ("The last column, the difference of the two medians, separates what the "
                   "estimators do from a shift common to both (a PSF row's calibration)."), ""]
    if ring:
        lines += [("With ring pairs the bootstrap, which resamples galaxies one by one, "
                   "does not see that a galaxy and its twin cancel each other's shape: "
                   "the errors below overstate the scatter of the cell means."), ""]
    head = ["", *[f"g{j} {t.gtrue[k][j - 1]:g}" for k in t.shears for j in (1, 2)]]
    lines += ["", "## The table", "",
              "Per PSF and estimator: ours (+- bootstrap error), then the paper's.", "",
              "| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for p in t.psfs:
        for name, *_ in ESTIMATORS:
            rel, err = relative_errors(t, p, name)
            lines.append(f"| PSF_{p} {name} | "
                         + " | ".join(f"{v:.1f} +- {e:.1f}" if np.isfinite(v) else "n/a"
                                      for v, e in zip(rel, err)) + " |")
            lines.append("| paper | " + " | ".join(_f(v) for v in paper_row(t, p, name))
                         + " |")
    lines += ["", (f"Galaxies per arcmin^2 and the stars' r_h (pix) are from shear "
                   f"{t.shears[0]}'s images, as the paper's (its shear 1)."), ""]
    left = t.left_out
    if left:
        lines += [(f"Left out: {layout.summarize(t.status, limit=len(left))}.  The cells "
                   "paste the images that finished."), ""]
    if t.gain:
        lines += ["Ring pairs (from this grid): " + "; ".join(
            f"{name}: rms per image {v[0]:.4f}, per pair {v[1]:.4f}, so a plain grid needs "
            f"{v[2]:.1f} x the images for the same error" for name, v in t.gain.items())
            + ".", ""]
    figs = run.get("figures", ())
    if figs:
        lines += ["## Figures", ""]
        for path, caption in figs:
            lines += [f"![{caption}]({path})", "", caption + ".", ""]
    return "\n".join(lines)


def write(t, md_path, grid, run):
    """Copy the grid's figures beside ``md_path`` (``validation/``) and write the page."""
    outdir = os.path.dirname(os.path.abspath(md_path))
    figdir = os.path.join(outdir, "validation")
    figs = []
    for name, caption in FIGURES:
        src = os.path.join(grid, name)
        if os.path.exists(src):
            os.makedirs(figdir, exist_ok=True)
            with atomic_output(os.path.join(figdir, name)) as tmp:
                shutil.copyfile(src, tmp)
            figs.append((f"validation/{name}", caption))
    text = page(t, dict(run, figures=figs))
    with atomic_output(md_path) as tmp, open(tmp, "w") as fh:
        fh.write(text)
    return text
