"""The paper's table 4 and its figures from a SkyMaker grid (``make table``).

Erben et al. 2001, sect. 6: for every PSF P and shear K the galaxies of all
the cell's images are pasted together ("the objects from the ten images ...
were pasted together and the means and errorbars ... obtained from this
pasted catalog"): the weighted means of the per-galaxy tensor and scalar
estimates with the weights ksb-shear assigned, errors from 200 bootstrap
resamplings of the pasted catalogue.  The true shear of each cell is the
one its catalogues carry in their header (:func:`ksb.experiments.grid.true_shear`).

:func:`build` reads the grid and computes; :func:`write` writes, in one
directory (``TAG`` the ksb-shear variant read, ``shear_TAG.{json,fits}``):

* table_TAG.md, table_TAG.csv: relative error (g - g_true) / g_true in per
  cent of g1 and g2, scalar and tensor, per PSF and shear; objects per
  arcmin^2 and the stellar r_h from the fields of the first shear (the
  paper's choice);
* cells_TAG.csv: every cell's g, error and count;
* shear_psf_TAG.png: recovered vs input shear per PSF (figs. 14
  and 15);
* angles_TAG.png: theta_true - theta vs theta_true of the shear position
  angle (fig. 16), without the weakest shear.

Without a tag the names have no suffix (table.md, ...).

With ``skip_failed`` the table is made from the fields that finished
(:func:`ksb.experiments.grid.field_status`): a cell pastes the images it
has, a cell without any is "n/a", the note says how many fields were left
out and why, and failures_TAG.csv lists them.
"""

import csv
import json
import os
from dataclasses import dataclass

import fitsio
import numpy as np

from ..errors import ConfigError, InputError
from ..fits import atomic_output, read_table
from ..plots import pyplot, save_figure
from ..shear import bootstrap_error, bootstrap_means, weighted_mean
from . import grid as layout
from .grid import field_dir, true_shear

ESTIMATORS = (("scalar", "g1_scalar", "g2_scalar", "weight_scalar"),
              ("tensor", "g1", "g2", "weight"))
#: the calibrated estimate (ksb-shear --calibration metacal): g1, g2 are R^-1 chi
#: with the field's response, so their weighted mean is the field's shear
CALIBRATED = (("metacal", "g1", "g2", "weight"),)


def estimators_of(table):
    """The estimators a shear table holds: the paper's two, or the calibrated one."""
    return ESTIMATORS if "g1_scalar" in table.dtype.names else CALIBRATED


def _need(path):
    if not os.path.exists(path):
        raise InputError("no such file (is the grid complete? make grid)", path)
    return path


def read_cell(grid, p, k, reals, base="shear"):
    """One cell: {real: per-galaxy table}, the per-field summaries, the stars' r_h."""
    tables, summaries, rh = {}, [], []
    for i in reals:
        d = field_dir(grid, p, k, i)
        with open(_need(os.path.join(d, f"{base}.json"))) as fh:
            summaries.append(json.loads(fh.read().strip().splitlines()[-1]))
        # read_table: a field whose cuts kept no galaxy has a table of zero rows
        tables[i] = read_table(_need(os.path.join(d, f"{base}.fits")))[0]
        rh.append(fitsio.read_header(_need(os.path.join(d, "psf.fits")), 0)
                  .get("RHLOCUS", np.nan))
    return tables, summaries, float(np.nanmedian(rh))


def estimator_arrays(table):
    """[(name, g (N, 2), w (N,))] of both estimators; unusable rows get weight 0."""
    out = []
    for name, c1, c2, cw in estimators_of(table):
        w = table[cw].astype(float)
        g = np.stack([table[c1], table[c2]], axis=1).astype(float)
        ok = np.isfinite(w) & np.isfinite(g).all(axis=1) & (w > 0)
        out.append((name, np.where(ok[:, None], g, 0.0), np.where(ok, w, 0.0)))
    return out


def cell_estimates(table, rng, nboot):
    """{estimator: (g1, g2, err1, err2)} for a pasted catalogue."""
    est = estimator_arrays(table)
    boots = bootstrap_means([(g, w) for _, g, w in est], nboot=nboot, rng=rng)
    out = {}
    for (name, g, w), boot in zip(est, boots):
        mean = weighted_mean(g, w)
        err = bootstrap_error(boot)
        out[name] = (mean[0], mean[1], err[0], err[1])
    return out


def _pasted_mean(tables, reals):
    """{estimator: (g1, g2)} of the images ``reals`` of a cell pasted."""
    est = estimator_arrays(np.concatenate([tables[i] for i in reals]))
    return {name: weighted_mean(g, w) for name, g, w in est}


def ring_gain(cell_tables, reals):
    """How much ring pairs save, from the grid's own images.

    With images 1, 2 and their twins 1r, 2r in every cell: the variance of
    g(1) - g(2) is twice that of one image, the variance of the difference
    of the pair means g(1+1r) - g(2+2r) twice that of one pair.  For the
    same error, plain images need var_image / var_pair / 2 times as many
    images as ring pairs do (a pair is two images).

    Parameters
    ----------
    cell_tables : dict (psf, shear) -> {real: table}
    """
    pairs = {"1", "2", "1r", "2r"}
    if not pairs <= set(reals):
        return None
    d_img, d_pair = {}, {}
    for tables in cell_tables.values():
        if not pairs <= set(tables):  # a field of the cell left out
            continue
        one, two = _pasted_mean(tables, ["1"]), _pasted_mean(tables, ["2"])
        p1, p2 = _pasted_mean(tables, ["1", "1r"]), _pasted_mean(tables, ["2", "2r"])
        for name in one:
            d_img.setdefault(name, []).append(one[name] - two[name])
            d_pair.setdefault(name, []).append(p1[name] - p2[name])
    if not d_img:
        return None
    out = {}
    for name, diffs in d_img.items():
        v_img = np.mean(np.square(diffs)) / 2
        v_pair = np.mean(np.square(d_pair[name])) / 2
        out[name] = (np.sqrt(v_img), np.sqrt(v_pair), v_img / v_pair / 2)
    return out


def strong_shears(gtrue, shears):
    """The shears of the calibrated table's summary: |g| >= 0.02 (the paper's six)."""
    return [k for k in shears if np.hypot(*gtrue[k]) >= 0.02]


def median_errors(cell_tables, gtrue, psfs, strong, nboot=200, seed=1):
    """Per PSF the median relative error of the calibrated estimate and its error.

    The error resamples the images, not the galaxies: every cell of a grid
    holds the same galaxies (image I of every PSF and shear is made from the
    catalogue of seed I, sheared), so their shape noise is common to all the
    cells, and a galaxy bootstrap per cell, which treats the cells as
    independent, would miss it.  One draw of the images (with replacement)
    serves every cell; an image and its ring twin (I, Ir) are drawn together.

    Parameters
    ----------
    cell_tables : dict (psf, shear) -> {real: table}
    gtrue : dict shear -> (g1, g2)
    psfs, strong : sequence
        The PSFs, and the shears of the median (:func:`strong_shears`).
    nboot : int
        Draws of the images.
    seed : int

    Returns
    -------
    dict psf -> (median, error)
        Per cent.
    """
    units = sorted({i.rstrip("r") for tables in cell_tables.values() for i in tables})
    sums = {}  # (p, k) -> (units, 3): sum w g1, sum w g2, sum w
    for (p, k), tables in cell_tables.items():
        s = np.zeros((len(units), 3))
        for i, table in tables.items():
            (_, g, w), = estimator_arrays(table)
            s[units.index(i.rstrip("r"))] += [*(g * w[:, None]).sum(axis=0), w.sum()]
        sums[p, k] = s
    draws = np.random.default_rng(seed).integers(0, len(units), (nboot, len(units)))
    # row 0: every image once (the table's median); then the draws' counts per image
    counts = np.vstack([np.ones(len(units)), [np.bincount(d, minlength=len(units))
                                              for d in draws]])
    out = {}
    for p in psfs:
        cells = [k for k in strong if (p, k) in sums]
        if not cells:
            continue
        rel = []  # (1 + nboot, 2 cells): 100 (g - g_true) / g_true of each draw
        for k in cells:
            tot = counts @ sums[p, k]
            with np.errstate(invalid="ignore", divide="ignore"):  # a cell drawn empty
                rel += [100 * (tot[:, j] / tot[:, 2] - gtrue[k][j]) / gtrue[k][j]
                        for j in (0, 1)]
        med = np.nanmedian(np.stack(rel, axis=1), axis=1)
        out[p] = (float(med[0]), float(np.std(med[1:], ddof=1)))
    return out


@dataclass
class SkyTable:
    """The numbers of one table: what :func:`write` writes.

    Attributes
    ----------
    psfs, shears, reals : list of str
        The grid's PSFs P, shears K and realisations I (as in its paths).
    gtrue : dict K -> (g1, g2)
        The true shear of each K, from the catalogue headers.
    cells : dict (P, K) -> {estimator: (g1, g2, err1, err2), "ngal": int}
        Only the cells with a finished field.
    density, rh_star : dict P -> float
        Galaxies used per arcmin^2 and the stars' r_h (pix), first shear.
    gain : dict or None
        :func:`ring_gain`.
    medians : dict or None
        :func:`median_errors` (the calibrated table only).
    names : tuple of str
        The estimators (the paper's scalar and tensor, or the calibrated one).
    status : list of ksb.experiments.grid.FieldStatus
        Every field, in grid order (with ``skip_failed``; else empty).
    """

    psfs: list
    shears: list
    reals: list
    gtrue: dict
    cells: dict
    density: dict
    rh_star: dict
    gain: dict
    status: list = ()
    names: tuple = ("scalar", "tensor")
    medians: dict = None

    @property
    def left_out(self):
        """The fields that did not finish."""
        return [s for s in self.status if s.state != "finished"]


def build(grid, psfs, shears, reals, nboot=200, seed=1, tag="", log=None, skip_failed=False):
    """Read the grid's fields and catalogues; return the :class:`SkyTable`.

    Parameters
    ----------
    grid : str
    psfs, shears, reals : sequence of str
    nboot : int
        Bootstrap resamplings per cell.
    seed : int
        Seed of the bootstrap (one generator, cells in order).
    tag : str
        Read ``shear_TAG.{json,fits}`` (a ksb-shear variant); "" reads shear.*.
    log : callable(str), optional
        Progress messages.
    skip_failed : bool
        Leave out the fields that did not finish (failed, or missing) instead
        of raising InputError.

    Raises
    ------
    InputError
        A field's product is missing (without ``skip_failed``), or no field
        finished.
    """
    psfs, shears, reals = list(psfs), list(shears), list(reals)
    status = layout.grid_status(grid, psfs, shears, reals, tag) if skip_failed else []
    done = {(s.p, s.k): [] for s in status}
    for s in status:
        if s.state == "finished":
            done[s.p, s.k].append(s.i)
    if skip_failed and not any(done.values()):
        raise InputError(f"no field finished: {layout.summarize(status, limit=3)}", grid)
    have = {(p, k): done[p, k] if skip_failed else reals for p in psfs for k in shears}
    gtrue = {}
    for k in shears:  # from every catalogue there is, whether its fields finished or not
        used = [i for i in reals if not skip_failed
                or os.path.exists(layout.catalogue_path(grid, k, i))]
        gtrue[k] = true_shear(grid, k, used) if used else (np.nan, np.nan)
    rng = np.random.default_rng(seed)
    base = f"shear_{tag}" if tag else "shear"
    cells, cell_tables, density, rh_star = {}, {}, {}, {}
    names = None
    for p in psfs:
        for k in shears:
            if not have[p, k]:
                continue
            tables, summ, rh = read_cell(grid, p, k, have[p, k], base)
            cell_tables[p, k] = tables
            table = np.concatenate(list(tables.values()))
            cells[p, k] = cell_estimates(table, rng, nboot) | {"ngal": len(table)}
            names = tuple(name for name, *_ in estimators_of(table))
            if k == shears[0]:
                hdr = fitsio.read_header(os.path.join(field_dir(grid, p, k, have[p, k][0]),
                                                      "image.fits"))
                area = hdr["NAXIS1"] * hdr["NAXIS2"] * hdr["PIXSCALE"] ** 2 / 3600.0
                density[p] = np.mean([s["ngal"] for s in summ]) / area
                rh_star[p] = rh
        if log:
            log(f"PSF_{p} done")
    names = names or ("scalar", "tensor")
    medians = None
    if names == tuple(name for name, *_ in CALIBRATED):
        medians = median_errors(cell_tables, gtrue, psfs, strong_shears(gtrue, shears),
                                nboot, seed)
    return SkyTable(psfs, shears, reals, gtrue, cells, density, rh_star,
                    ring_gain(cell_tables, reals), status, names, medians)


def markdown(t, tag=""):
    """(header, rows, note) of the paper's table: relative errors in per cent."""
    head = ["", *[f"g{j} {t.gtrue[k][j - 1]:g}" for k in t.shears for j in (1, 2)],
            "objects/arcmin^2", "r_h (stars)"]
    rows = []
    for p in t.psfs:
        for name in t.names:
            rel = []
            for k in t.shears:
                if (p, k) not in t.cells:  # every field of the cell left out
                    rel += ["n/a", "n/a"]
                    continue
                g1, g2 = t.cells[p, k][name][:2]
                g1t, g2t = t.gtrue[k]
                rel += [f"{100 * (g1 - g1t) / g1t:.2f}", f"{100 * (g2 - g2t) / g2t:.2f}"]
            rows.append([f"PSF_{p} {name}", *rel, f"{t.density.get(p, np.nan):.0f}",
                         f"{t.rh_star.get(p, np.nan):.2f}"])
    images = f"{len(t.reals)} images per cell" if not t.left_out else \
        f"up to {len(t.reals)} images per cell (cells.csv: ngal)"
    note = (f"\nRelative error (g - g_true)/g_true in per cent; {images} "
            f"pasted together; objects per arcmin^2 and stellar r_h (pix) from the first "
            f"shear's images.\n")
    if t.left_out:
        note += (f"\n{layout.summarize(t.status)} (listed in failures{'_' * bool(tag)}{tag}"
                 ".csv).\n")
    if t.medians:
        strong = strong_shears(t.gtrue, t.shears)
        note += (f"\nMedian relative error over the {len(strong)} strong shears (|g| >= 0.02), "
                 "both components, per cent: " + ", ".join(
                     f"PSF_{p} {v:+.2f} +- {e:.2f}" for p, (v, e) in t.medians.items())
                 + ".  The errors resample the images, one draw for every cell (a ring "
                 "twin with its image): all the cells are made of the same galaxies, so "
                 "their shape noise is common to every PSF and shear.\n")
    if t.gain:
        note += ("\nRing pairs (from this grid: images 1, 2 and their 90-degree twins): "
                 + "; ".join(f"{name}: rms per image {v[0]:.4f}, per pair {v[1]:.4f}, so a "
                             f"plain grid needs {v[2]:.1f} x the images for the same error"
                             for name, v in t.gain.items()) + ".\n")
    return head, rows, note


def write(t, md_path, tag="", log=None):
    """Write the table at ``md_path``, the CSVs and the figures beside it.

    Also failures_TAG.csv, the fields left out, when any were (an older one
    is removed when none were).

    Every file is written to a temporary name and renamed; the Markdown
    table (make's target) last, after the figures.  Figures are skipped,
    with a message to ``log``, when matplotlib is missing.

    Returns
    -------
    list of str
        The Markdown table's lines (header, rule, rows).
    """
    sfx = f"_{tag}" if tag else ""
    outdir = os.path.dirname(os.path.abspath(md_path))
    with atomic_output(os.path.join(outdir, f"cells{sfx}.csv")) as tmp:
        with open(tmp, "w", newline="") as fh:
            w = csv.writer(fh)
            w.writerow(["psf", "shear", "g1_true", "g2_true", "estimator", "g1", "g2",
                        "g1err", "g2err", "ngal"])
            for (p, k), c in t.cells.items():
                for name in t.names:
                    w.writerow([p, k, *t.gtrue[k], name, *(f"{v:.6f}" for v in c[name]),
                                c["ngal"]])
    failures = os.path.join(outdir, f"failures{sfx}.csv")
    if t.left_out:
        with atomic_output(failures) as tmp:
            with open(tmp, "w", newline="") as fh:
                w = csv.writer(fh)
                w.writerow(["field", "state", "step", "status", "error"])
                w.writerows([s.name, s.state, s.step, s.status, s.error] for s in t.left_out)
    elif os.path.exists(failures):  # from an earlier run; every field has finished since
        os.remove(failures)
    head, rows, note = markdown(t, tag)
    with atomic_output(os.path.join(outdir, f"table{sfx}.csv")) as tmp:
        with open(tmp, "w", newline="") as fh:
            csv.writer(fh).writerows([head, *rows])
    md = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    md += ["| " + " | ".join(r) + " |" for r in rows]
    with atomic_output(md_path) as tmp:
        with open(tmp, "w") as fh:
            fh.write("\n".join(md) + "\n" + note)
        try:
            figures(t, outdir, sfx)
        except ConfigError:
            if log:
                log("matplotlib not installed, no figures")
    return md


def figures(t, outdir, sfx=""):
    """shear_psf{sfx}.png and angles{sfx}.png (figs. 14-16) in ``outdir``.

    Raises
    ------
    ConfigError
        Without matplotlib.
    """
    plt = pyplot()
    psfs, shears, gtrue, cells = t.psfs, t.shears, t.gtrue, t.cells
    ncol = min(4, len(psfs))
    nrow = int(np.ceil(len(psfs) / ncol))
    fig, axes = plt.subplots(nrow, ncol, figsize=(3.2 * ncol, 3.0 * nrow), squeeze=False)
    for ax, p in zip(axes.ravel(), psfs):
        ks = [k for k in shears if (p, k) in cells]  # cells left out are not drawn
        for name in t.names:
            marker = {"tensor": "o", "scalar": "s"}.get(name, "^")
            for j, col in ((0, "C0"), (1, "C3")):
                gt = [gtrue[k][j] for k in ks]
                gm = [cells[p, k][name][j] for k in ks]
                ge = [cells[p, k][name][2 + j] for k in ks]
                ax.errorbar(gt, np.subtract(gm, gt), ge, fmt=marker, color=col, ms=3,
                            mfc="none" if name == "scalar" else col,
                            label=f"g{j + 1} {name}")
        ax.axhline(0, color="k", lw=0.5)
        ax.set_title(f"PSF_{p}")
        ax.set_xlabel("input g")
        ax.set_ylabel("recovered - input")
    axes.ravel()[0].legend(fontsize=6)
    for ax in axes.ravel()[len(psfs):]:
        ax.set_visible(False)
    fig.tight_layout()
    save_figure(fig, os.path.join(outdir, f"shear_psf{sfx}.png"))
    plt.close(fig)

    fig, ax = plt.subplots(figsize=(5, 4))
    for p in psfs:
        for name in t.names:
            marker = {"tensor": "D", "scalar": "+"}.get(name, "x")
            tt, dt = [], []
            for k in shears:
                g1, g2 = gtrue[k]
                if (p, k) not in cells or np.hypot(g1, g2) < 0.02:  # the paper omits the
                    continue                                        # weakest shear
                th_true = 0.5 * np.degrees(np.arctan2(g2, g1))
                m1, m2 = cells[p, k][name][:2]
                th = 0.5 * np.degrees(np.arctan2(m2, m1))
                tt.append(th_true)
                dt.append(th_true - th)
            ax.plot(tt, dt, marker, ms=4, label=f"PSF_{p} {name}" if p == psfs[0] else None,
                    color=f"C{int(p) % 10}")
    ax.axhline(0, color="k", lw=0.5)
    ax.set_xlabel("position angle of the input shear [deg]")
    ax.set_ylabel("theta_true - theta [deg]")
    ax.legend(fontsize=6)
    fig.tight_layout()
    save_figure(fig, os.path.join(outdir, f"angles{sfx}.png"))
    plt.close(fig)
