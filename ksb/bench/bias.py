"""The shear-bias harness (``make bias``): m, c and PSF leakage of every estimator.

Simulations the field uses to test shear estimators at the 10^-3 level
(CALIBRATION notes in the project's shared docs; Sheldon & Huff 2017):

* **+-g pairs**: each field is rendered twice by GalSim, sheared by +g and
  by -g, with the same galaxies, the same positions (sheared with the sky
  with the sky) and the same noise, and both go through the whole
  chain (ksb-findpeaks, ksb-measure, ksb-psffit, ksb-shear; ksb-metacal and
  ksb-shear --calibration metacal).  Per pair, m = (g+ - g-) / (2 g) - 1
  and c = (g+ + g-) / 2 per component: shape noise and most pixel noise
  cancel.
* **90-degree ring pairs** inside each field (every galaxy also appears
  turned by 90 degrees).
* **blended fields** (``--layout groups``, the default): 2048^2 fields with
  the galaxies in groups (blends; by default pairs 12 pixels apart), the positions
  sheared with the sky about each group's centre, stars on a locus, sky
  not subtracted; ``--layout random`` puts the galaxies anywhere (sheared
  about the field centre: galaxies far from it then move across the noise
  between +g and -g, and the pairs cancel much less noise).
* **PSF leakage** (``--alpha``): pairs with the PSF sheared by +-e_psf,
  g = 0, the same galaxies and noise: alpha = (c+ - c-) / (2 e_psf).

Three PSF families: ``round`` (Kolmogorov, 0.7"), ``optics`` (Kolmogorov x
an OpticalPSF with astigmatism and coma), ``varying`` (an anisotropy
varying across the field).  Errors: bootstrap over the pairs.  Prints one
table per PSF family with the paper's tensor and scalar estimators and the
calibrated ones side by side (``metacal``: ksb-metacal's stamps, each
object's detection kept from the unsheared image; ``metadetect``: the whole
image sheared and detected again on each of the five, which the detection's
and the blends' response needs); ``--json`` writes the numbers.

Each pair is recorded (``WORKDIR/pairs/<family>_g<K>.json``, ``_a<K>`` for
an alpha pair) once both its fields are done, and a run reuses the records
of its pairs: a killed run resumes where it stopped, and a large run can be
cut into shards (``--first-pair K --pairs N``: pairs K .. K + N - 1, seeds
seed + 1000 K), e.g. the tasks of a cluster's job array, whose records
``--combine`` makes into one table.  A record of other settings (noise,
shear, layout, ...) in the work directory is an error, not mixed in.
"""

import argparse
import json
import os
import re
import sys
import time

import numpy as np

from .. import provenance
from ..cli import metacal as metacal_cli
from ..cli import shear as shear_cli
from ..errors import InputError
from ..outputs import atomic_output
from ..testing import chain
from ..testing import galsim_shear_fields as gf

OPTICS = {"lam_over_diam": 0.12, "astig1": 0.15, "astig2": -0.1, "coma1": 0.1,
          "obscuration": 0.3}

#: estimator -> keys of (g1, g2) in its JSON summary
ESTIMATORS = {"tensor": ("g1", "g2"), "scalar": ("g1s", "g2s"), "metacal": ("g1", "g2"),
              "metadetect": ("g1", "g2")}

#: calibrated estimator -> (ksb-metacal's options, file stem)
CALIBRATED = {"metacal": ((), "mcal"), "metadetect": (("--mode", "image"), "mdet")}


def varying(n, e0=(0.04, -0.02)):
    """A Kolmogorov PSF whose anisotropy varies across the field (polynomial in u, v)."""
    def psf(x, y):
        u, v = (x - 0.5 * (n + 1)) / (0.5 * n), (y - 0.5 * (n + 1)) / (0.5 * n)
        return gf.kolmogorov(g1=e0[0] + 0.03 * u - 0.02 * v * v,
                             g2=e0[1] + 0.03 * v + 0.02 * u * v)
    return psf


def psf_family(name, n, e_psf=(0.0, 0.0)):
    """The PSF of a family, its anisotropy shifted by the shear e_psf (for alpha)."""
    if name == "round":
        return gf.kolmogorov(g1=e_psf[0], g2=e_psf[1])
    if name == "optics":
        psf = gf.kolmogorov(optics=OPTICS)
        return psf.shear(g1=e_psf[0], g2=e_psf[1]) if any(e_psf) else psf
    if name == "varying":
        return varying(n, e0=(0.04 + e_psf[0], -0.02 + e_psf[1]))
    raise ValueError(f"unknown PSF family {name!r}")


def spec_for(args, psf, g, seed):
    return gf.FieldSpec(n=args.n, npairs=args.npairs, nstars=args.nstars, g1=g[0], g2=g[1],
                        psf=psf, gal_mag=tuple(args.gal_mag), nsat_stars=args.nsat,
                        saturate=60000.0, noise=args.noise, seed=seed,
                        bulge_fraction=args.bulge_fraction,
                        layout=args.layout, group_size=args.group_size,
                        group_radius=args.group_radius,
                        shear_positions=(args.layout != "grid" if args.positions == "auto"
                                         else args.positions == "sheared"),
                        shear_stars=args.positions == "sheared", cell=args.cell,
                        jitter=getattr(args, "jitter", None))


def run_field(workdir, spec, args):
    """The whole chain on one field: {estimator: summary dict}."""
    peaks = chain.truth_peaks if args.truth_peaks else chain.findpeaks_peaks
    s = chain.run_chain(workdir, spec, peaks=peaks, shear_args=args.shear_args.split())
    p = s["paths"]
    out = {"tensor": s, "scalar": s}
    for est, (options, stem) in CALIBRATED.items():
        if est not in args.estimators:
            continue
        mcal = os.path.join(workdir, f"{stem}.fits")
        # fixnoise's noise image from the pair's seed: the same in its +g and -g
        # fields (it cancels in m), another in every pair (a noise image common
        # to all pairs put the galaxies of every pair on the same noise: c1 =
        # +4e-4 on noise-free fields, from that one realisation)
        st, _ = chain.run_tool(metacal_cli.main, [p["image"], p["shapes"], p["psf"], "-o", mcal,
                                                  "-q", "--seed", str(spec.seed), *options,
                                                  *args.metacal_args.split()])
        assert st == 0, f"ksb-metacal failed ({est})"
        st, text = chain.run_tool(shear_cli.main, [mcal, p["psf"], "-o",
                                                   os.path.join(workdir, f"shear_{stem}.fits"),
                                                   "-q", "--calibration", "metacal",
                                                   *args.shear_args.split(),
                                                   *args.calib_args.split()])
        assert st == 0, f"ksb-shear --calibration metacal failed ({est})"
        out[est] = json.loads(text)
    if not args.keep:
        for path in p.values():
            if path.endswith("image.fits") and os.path.exists(path):
                os.unlink(path)
    return out


def _estimates(res, est):
    k1, k2 = ESTIMATORS[est]
    r = res[est]
    return np.array([r[k1], r[k2]], dtype=float), int(r["ngal"])


def bootstrap(values, fn, nboot=1000, rng=None):
    """fn(values) and its bootstrap error over the first axis (pairs)."""
    rng = rng if rng is not None else np.random.default_rng(0)
    values = np.asarray(values, dtype=float)
    est = fn(values)
    if len(values) < 2:
        return est, np.full_like(est, np.nan)
    idx = rng.integers(0, len(values), size=(nboot, len(values)))
    boot = np.array([fn(values[i]) for i in idx])
    return est, np.nanstd(boot, axis=0)


def m_and_c(gp, gm, g):
    """m (2,), c (2,) from the pair means of g+ (P, 2) and g- (P, 2)."""
    gp, gm = np.nanmean(gp, axis=0), np.nanmean(gm, axis=0)
    with np.errstate(invalid="ignore", divide="ignore"):
        m = np.where(np.asarray(g) != 0, (gp - gm) / (2.0 * np.asarray(g)) - 1.0, np.nan)
    return np.concatenate([m, 0.5 * (gp + gm)])


#: the options that make a pair what it is (its record is reused only with the same)
IDENTITY = ("n", "npairs", "nstars", "nsat", "cell", "noise", "gal_mag", "bulge_fraction",
            "layout", "positions", "group_size", "group_radius", "truth_peaks", "shear_args",
            "metacal_args", "calib_args", "seed", "estimators")


def settings(args, kind):
    """What a pair of ``kind`` ("g": +-g, "a": +-e_psf) depends on, as a dict."""
    out = {key: getattr(args, key) for key in IDENTITY}
    if getattr(args, "jitter", None) is not None:   # (records from before --jitter stay valid)
        out["jitter"] = args.jitter
    # ksb-metacal's seed (fixnoise) is the pair's, not 1 as before: older records differ
    out["metacal_seed"] = "pair"
    out["g" if kind == "g" else "alpha"] = list(args.g) if kind == "g" else args.alpha
    return out


def pair_path(args, name, kind, k):
    return os.path.join(args.workdir, "pairs", f"{name}_{kind}{k}.json")


def read_pair(path, args, kind):
    """A pair's record, or None; a record of other settings is an error."""
    if not os.path.exists(path):
        return None
    with open(path) as fh:
        rec = json.load(fh)
    mine = json.loads(json.dumps(settings(args, kind)))  # as JSON reads it back (lists)
    if rec["settings"] != mine:
        diff = sorted(k for k in mine if rec["settings"].get(k) != mine[k])
        raise InputError(f"a pair run with other settings ({', '.join(diff)}): use another "
                         "--workdir", path)
    return rec


def run_pair(name, kind, k, args):
    """One +-g (kind "g") or +-e_psf (kind "a") pair: {"+": {est: [e1, e2, ngal]}, "-": ...}.

    Its record (``WORKDIR/pairs/<family>_<kind><k>.json``, written when both
    fields are done) is reused when it exists: a run killed halfway resumes,
    and shards of the pairs run apart (``--first-pair``) combine.
    """
    path = pair_path(args, name, kind, k)
    rec = read_pair(path, args, kind)
    if rec is not None:
        return rec
    g, e = tuple(args.g), args.alpha
    seed = args.seed + 1000 * k + (500 if kind == "a" else 0)
    rec = {"settings": settings(args, kind), "version": provenance.version()}
    for sign, key in ((+1, "+"), (-1, "-")):
        if kind == "g":
            spec = spec_for(args, psf_family(name, args.n), (sign * g[0], sign * g[1]), seed)
            tag = f"{name}_{k}_{'p' if sign > 0 else 'm'}"
        else:
            spec = spec_for(args, psf_family(name, args.n, (sign * e, sign * e)), (0.0, 0.0),
                            seed)
            tag = f"{name}_a{k}_{'p' if sign > 0 else 'm'}"
        res = run_field(os.path.join(args.workdir, tag), spec, args)
        rec[key] = {}
        for est in args.estimators:
            g_est, ngal = _estimates(res, est)
            rec[key][est] = [*g_est.tolist(), ngal]
    os.makedirs(os.path.dirname(path), exist_ok=True)
    with atomic_output(path) as tmp:
        with open(tmp, "w") as fh:
            json.dump(rec, fh)
    return rec


def pairs_of(name, kind, args, log):
    """The records of this run's pairs (running the missing ones), or with
    ``--combine`` every record of the family in the work directory."""
    if args.combine:
        found = re.compile(rf"{re.escape(name)}_{kind}(\d+)\.json")
        directory = os.path.dirname(pair_path(args, name, kind, 0))
        names = os.listdir(directory) if os.path.isdir(directory) else []
        ks = sorted(int(m[1]) for m in map(found.fullmatch, names) if m)
        return [read_pair(pair_path(args, name, kind, k), args, kind) for k in ks]
    count = args.pairs if kind == "g" else args.alpha_pairs
    g = tuple(args.g)
    recs = []
    for k in range(args.first_pair, args.first_pair + count):
        rec = run_pair(name, kind, k, args)
        recs.append(rec)
        if kind == "g":
            m = {est: [(rec["+"][est][j] - rec["-"][est][j]) / (2 * g[j]) - 1 for j in (0, 1)]
                 for est in args.estimators}
            line = "  ".join(f"{est} m=({v[0]:+.4f},{v[1]:+.4f})" for est, v in m.items())
            log(f"# {name} pair {k + 1 - args.first_pair}/{count}: {line}")
        else:
            log(f"# {name} alpha pair {k + 1 - args.first_pair}/{count} done")
    return recs


def run_family(name, args, log):
    """+-g pairs (and +-e_psf pairs with --alpha) for one PSF family."""
    g = tuple(args.g)
    out = {}
    recs = pairs_of(name, "g", args, log)
    for est in args.estimators:
        if not recs:  # --pairs 0: the alpha pairs alone
            out[est] = {"ngal": 0, "pairs": 0}
            continue
        gp = np.array([r["+"][est][:2] for r in recs])
        gm = np.array([r["-"][est][:2] for r in recs])
        vals, errs = bootstrap(np.stack([gp, gm], axis=1), lambda v: m_and_c(v[:, 0], v[:, 1], g))
        out[est] = {"m1": vals[0], "m2": vals[1], "c1": vals[2], "c2": vals[3],
                    "m1_err": errs[0], "m2_err": errs[1], "c1_err": errs[2], "c2_err": errs[3],
                    "ngal": int(sum(r["+"][est][2] + r["-"][est][2] for r in recs)),
                    "pairs": len(recs), "gp": gp.tolist(), "gm": gm.tolist()}
    if args.alpha:
        e = args.alpha
        recs = pairs_of(name, "a", args, log)
        for est in args.estimators:
            if not recs:
                continue
            cp = np.array([r["+"][est][:2] for r in recs])
            cm = np.array([r["-"][est][:2] for r in recs])
            vals, errs = bootstrap(np.stack([cp, cm], axis=1),
                                   lambda v: (np.nanmean(v[:, 0], axis=0)
                                              - np.nanmean(v[:, 1], axis=0)) / (2.0 * e))
            out[est].update(alpha1=vals[0], alpha2=vals[1], alpha1_err=errs[0],
                            alpha2_err=errs[1], alpha_pairs=len(recs))
    return out


def _layout_detail(args):
    if args.layout != "grid":
        return ""
    jitter = getattr(args, "jitter", None)
    return f" (cell {args.cell}" + (f", jitter {jitter:g}" if jitter is not None else "") + ")"


def print_table(results, args, stream=None):
    stream = stream or sys.stdout  # looked up when called (a test's or a pipe's stdout)
    g = tuple(args.g)
    counts = sorted({r.get("pairs", 0) for res in results.values() for r in res.values()})
    pairs = f"{counts[0]}" if len(counts) == 1 else f"{counts[0]}-{counts[-1]}"
    acounts = sorted({r.get("alpha_pairs", 0) for res in results.values() for r in res.values()})
    alpha = (f", +-e_psf = {args.alpha:g} pairs x {acounts[-1]}" if args.alpha and acounts
             else "")
    print(f"shear bias: +-g = ({g[0]:+.3f}, {g[1]:+.3f}) pairs x {pairs}{alpha}, {args.n}^2 "
          f"fields, layout {args.layout}{_layout_detail(args)}, "
          f"noise {args.noise:g} ADU; errors: bootstrap over pairs", file=stream)
    print(f"{'PSF':8s} {'estimator':10s} {'m1':>16s} {'m2':>16s} {'c1':>16s} {'c2':>16s}"
          f"{'alpha1':>15s} {'alpha2':>15s} {'ngal':>8s}", file=stream)
    for name, res in results.items():
        for est, r in res.items():
            def f(key, w=16, p=4, r=r):
                v, e = r.get(key, np.nan), r.get(key + "_err", np.nan)
                return f"{v:+.{p}f}+-{e:.{p}f}".rjust(w)
            print(f"{name:8s} {est:10s} {f('m1')} {f('m2')} {f('c1', p=5)} {f('c2', p=5)}"
                  f"{f('alpha1', 15, 3)}{f('alpha2', 15, 3)} {r['ngal']:8d}", file=stream)


def records(args):
    """The pair records a run with these arguments makes (none with ``--combine``):
    its shard is done when they all exist."""
    if args.combine:
        return []
    out = []
    for name in args.psf:
        out += [pair_path(args, name, "g", k)
                for k in range(args.first_pair, args.first_pair + args.pairs)]
        if args.alpha:
            out += [pair_path(args, name, "a", k)
                    for k in range(args.first_pair, args.first_pair + args.alpha_pairs)]
    return out


def parser():
    """The harness's argument parser."""
    ap = argparse.ArgumentParser(prog="bias", description=__doc__.splitlines()[0])
    ap.add_argument("--psf", nargs="*", default=["round", "optics", "varying"],
                    help="PSF families (round optics varying)")
    ap.add_argument("--estimators", nargs="*",
                    default=["tensor", "scalar", "metacal", "metadetect"],
                    choices=tuple(ESTIMATORS),
                    help="the paper's tensor and scalar estimators; metacal = ksb-metacal's "
                         "stamps (--mode stamp); metadetect = its whole sheared images, "
                         "detected again (--mode image)")
    ap.add_argument("--n", type=int, default=2048, help="image side (pixels)")
    ap.add_argument("--npairs", type=int, default=2000, help="ring pairs of galaxies per field")
    ap.add_argument("--nstars", type=int, default=250)
    ap.add_argument("--nsat", type=int, default=10, help="saturated stars per field")
    ap.add_argument("--cell", type=int, default=26, help="grid cell (isolated layout), pixels")
    ap.add_argument("--jitter", type=float, default=None,
                    help="grid layout: the galaxies and stars placed within +-jitter pixels of "
                         "their cell's centre (default cell / 2 - 6: neighbours as close as "
                         "12 px, inside the weight of the larger galaxies; 0.5 isolates them "
                         "by a cell, for tests of the numerics)")
    ap.add_argument("--pairs", type=int, default=4,
                    help="+-g field pairs per PSF family (0: only the --alpha pairs)")
    ap.add_argument("--first-pair", type=int, default=0,
                    help="run pairs K .. K + pairs - 1 (their seeds: seed + 1000 K): a shard "
                         "of a larger run, e.g. one task of a cluster's job array")
    ap.add_argument("--combine", action="store_true",
                    help="run nothing: the table from every pair recorded in --workdir "
                         "(WORKDIR/pairs/*.json, each written when its two fields are done; "
                         "a run reuses the records of its pairs, so a killed run resumes)")
    ap.add_argument("--g", type=float, nargs=2, default=[0.02, 0.02])
    ap.add_argument("--noise", type=float, default=4.0, help="pixel noise sigma (ADU)")
    ap.add_argument("--gal-mag", type=float, nargs=2, default=[20.5, 24.0])
    ap.add_argument("--bulge-fraction", type=float, default=0.3)
    ap.add_argument("--layout", choices=("grid", "groups", "random"), default="groups",
                    help="galaxy positions: grid (isolated), groups (blends of group-size "
                         "galaxies within group-radius, sheared about the group centre: each "
                         "galaxy keeps its noise between +g and -g), random (blends "
                         "everywhere, sheared about the field centre)")
    ap.add_argument("--positions", choices=("auto", "sheared", "fixed"), default="auto",
                    help="whether the galaxy positions are sheared with the sky between the "
                         "+g and -g fields: 'sheared' (the whole scene sheared: about the "
                         "field centre in the grid and random layouts, stars too, so that "
                         "every galaxy has the same neighbours in both fields; about each "
                         "group's centre in the groups layout), 'fixed' (each galaxy "
                         "sheared about its own centre only), 'auto' = fixed for the grid "
                         "layout, sheared otherwise")
    ap.add_argument("--group-size", type=int, default=2)
    ap.add_argument("--group-radius", type=float, default=6.0,
                    help="pixels (half the separation of a pair)")
    ap.add_argument("--truth-peaks", action="store_true",
                    help="positions from the truth (adaptive moments) instead of ksb-findpeaks")
    ap.add_argument("--alpha", type=float, default=0.0,
                    help="also +-e_psf pairs (PSF shear e_psf in both components) for alpha")
    ap.add_argument("--alpha-pairs", type=int, default=2)
    ap.add_argument("--shear-args", default="", help="extra ksb-shear options (both paths)")
    ap.add_argument("--metacal-args", default="", help="extra ksb-metacal options")
    ap.add_argument("--calib-args", default="", help="extra options of the calibrated ksb-shear")
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--workdir", default="work/bias")
    ap.add_argument("--keep", action="store_true", help="keep the images")
    ap.add_argument("--json", default=None, help="write the results here")
    return ap


def main(argv=None):
    args = parser().parse_args(argv)
    t0 = time.time()

    def log(msg):
        print(f"{msg}  [{time.time() - t0:.0f} s]", file=sys.stderr, flush=True)

    try:
        results = {name: run_family(name, args, log) for name in args.psf}
        print_table(results, args)
        print(f"total {time.time() - t0:.0f} s", flush=True)
        if args.json:  # atomic: the shards of a job array may write it at once
            with atomic_output(args.json) as tmp:
                with open(tmp, "w") as fh:
                    json.dump({"args": vars(args), "results": results}, fh, indent=1)
    except InputError as exc:
        print(f"bias: error: {exc}", file=sys.stderr)
        return 2
    return 0
