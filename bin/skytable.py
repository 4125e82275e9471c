#!/usr/bin/env python
"""make table: the paper's table skysummarytable and figures from a grid.

For every PSF P and shear K the galaxies of all the cell's images are
pasted together (as the paper does: "the objects from the ten images ...
were pasted together and the means and errorbars ... obtained from this
pasted catalog"): the weighted means of the per-galaxy tensor and scalar
estimates with the weights ksb-shear assigned, errors from 200 bootstrap
resamplings of the pasted catalogue.  Writes, in GRID:

* table.md, table.csv: relative error (g - g_true) / g_true in per cent of
  g1 and g2, scalar and tensor, per PSF and shear; objects per arcmin^2 and
  the stellar r_h from the fields of the first shear (the paper's choice);
* cells.csv: every cell's g, error and count;
* shear_psf.png: recovered vs input shear per PSF (figures skymakerres1fig,
  skymakerres2fig);
* angles.png: theta_true - theta vs theta_true of the shear position angle
  (figure anglesfig), without the weakest shear.
"""

import argparse
import csv
import json
import os
import sys

import fitsio
import numpy as np

from ksb.fits import atomic_output
from ksb.shear import bootstrap_error, bootstrap_means, weighted_mean

ESTIMATORS = (("scalar", "g1_scalar", "g2_scalar", "weight_scalar"),
              ("tensor", "g1", "g2", "weight"))


def read_cell(grid, p, k, reals, base="shear"):
    """One cell: {real: per-galaxy table}, the per-field summaries, the stars' r_h."""
    tables, summaries, rh = {}, [], []
    for i in reals:
        d = os.path.join(grid, f"psf{p}", f"s{k}", i)
        with open(os.path.join(d, f"{base}.json")) as fh:
            summaries.append(json.loads(fh.read().strip().splitlines()[-1]))
        tables[i] = fitsio.read(os.path.join(d, f"{base}.fits"))
        rh.append(fitsio.read_header(os.path.join(d, "psf.fits"), 0).get("RHLOCUS", np.nan))
    return tables, summaries, float(np.nanmedian(rh))


def estimator_arrays(table):
    """[(name, g (N, 2), w (N,))] of both estimators; unusable rows get weight 0."""
    out = []
    for name, c1, c2, cw in ESTIMATORS:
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
    if not {"1", "2", "1r", "2r"} <= set(reals):
        return None
    d_img, d_pair = {}, {}
    for tables in cell_tables.values():
        one, two = _pasted_mean(tables, ["1"]), _pasted_mean(tables, ["2"])
        p1, p2 = _pasted_mean(tables, ["1", "1r"]), _pasted_mean(tables, ["2", "2r"])
        for name, *_ in ESTIMATORS:
            d_img.setdefault(name, []).append(one[name] - two[name])
            d_pair.setdefault(name, []).append(p1[name] - p2[name])
    out = {}
    for name in d_img:
        v_img = np.mean(np.square(d_img[name])) / 2
        v_pair = np.mean(np.square(d_pair[name])) / 2
        out[name] = (np.sqrt(v_img), np.sqrt(v_pair), v_img / v_pair / 2)
    return out


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("grid")
    ap.add_argument("--psfs", required=True)
    ap.add_argument("--shears", required=True)
    ap.add_argument("--reals", required=True)
    ap.add_argument("--nboot", type=int, default=200)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--tag", default="", help="read shear_TAG.{json,fits} (a ksb-shear "
                    "variant), write table_TAG.md etc.")
    for k in range(1, 8):
        ap.add_argument(f"--g{k}", default=None)
    a = ap.parse_args(argv)
    psfs, shears, reals = a.psfs.split(), a.shears.split(), a.reals.split()
    gtrue = {k: [float(v) for v in getattr(a, f"g{k}").split()] for k in shears}
    rng = np.random.default_rng(a.seed)
    base = f"shear_{a.tag}" if a.tag else "shear"
    sfx = f"_{a.tag}" if a.tag else ""

    cells, cell_tables, density, rh_star = {}, {}, {}, {}
    for p in psfs:
        for k in shears:
            tables, summ, rh = read_cell(a.grid, p, k, reals, base)
            cell_tables[p, k] = tables
            table = np.concatenate(list(tables.values()))
            cells[p, k] = cell_estimates(table, rng, a.nboot) | {"ngal": len(table)}
            if k == shears[0]:
                hdr = fitsio.read_header(os.path.join(a.grid, f"psf{p}", f"s{k}", reals[0],
                                                      "image.fits"))
                area = hdr["NAXIS1"] * hdr["NAXIS2"] * hdr["PIXSCALE"] ** 2 / 3600.0
                density[p] = np.mean([s["ngal"] for s in summ]) / area
                rh_star[p] = rh
        print(f"skytable: PSF_{p} done", file=sys.stderr)

    # cells.csv
    with open(os.path.join(a.grid, f"cells{sfx}.csv"), "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["psf", "shear", "g1_true", "g2_true", "estimator", "g1", "g2", "g1err",
                    "g2err", "ngal"])
        for (p, k), c in cells.items():
            for name, *_ in ESTIMATORS:
                w.writerow([p, k, *gtrue[k], name, *(f"{v:.6f}" for v in c[name]), c["ngal"]])

    # the paper's table: relative errors in per cent
    head = ["", *[f"g{j} {gtrue[k][j - 1]:g}" for k in shears for j in (1, 2)],
            "objects/arcmin^2", "r_h (stars)"]
    rows = []
    for p in psfs:
        for name, *_ in ESTIMATORS:
            rel = []
            for k in shears:
                g1, g2 = cells[p, k][name][:2]
                rel += [100 * (g1 - gtrue[k][0]) / gtrue[k][0],
                        100 * (g2 - gtrue[k][1]) / gtrue[k][1]]
            rows.append([f"PSF_{p} {name}", *(f"{v:.2f}" for v in rel),
                         f"{density[p]:.0f}", f"{rh_star[p]:.2f}"])
    with open(os.path.join(a.grid, f"table{sfx}.csv"), "w", newline="") as fh:
        csv.writer(fh).writerows([head, *rows])
    md = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    md += ["| " + " | ".join(r) + " |" for r in rows]
    note = (f"\nRelative error (g - g_true)/g_true in per cent; {len(reals)} images per cell "
            f"pasted together; objects per arcmin^2 and stellar r_h (pix) from the first "
            f"shear's images.\n")
    gain = ring_gain(cell_tables, reals)
    if gain:
        note += ("\nRing pairs (from this grid: images 1, 2 and their 90-degree twins): "
                 + "; ".join(f"{name}: rms per image {v[0]:.4f}, per pair {v[1]:.4f}, so a "
                             f"plain grid needs {v[2]:.1f} x the images for the same error"
                             for name, v in gain.items()) + ".\n")
    # the table (make's target) is renamed into place after the figures
    with atomic_output(os.path.join(a.grid, f"table{sfx}.md")) as tmp:
        with open(tmp, "w") as fh:
            fh.write("\n".join(md) + "\n" + note)
        plots(a.grid, psfs, shears, gtrue, cells, sfx)
    print("\n".join(md))
    return 0


def plots(grid, psfs, shears, gtrue, cells, sfx=""):
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        print("skytable: matplotlib not installed, no figures", file=sys.stderr)
        return
    ncol = min(4, len(psfs))
    nrow = int(np.ceil(len(psfs) / ncol))
    fig, axes = plt.subplots(nrow, ncol, figsize=(3.2 * ncol, 3.0 * nrow), squeeze=False)
    for ax, p in zip(axes.ravel(), psfs):
        for name, marker in (("tensor", "o"), ("scalar", "s")):
            for j, col in ((0, "C0"), (1, "C3")):
                gt = [gtrue[k][j] for k in shears]
                gm = [cells[p, k][name][j] for k in shears]
                ge = [cells[p, k][name][2 + j] for k in shears]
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
    fig.savefig(os.path.join(grid, f"shear_psf{sfx}.png"), dpi=110)
    plt.close(fig)

    fig, ax = plt.subplots(figsize=(5, 4))
    for p in psfs:
        for name, marker in (("tensor", "D"), ("scalar", "+")):
            tt, dt = [], []
            for k in shears:
                g1, g2 = gtrue[k]
                if np.hypot(g1, g2) < 0.02:  # the paper omits the weakest shear
                    continue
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
    fig.savefig(os.path.join(grid, f"angles{sfx}.png"), dpi=110)
    plt.close(fig)


if __name__ == "__main__":
    sys.exit(main())
