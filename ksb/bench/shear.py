"""Shear recovery of ksb-measure -> ksb-psffit -> ksb-shear on 2048^2 GalSim fields.

For each PSF (isotropic; a constant anisotropy; Kolmogorov x OpticalPSF with
astigmatism and coma, whose anisotropy sits in the core; a spatially varying
anisotropy) and each shear of the paper's table 3, render a
2048 x 2048 field (0.2"/px, FWHM 0.7", sky not subtracted, Gaussian noise,
stars on a locus, galaxies in 90-degree ring pairs), run the chain, and fit
g_meas = (1 + m) g_true + c per component for the tensor and the scalar
estimator, with q* at the stars' scale (the paper) and at the galaxies'
scale (ksb-shear --q-scale rg).  Prints one table; --json FILE also writes
the numbers.

Not part of CI (minutes of CPU).  Run with ``make bench-shear``.
"""

import argparse
import json
import os
import sys
import time

from ..cli import shear as shear_cli
from ..paper import SHEARS_SKYMAKER
from ..testing import chain
from ..testing import galsim_shear_fields as gf

#: the paper's shears (Erben et al. 2001, table 3)
SHEARS = list(SHEARS_SKYMAKER)

#: small shears, both signs: the linear regime of KSB's first-order estimators
SMALL = [(0.01, 0.007), (0.03, -0.05), (-0.04, 0.02), (0.05, 0.04), (-0.02, -0.03), (0.0, 0.0),
         (0.06, -0.01)]


def varying_psf(n):
    """Anisotropy varying across the field: PSF shear = polynomial in u, v."""
    def psf(x, y):
        u, v = (x - 0.5 * (n + 1)) / (0.5 * n), (y - 0.5 * (n + 1)) / (0.5 * n)
        g1 = 0.04 + 0.03 * u - 0.02 * v * v
        g2 = -0.02 + 0.03 * v + 0.02 * u * v
        return gf.kolmogorov(g1=g1, g2=g2)
    return psf


def psfs(n):
    optics = dict(lam_over_diam=0.12, astig1=0.15, astig2=-0.1, coma1=0.1, obscuration=0.3)
    return {
        "iso": gf.kolmogorov(),
        "aniso": gf.kolmogorov(g1=0.06, g2=-0.03),
        "optics": gf.kolmogorov(optics=optics),
        "varying": varying_psf(n),
    }


def main(argv=None):
    ap = argparse.ArgumentParser(prog="bench_shear", description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=2048, help="image side (pixels)")
    ap.add_argument("--npairs", type=int, default=2000, help="ring pairs per field")
    ap.add_argument("--nstars", type=int, default=250)
    ap.add_argument("--psf", nargs="*", default=None, help="subset of: iso aniso optics varying")
    ap.add_argument("--workdir", default="work/bench_shear")
    ap.add_argument("--findpeaks", action="store_true",
                    help="positions from ksb-findpeaks instead of adaptive moments at the truth")
    ap.add_argument("--shear-args", default="", help="extra ksb-shear options")
    ap.add_argument("--psffit-args", default="", help="extra ksb-psffit options")
    ap.add_argument("--shears", choices=("paper", "small"), default="paper",
                    help="the paper's shears (up to |g| = 0.34) or small ones (|g| <= 0.064)")
    ap.add_argument("--json", default=None, help="write the results here")
    args = ap.parse_args(argv)
    shears = SHEARS if args.shears == "paper" else SMALL
    peaks = chain.findpeaks_peaks if args.findpeaks else chain.truth_peaks
    allpsf = psfs(args.n)
    names = args.psf or list(allpsf)
    results = {}
    t0 = time.time()
    for name in names:
        runs = []
        for k, (g1, g2) in enumerate(shears):
            spec = gf.FieldSpec(n=args.n, npairs=args.npairs, nstars=args.nstars, g1=g1,
                                g2=g2, psf=allpsf[name], gal_mag=(20.5, 24.0),
                                nsat_stars=10, saturate=60000.0,
                                seed=1000 + k + (0 if args.shears == "paper" else 100))
            s = chain.run_chain(os.path.join(args.workdir, f"{name}_{k}"), spec, peaks=peaks,
                                shear_args=args.shear_args.split(),
                                psffit_args=args.psffit_args.split())
            run = {k2: v for k2, v in s.items() if k2 != "paths"}
            # the same catalogue corrected with q* at the galaxies' scale (Hoekstra et al.)
            p = s["paths"]
            st, out = chain.run_tool(shear_cli.main, [p["shapes"], p["psf"], "-o",
                                                      p["shear"][:-5] + "_qrg.fits", "-q",
                                                      "--q-scale", "rg",
                                                      *args.shear_args.split()])
            assert st == 0
            run["q_rg"] = json.loads(out)
            runs.append(run)
            print(f"# {name} g = ({g1:+.3f}, {g2:+.3f}): tensor ({s['g1']:+.4f} +- "
                  f"{s['g1err']:.4f}, {s['g2']:+.4f} +- {s['g2err']:.4f})  scalar "
                  f"({s['g1s']:+.4f}, {s['g2s']:+.4f})  ngal {s['ngal']}  "
                  f"[{time.time() - t0:.0f} s]", file=sys.stderr, flush=True)
        fit = {}
        for qmode in ("star", "rg"):
            for est, suffix in (("tensor", ""), ("scalar", "s")):
                for comp in (1, 2):
                    rr = [r if qmode == "star" else r["q_rg"] for r in runs]
                    gt = [g[comp - 1] for g in shears]
                    gm = [r[f"g{comp}{suffix}"] for r in rr]
                    ge = [r[f"g{comp}{suffix}err"] for r in rr]
                    m, c, sm, sc = chain.fit_m_c(gt, gm, ge)
                    fit[f"{qmode}_{est}_{comp}"] = {"m": m, "c": c, "m_err": sm, "c_err": sc}
        results[name] = {"fit": fit, "runs": runs}
    print(f"{'PSF':8s} {'q*':5s} {'estimator':9s} {'m1':>8s} {'c1':>8s} {'m2':>8s} {'c2':>8s}"
          "   (+- from the bootstrap errors of the field means)")
    for name, res in results.items():
        for qmode in ("star", "rg"):
            for est in ("tensor", "scalar"):
                f1, f2 = res["fit"][f"{qmode}_{est}_1"], res["fit"][f"{qmode}_{est}_2"]
                print(f"{name:8s} {qmode:5s} {est:9s} {f1['m']:+8.4f} {f1['c']:+8.4f} "
                      f"{f2['m']:+8.4f} {f2['c']:+8.4f}   +- {f1['m_err']:.3f} "
                      f"{f1['c_err']:.4f} {f2['m_err']:.3f} {f2['c_err']:.4f}")
    print(f"total {time.time() - t0:.0f} s (2 cores shared: timings are noisy)")
    if args.json:
        with open(args.json, "w") as fh:
            json.dump(results, fh, indent=1)
    return 0
