"""Tables, figures and the summary of the Gaussian experiment (:mod:`ksb.experiments.gauss`).

Files written to the output directory (each atomically):

* ``truevalues.{csv,md}``: noise-free field means, every galaxy (the
  paper's fig. 5);
* ``measuredvalues.{csv,md}``: with sky noise, sub-samples S/N > 2, S/N < 2,
  all, and the extra S/N cuts (fig. 6);
* ``noisevalues.{csv,md}``: bootstrap error with noise over the error of the
  same galaxies without noise (fig. 7);
* ``fits.{csv,md}``: g_meas = (1 + m) g_true + c over the seven shears, per
  PSF, noise, sample, estimator and component;
* ``weightbestfig.{csv,md}``: g vs rg per weight space (fig. 4);
* ``rganisofig.{csv,md}``: round objects, g1 = 0.25 (fig. 8);
* ``stars.csv``: <tr P*sh / tr P*sm> and <(P*sm)^-1 P*sh> vs rg per PSF;
* ``centroid.{csv,md}``: centroid rms vs S/N, measured and expected;
* ``counts.csv``: failures, P^g_s <= 0, S/N < 2 per run;
* ``summary.md``: the paper's statements of sect. 4 next to
  our numbers, the run's parameters and timing;
* ``truevalues.png``, ``measuredvalues.png``, ``noisevalues.png``,
  ``weightbestfig.png``, ``rganisofig.png`` (matplotlib, the ``plot`` extra).

CSV files start with ``#`` comment lines carrying the provenance (tool,
version, date, command line, configuration).
"""

import csv
import io
import json
import os

import numpy as np

from ..fits import atomic_output
from ..plots import pyplot, save_figure
from .gauss import WEIGHT_SPACES, sample_name

# -- derived tables -----------------------------------------------------------------

def _with_errors(rows):
    out = []
    for r in rows:
        r = dict(r)
        for k in (1, 2):
            t = r[f"g{k}_true"]
            r[f"dg{k}"] = r[f"g{k}"] - t
            r[f"rel{k}_pct"] = 100.0 * (r[f"g{k}"] - t) / t if t else np.nan
        out.append(r)
    return out


def truevalues(res):
    """Noise-free rows over every galaxy, with g - g_true and the relative error."""
    return _with_errors([r for r in res.main if r["noise"] == "none" and r["sample"] == "all"])


def measuredvalues(res):
    """Rows with sky noise for every sub-sample."""
    return _with_errors([r for r in res.main if r["noise"] == "sky"])


def noisevalues(res):
    """sigma / sigma_true: the noisy error over the noise-free error of the same galaxies."""
    free = {(r["psf"], r["g1_true"], r["g2_true"], r["sample"], r["estimator"]): r
            for r in res.main if r["noise"] == "none"}
    out = []
    for r in res.main:
        if r["noise"] != "sky":
            continue
        twin = "ok-noisy" if r["sample"] == "all" else r["sample"]
        f = free[(r["psf"], r["g1_true"], r["g2_true"], twin, r["estimator"])]
        row = {k: r[k] for k in ("psf", "g1_true", "g2_true", "sample", "estimator", "n")}
        for k in (1, 2):
            row[f"sigma{k}"] = r[f"g{k}_err"]
            row[f"sigma{k}_true"] = f[f"g{k}_err"]
            row[f"ratio{k}"] = r[f"g{k}_err"] / f[f"g{k}_err"]
        out.append(row)
    return out


def linear_fit(x, y, err):
    """g_meas = (1 + m) g_true + c by least squares; errors of m, c from ``err``.

    Unweighted (the shears share their galaxies, so their errors are
    correlated and weighting would pretend otherwise); the quoted errors
    propagate the bootstrap errors as if independent.
    """
    x, y, err = (np.asarray(v, dtype=float) for v in (x, y, err))
    a = np.column_stack([x, np.ones_like(x)])
    coef, *_ = np.linalg.lstsq(a, y, rcond=None)
    pinv = np.linalg.pinv(a)
    cov = (pinv * err[None, :] ** 2) @ pinv.T
    return coef[0] - 1.0, coef[1], np.sqrt(cov[0, 0]), np.sqrt(cov[1, 1])


def fits(res):
    """m and c per (noise, psf, sample, estimator, component) over the shears."""
    groups = {}
    for r in res.main:
        groups.setdefault((r["noise"], r["psf"], r["sample"], r["estimator"]), []).append(r)
    out = []
    for (noise, psf, sample, est), rows in groups.items():
        for k in (1, 2):
            x = [r[f"g{k}_true"] for r in rows]
            y = [r[f"g{k}"] for r in rows]
            e = [r[f"g{k}_err"] for r in rows]
            if len(rows) < 2 or not np.all(np.isfinite(y)):
                m = c = me = ce = np.nan
            else:
                m, c, me, ce = linear_fit(x, y, e)
            rel = [100.0 * (yy - xx) / xx for xx, yy in zip(x, y) if xx]
            out.append({"noise": noise, "psf": psf, "sample": sample, "estimator": est,
                        "component": k, "m_pct": 100 * m, "m_err_pct": 100 * me, "c": c,
                        "c_err": ce, "rel_mean_pct": float(np.mean(rel)) if rel else np.nan,
                        "rel_min_pct": float(np.min(rel)) if rel else np.nan,
                        "rel_max_pct": float(np.max(rel)) if rel else np.nan,
                        "n_mean": float(np.mean([r["n"] for r in rows]))})
    return out


def star_rows(res):
    rows = []
    for psf, s in res.stars.items():
        for i, rg in enumerate(s.rg):
            rows.append({"psf": psf, "rg": rg, "trace_ratio": s.ratio[i],
                         "t11": s.tensor[i, 0, 0], "t12": s.tensor[i, 0, 1],
                         "t21": s.tensor[i, 1, 0], "t22": s.tensor[i, 1, 1]})
    return rows


def centroid_summary(res, psf="iso"):
    """Centroid rms per S/N bin pooled over the shears of one PSF."""
    out = {}
    for r in res.centroid:
        if r["psf"] != psf:
            continue
        key = (r["snr_lo"], r["snr_hi"])
        o = out.setdefault(key, {"n": 0, "dx2": 0.0, "dy2": 0.0, "ex2": 0.0, "ey2": 0.0})
        n = r["n"]
        o["n"] += n
        o["dx2"] += n * r["rms_dx"] ** 2
        o["dy2"] += n * r["rms_dy"] ** 2
        o["ex2"] += n * r["expected_dx"] ** 2
        o["ey2"] += n * r["expected_dy"] ** 2
    rows = []
    for (lo, hi), o in sorted(out.items()):
        n = o["n"]
        rows.append({"psf": psf, "snr_lo": lo, "snr_hi": hi, "n": n,
                     "rms_dx": np.sqrt(o["dx2"] / n), "rms_dy": np.sqrt(o["dy2"] / n),
                     "expected_dx": np.sqrt(o["ex2"] / n), "expected_dy": np.sqrt(o["ey2"] / n)})
    return rows


# -- writing ------------------------------------------------------------------------

def _fmt(v):
    if isinstance(v, (bool, np.bool_)):
        return str(bool(v))
    if isinstance(v, (int, np.integer)):
        return str(int(v))
    if isinstance(v, (float, np.floating)):
        return f"{float(v):.6g}"
    return str(v)


def csv_text(rows, comments=()):
    """CSV with ``#`` comment lines first; columns in the first row's order."""
    buf = io.StringIO()
    for c in comments:
        buf.write(f"# {c}\n")
    if rows:
        w = csv.writer(buf, lineterminator="\n")
        names = list(rows[0])
        w.writerow(names)
        for r in rows:
            w.writerow([_fmt(r.get(k, "")) for k in names])
    return buf.getvalue()


def markdown_table(rows, columns=None, digits=None):
    """A Markdown table of ``rows`` (dicts); ``digits`` maps column -> format spec."""
    if not rows:
        return "(no rows)\n"
    columns = columns or list(rows[0])
    digits = digits or {}
    lines = ["| " + " | ".join(columns) + " |", "|" + "---|" * len(columns)]
    for r in rows:
        cells = []
        for c in columns:
            v = r.get(c, "")
            spec = digits.get(c)
            if spec and isinstance(v, (float, np.floating)):
                cells.append(format(float(v), spec))
            else:
                cells.append(_fmt(v))
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def _write_text(path, text):
    with atomic_output(path) as tmp, open(tmp, "w", encoding="utf-8") as f:
        f.write(text)


G_DIGITS = {k: ".4f" for k in ("g1", "g1_err", "g2", "g2_err", "dg1", "dg2")}
G_DIGITS.update({"rel1_pct": ".1f", "rel2_pct": ".1f"})
FIT_DIGITS = {"m_pct": ".1f", "m_err_pct": ".1f", "c": ".4f", "c_err": ".4f",
              "rel_mean_pct": ".1f", "rel_min_pct": ".1f", "rel_max_pct": ".1f", "n_mean": ".0f"}


def write_tables(res, outdir, provenance=()):
    """Write every CSV / Markdown table; returns the paths written."""
    paths = []
    prov = list(provenance)
    tables = {
        "truevalues": (truevalues(res), G_DIGITS),
        "measuredvalues": (measuredvalues(res), G_DIGITS),
        "noisevalues": (noisevalues(res), {k: ".4g" for k in
                                           ("sigma1", "sigma1_true", "sigma2", "sigma2_true")}
                        | {"ratio1": ".2f", "ratio2": ".2f"}),
        "fits": (fits(res), FIT_DIGITS),
        "weightbestfig": (res.weightbest, G_DIGITS | {"rg_lo": ".2f", "rg_hi": ".2f",
                                                      "rg_mean": ".2f"}),
        "rganisofig": (res.rganiso, {k: ".4f" for k in ("a", "rg", "g1_tensor", "g2_tensor",
                                                        "g1_scalar", "g2_scalar")}),
        "centroid": (centroid_summary(res, "iso") + centroid_summary(res, "aniso"),
                     {k: ".3f" for k in ("rms_dx", "rms_dy", "expected_dx", "expected_dy")}),
    }
    for name, (rows, digits) in tables.items():
        p = os.path.join(outdir, f"{name}.csv")
        _write_text(p, csv_text(rows, prov))
        paths.append(p)
        p = os.path.join(outdir, f"{name}.md")
        _write_text(p, f"# {name}\n\n" + markdown_table(rows, digits=digits))
        paths.append(p)
    for name, rows in (("stars", star_rows(res)), ("counts", res.counts),
                       ("centroid_runs", res.centroid)):
        p = os.path.join(outdir, f"{name}.csv")
        _write_text(p, csv_text(rows, prov))
        paths.append(p)
    p = os.path.join(outdir, "result.json")
    _write_text(p, json.dumps(result_json(res), indent=1, default=_json_default) + "\n")
    paths.append(p)
    return paths


def _json_default(v):
    if isinstance(v, np.ndarray):
        return v.tolist()
    if isinstance(v, (np.floating, np.integer)):
        return v.item()
    return str(v)


def result_json(res):
    """The headline numbers (config, catalogue, stars, timing, fits) as a dict."""
    return {"config": res.config, "catalogue": res.catalogue,
            "stars": {k: {"rg_star": s.rg_star, "chi": s.chi, "q": s.q}
                      for k, s in res.stars.items()},
            "timing": res.timing, "fits": fits(res)}


# -- the paper's statements ---------------------------------------------------------

def _fit(fitrows, noise, psf, sample, est, comp=None):
    rows = [r for r in fitrows if r["noise"] == noise and r["psf"] == psf
            and r["sample"] == sample and r["estimator"] == est
            and (comp is None or r["component"] == comp)]
    m = np.mean([r["m_pct"] for r in rows])
    e = np.sqrt(np.mean([r["m_err_pct"] ** 2 for r in rows]))
    return m, e


def _m(fitrows, *key, comp=None):
    m, e = _fit(fitrows, *key, comp=comp)
    return f"{m:+.1f} +- {e:.1f} %"


def comparison_rows(res):
    """(statement, paper, ours) rows for the summary."""
    cfg = res.config
    hi = sample_name(">", cfg["snr_cut"])
    lo = sample_name("<", cfg["snr_cut"])
    fr = fits(res)
    tv = truevalues(res)
    cat = res.catalogue
    rows = [("intrinsic size sqrt(ab) (arcsec)", "0.22 +- 0.13, peaked near 0.2",
             (f"{cat['sqrtab_mean']:.3f} +- {cat['sqrtab_std']:.3f}, mode "
              f"{cat['sqrtab_mode']:.2f}, median {cat['sqrtab_median']:.3f}"))]
    small = [r for r in tv if r["psf"] == "iso" and np.hypot(r["g1_true"], r["g2_true"]) <= 0.1]
    worst = max(max(abs(r["dg1"]), abs(r["dg2"])) for r in small) if small else np.nan
    rows.append(("noise-free, iso PSF, \\|g\\| <= 0.1: max \\|g - g_true\\|", "about 0.01",
                 f"{worst:.4f}"))
    rows.append(("noise-free, iso PSF, tensor: relative error m (mean of g1, g2)",
                 "-5 .. -10 %", _m(fr, "none", "iso", "all", "tensor")))
    rows.append(("noise-free, iso PSF, scalar: m", "-10 .. -15 %",
                 _m(fr, "none", "iso", "all", "scalar")))
    rows.append(("noise-free, iso PSF: g1 vs g2 (tensor m1 / m2)", "completely equivalent",
                 (f"{_m(fr, 'none', 'iso', 'all', 'tensor', comp=1)} / "
                  f"{_m(fr, 'none', 'iso', 'all', 'tensor', comp=2)}")))
    rows.append(("noise-free, b*/a* = 0.9: g2 (tensor / scalar m2)", "as for the iso PSF",
                 (f"{_m(fr, 'none', 'aniso', 'all', 'tensor', comp=2)} / "
                  f"{_m(fr, 'none', 'aniso', 'all', 'scalar', comp=2)}")))
    rows.append(("noise-free, b*/a* = 0.9: g1 scalar m1", "comparable to the iso PSF",
                 _m(fr, "none", "aniso", "all", "scalar", comp=1)))
    an = sorted([r for r in tv if r["psf"] == "aniso" and r["estimator"] == "tensor"],
                key=lambda r: r["g1_true"])
    if an:
        low, high = an[0], an[-1]
        rows.append(("noise-free, b*/a* = 0.9: g1 tensor overestimate",
                     "about +20 % at high \\|g\\|, up to +100 % at the lowest shears",
                     (f"{high['rel1_pct']:+.0f} % at g1 = {high['g1_true']:g}, "
                      f"{low['rel1_pct']:+.0f} % at g1 = {low['g1_true']:g}; m1 = "
                      f"{_m(fr, 'none', 'aniso', 'all', 'tensor', comp=1)}")))
    for sample, paper_t, paper_s in ((hi, "no underestimate", "-10 .. -15 %"),
                                     (lo, "up to -50 %, growing with g", "about -30 %"),
                                     ("all", "-20 .. -30 %", "-10 .. -15 %")):
        rows.append((f"sky noise, iso PSF, {sample}: tensor m", paper_t,
                     _m(fr, "sky", "iso", sample, "tensor")))
        rows.append((f"sky noise, iso PSF, {sample}: scalar m", paper_s,
                     _m(fr, "sky", "iso", sample, "scalar")))
    rows.append((f"noise-free, iso PSF, the {hi} galaxies: tensor m", "-4 %",
                 _m(fr, "none", "iso", hi, "tensor")))
    for c in cfg["snr_cuts"]:
        s = sample_name(">", c)
        rows.append((f"sky noise, iso PSF, {s}: tensor / scalar m", "(not in the paper)",
                     f"{_m(fr, 'sky', 'iso', s, 'tensor')} / {_m(fr, 'sky', 'iso', s, 'scalar')}"))
    nv = noisevalues(res)
    for sample, paper in ((hi, "about 2"), (lo, "5 - 10 (caption: 3 - 5)"),
                          ("all", "about 5 (caption: 2 - 3)")):
        r = [x["ratio1"] for x in nv if x["sample"] == sample] + \
            [x["ratio2"] for x in nv if x["sample"] == sample]
        rows.append((f"error with noise / without, {sample}", paper,
                     f"{np.median(r):.2f} (median; range {np.min(r):.2f} - {np.max(r):.2f})"))
    cnt = [c for c in res.counts]
    frac = np.mean([c["snr_low"] / c["n"] for c in cnt])
    rows.append((f"fraction of objects with S/N <= {cfg['snr_cut']:g}", "more than 60 %",
                 (f"{100 * frac:.0f} % (S/N <= 0: "
                  f"{100 * np.mean([c['snr_le0'] / c['n'] for c in cnt]):.0f} %)")))
    nonf = np.mean([c["nonfinite_noisy"] / c["n"] for c in cnt])
    pg0 = np.mean([c["pg_nonpos_noisy"] / c["n"] for c in cnt])
    rows.append(("noisy objects without an estimate (Tr Q <= 0) / with P^g_s <= 0",
                 "(not stated)", f"{100 * nonf:.0f} % / {100 * pg0:.0f} %"))
    cs = centroid_summary(res, "iso")

    def pooled(sel):
        n = sum(r["n"] for r in sel)
        if not n:
            return np.nan, np.nan
        m = np.sqrt(sum(r["n"] * 0.5 * (r["rms_dx"] ** 2 + r["rms_dy"] ** 2) for r in sel) / n)
        e = np.sqrt(sum(r["n"] * 0.5 * (r["expected_dx"] ** 2 + r["expected_dy"] ** 2)
                        for r in sel) / n)
        return m, e

    m_hi, e_hi = pooled([r for r in cs if r["snr_lo"] >= cfg["snr_cut"]])
    m_lo, e_lo = pooled([r for r in cs if r["snr_hi"] <= cfg["snr_cut"]])
    rows.append((f"centroid rms per axis, {hi} (px)", "better than 1/20",
                 f"{m_hi:.3f} (linear noise theory: {e_hi:.3f})"))
    rows.append((f"centroid rms per axis, {lo} (px)", "about 1",
                 (f"{m_lo:.3f} (capped at max_shift = {cfg['max_shift']:g} px; theory "
                  f"{e_lo:.3f})")))
    wb = [r for r in res.weightbest if r["bin"] == -1 and r["estimator"] == "tensor"]
    for space in WEIGHT_SPACES:
        for s in ("all", hi):
            r = [x for x in wb if x["noise"] == "sky" and x["space"] == space
                 and x["sample"] == s]
            if r:
                r = r[0]
                rows.append(((f"round objects g1 = {r['g1_true']:g}, noisy, weights {space}, "
                             f"{s}: tensor g1"), "weighting improves on none; rg-m ~ rg-S/N best",
                             f"{r['g1']:.4f} +- {r['g1_err']:.4f}"))
    return rows


def summary_markdown(res, provenance=()):
    """The generated summary: comparisons with sect. 4, parameters, timing."""
    cfg = res.config
    out = ["# The Gaussian experiment (Erben et al. 2001, sect. 4)", ""]
    out += [f"    {p}" for p in provenance] + [""]
    c = res.catalogue
    k = cfg["oversample"]
    sampling = "point" if k == 1 else f"{k}x{k} sub-pixel"
    out.append(f"{c['n']} Stuff galaxies, {c['mag_min']:.2f} < m < {c['mag_max']:.2f}, "
               f"zero-point {cfg['magzp']:g}, sigma_sky {cfg['sigma_sky']:g} ADU, "
               f"{cfg['pixscale']:g}\"/px, a* = {cfg['psf_a']:g} px, anisotropic b*/a* = "
               f"{cfg['psf_axis_ratio']:g}; weights kNN (N = {cfg['knn']}) in (rg, S/N); "
               f"{cfg['nboot']} bootstrap resamplings; P*-correction "
               f"'{cfg['star_correction']}'; sampling "
               f"{sampling}.")
    out.append("")
    for name, s in res.stars.items():
        out.append(f"* stars {name}: rg* = {s.rg_star:.3f} px, chi* = ({s.chi[0]:.4f}, "
                   f"{s.chi[1]:.4f}), q* = ({s.q[0]:.4f}, {s.q[1]:.4f}) px^2")
    out += ["", ("m is the slope of g_meas = (1 + m) g_true + c over the seven shears (mean "
                 "of the two components unless stated); errors propagate the bootstrap errors "
                 "as if the shears were independent."), "",
            "| statement (sect. 4) | paper | ours |", "|---|---|---|"]
    for s, p, o in comparison_rows(res):
        out.append(f"| {s} | {p} | {o} |")
    out += ["", "## m and c per sample (fits.csv)", ""]
    keep = [r for r in fits(res) if r["sample"] in ("all", sample_name(">", cfg["snr_cut"]),
                                                    sample_name("<", cfg["snr_cut"]))]
    out.append(markdown_table(keep, ["noise", "psf", "sample", "estimator", "component",
                                     "m_pct", "m_err_pct", "c", "c_err", "rel_min_pct",
                                     "rel_max_pct", "n_mean"],
                              FIT_DIGITS))
    out += ["## Noise-free field means (truevalues.csv)", ""]
    out.append(markdown_table(truevalues(res), ["psf", "g1_true", "g2_true", "estimator", "n",
                                                "g1", "g1_err", "g2", "g2_err", "rel1_pct",
                                                "rel2_pct"], G_DIGITS))
    out += ["## Timing (s)", ""]
    out += [f"* {k}: {v:.1f}" for k, v in res.timing.items()]
    return "\n".join(out) + "\n"


def write_summary(res, outdir, provenance=()):
    p = os.path.join(outdir, "summary.md")
    _write_text(p, summary_markdown(res, provenance))
    return p


# -- figures ------------------------------------------------------------------------

SERIES = {("iso", "scalar"): {"marker": "x", "color": "C0", "label": "scalar, no PSF anisotropy"},
          ("iso", "tensor"): {"marker": "h", "color": "C1", "label": "tensor, no PSF anisotropy"},
          ("aniso", "scalar"): {"marker": "*", "color": "C2", "label": "scalar, b*/a* = 0.9"},
          ("aniso", "tensor"): {"marker": "p", "color": "C3", "label": "tensor, b*/a* = 0.9"}}


def _finish(fig, plt, outdir, name, paths):
    """Lay out, save (atomically) and close a figure; append its path."""
    fig.tight_layout()
    paths.append(os.path.join(outdir, name))
    save_figure(fig, paths[-1])
    plt.close(fig)


def _shear_panels(ax_pair, rows, value, ylabel, errors=True):
    for (psf, est), style in SERIES.items():
        sel = [r for r in rows if r["psf"] == psf and r["estimator"] == est]
        for k, ax in zip((1, 2), ax_pair):
            x = np.array([r[f"g{k}_true"] for r in sel]) + (0.004 if est == "scalar" else 0)
            y = np.array([value(r, k) for r in sel])
            e = np.array([r[f"g{k}_err"] for r in sel]) if errors else None
            ax.errorbar(x, y, yerr=e, ls="none", ms=6, **style)
    for k, ax in zip((1, 2), ax_pair):
        ax.axhline(0.0, color="0.5", lw=0.7)
        ax.set_xlabel(f"input g{k}")
        ax.set_ylabel(ylabel.format(k=k))


def figures(res, outdir):
    """Write the five PNG figures; returns their paths."""
    plt = pyplot()
    cfg = res.config
    paths = []

    fig, axes = plt.subplots(1, 2, figsize=(11, 4.5))
    _shear_panels(axes, truevalues(res), lambda r, k: r[f"g{k}"] - r[f"g{k}_true"],
                  "g{k} - g{k}_true")
    axes[0].legend(fontsize=8)
    fig.suptitle("noise-free Gaussians, every galaxy (Erben et al. 2001, fig. 5)")
    _finish(fig, plt, outdir, "truevalues.png", paths)

    mv = measuredvalues(res)
    order = (sample_name(">", cfg["snr_cut"]), sample_name("<", cfg["snr_cut"]), "all")
    fig, axes = plt.subplots(3, 2, figsize=(11, 11), sharex="col")
    for row, s in zip(axes, order):
        _shear_panels(row, [r for r in mv if r["sample"] == s],
                      lambda r, k: r[f"g{k}"] - r[f"g{k}_true"], f"[{s}] g{{k}} - g{{k}}_true")
    axes[0, 0].legend(fontsize=8)
    fig.suptitle(f"sky noise sigma = {cfg['sigma_sky']:g} ADU (Erben et al. 2001, fig. 6)")
    _finish(fig, plt, outdir, "measuredvalues.png", paths)

    nv = noisevalues(res)
    fig, axes = plt.subplots(3, 2, figsize=(11, 11), sharex="col")
    for row, s in zip(axes, order):
        _shear_panels(row, [r for r in nv if r["sample"] == s], lambda r, k: r[f"ratio{k}"],
                      f"[{s}] sigma / sigma_true (g{{k}})", errors=False)
        for ax in row:
            ax.set_ylim(bottom=0)
    axes[0, 0].legend(fontsize=8)
    fig.suptitle("noise amplitude of the estimators (Erben et al. 2001, fig. 7)")
    _finish(fig, plt, outdir, "noisevalues.png", paths)

    wb = [r for r in res.weightbest if r["bin"] >= 0]
    hi = sample_name(">", cfg["snr_cut"])
    cases = [("none", "rg-snr", "all", "noise-free, weights rg-S/N")]
    cases += [("sky", sp, s, f"noisy, weights {sp}, {s}") for sp in WEIGHT_SPACES
              for s in ("all", hi)]
    fig, axes = plt.subplots(3, 3, figsize=(13, 11), sharex=True, sharey=True)
    g0 = cfg["round_shear"][0]
    lim = (g0 - 0.06, g0 + 0.06)
    for ax, (noise, space, s, title) in zip(axes.ravel(), cases):
        off = 0
        for est, style in (("tensor", {"marker": "o", "color": "C1"}),
                           ("scalar", {"marker": "x", "color": "C0"})):
            sel = [r for r in wb if r["noise"] == noise and r["space"] == space
                   and r["sample"] == s and r["estimator"] == est]
            x = np.array([r["rg_mean"] for r in sel]) + (0.02 if est == "scalar" else 0.0)
            y = np.array([r["g1"] for r in sel])
            out = (y < lim[0]) | (y > lim[1])
            off += int(out.sum())
            ax.errorbar(x[~out], y[~out], yerr=np.array([r["g1_err"] for r in sel])[~out],
                        ls="none", label=est, **style)
            # off-scale bins: an arrow at the edge
            ax.plot(x[out], np.clip(y[out], *lim), ls="none", color=style["color"],
                    marker="^" if est == "tensor" else "v", ms=8)
        ax.axhline(g0, color="0.4", lw=0.8)
        ax.set_title(title + (f" ({off} bins off scale)" if off else ""), fontsize=9)
        ax.set_ylim(*lim)
    for ax in axes[-1]:
        ax.set_xlabel("rg [pix]")
    for ax in axes[:, 0]:
        ax.set_ylabel("g1")
    axes[0, 0].legend(fontsize=8)
    fig.suptitle(f"round objects, g = {tuple(cfg['round_shear'])} (Erben et al. 2001, fig. 4)")
    _finish(fig, plt, outdir, "weightbestfig.png", paths)

    fig, ax = plt.subplots(figsize=(7, 5))
    styles = {("iso", "scalar"): "-", ("iso", "tensor"): "--", ("aniso", "scalar"): (0, (8, 3)),
              ("aniso", "tensor"): "-."}
    for (psf, est), ls in styles.items():
        for f, lw, alpha in ((4, 1.6, 1.0), (1, 0.8, 0.5)):
            sel = [r for r in res.rganiso if r["psf"] == psf and r["sampling"] == f]
            if not sel:
                continue
            lab = f"{est}, {'b*/a* = 0.9' if psf == 'aniso' else 'isotropic'}" \
                + (" (fine sampling)" if f > 1 else " (0.2\" pixels)")
            ax.plot([r["rg"] for r in sel], [r[f"g1_{est}"] for r in sel], ls=ls, lw=lw,
                    alpha=alpha, color="C3" if est == "tensor" else "C0", label=lab)
    g0 = cfg["aniso_shear"][0]
    ax.axhline(g0, color="0.4", lw=0.8)
    # the tensor estimate diverges for point-like objects (P^g -> 0): clip the view
    ax.set_ylim(0.8 * g0, 1.4 * g0)
    ax.set_xscale("log")
    ax.set_xlabel("rg [0.2\" pix]")
    ax.set_ylabel("g1")
    ax.legend(fontsize=7)
    ax.set_title(f"round objects, g1 = {cfg['aniso_shear'][0]:g} (Erben et al. 2001, fig. 8)")
    _finish(fig, plt, outdir, "rganisofig.png", paths)
    return paths
