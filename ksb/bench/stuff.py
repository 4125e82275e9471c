"""Realism and speed check of ksb-stuff (make bench-stuff).

1. Stuff's own defaults (2048^2 at 0.2"/px, H0 = 70, its megaprime i band, AB;
   here GalSim's LSST i, the closest band it ships): galaxy counts per
   arcmin^2 at i < 22 ... 26 and the disk scale lengths, against the
   numbers Stuff gives (issue 6), with the magnitude cut in the observed band
   (ours) and in the reference band B_J (Stuff's).
2. The paper's field (configs/stuff.yaml: 0.206"/px, H0 = 65, I band):
   counts, and the intrinsic sizes sqrt(a b) against Erben et al. (2001),
   sect. 4: "very peaked at around 0.2 arcsec ... mean 0.22 +- 0.13".
3. Speed: a 2048^2 catalogue to I = 28 (library, and the CLI end to end).

Counts are averaged over several seeds and use galaxies inside the frame
only (Stuff also places galaxies in a 5 % margin around it).
"""

import argparse
import os
import subprocess
import sys
import tempfile
import time

import numpy as np

from ..cli.stuff import stuff_config
from ..sim.stuff import Model, StuffConfig, make_catalogue
from . import CONFIGS

STUFF_COUNTS = {22: 3.0, 23: 6.4, 24: 15.7, 25: 39.6, 26: 93.9}  # per arcmin^2, issue 6
STUFF_DISK_H = (0.108, 0.185, 0.325)  # 10/50/90 %, arcsec


def inside(cat, cfg):
    return ((cat["x"] > 0.5) & (cat["x"] < cfg.nx + 0.5)
            & (cat["y"] > 0.5) & (cat["y"] < cfg.ny + 0.5))


def counts(cats, cfg):
    area = cfg.nx * cfg.ny * (cfg.pixscale / 60.0) ** 2
    out = {}
    for m in STUFF_COUNTS:
        n = [((c["mag"] < m) & inside(c, cfg)).sum() for c in cats]
        out[m] = (np.mean(n) / area, np.std(n) / area / np.sqrt(len(n)))
    return out


def run(cfg, seeds):
    model = Model(cfg)
    return [make_catalogue(cfg, np.random.default_rng(s), model=model) for s in seeds]


def paper_config():
    return stuff_config(os.path.join(CONFIGS, "stuff.yaml"))


def main(argv=None):
    p = argparse.ArgumentParser(prog="bench_stuff", description=__doc__.splitlines()[0])
    p.add_argument("--seeds", type=int, default=4)
    args = p.parse_args(argv)
    seeds = range(1, args.seeds + 1)

    print("== 1. Stuff's defaults (i band, AB, 2048^2 x 0.2\", H0 = 70) ==")
    base = StuffConfig(band="LSST_i", magsys="AB", pixscale=0.2, h0=70.0)
    runs = {"observed-band cut (ours)": base,
            "B_J cut (as Stuff)": base.with_(limit_band="reference"),
            "B_J cut, Stuff's shapes (thin disk, uniform angle), no IGM":
                base.with_(limit_band="reference", disk_thickness=0.0,
                           inclination="uniform_angle", igm=False)}
    print(f"{'i <':>6}" + "".join(f"{m:>9d}" for m in STUFF_COUNTS) + "   per arcmin^2")
    print(f"{'Stuff':>6}" + "".join(f"{v:9.1f}" for v in STUFF_COUNTS.values()))
    for label, cfg in runs.items():
        cats = run(cfg, seeds)
        c = counts(cats, cfg)
        print(f"{'ksb':>6}" + "".join(f"{c[m][0]:9.1f}" for m in STUFF_COUNTS)
              + f"   {label}")
        print(f"{'ratio':>6}" + "".join(f"{c[m][0] / STUFF_COUNTS[m]:9.2f}"
                                        for m in STUFF_COUNTS))
        disks = np.concatenate([x["disk_h0"][(x["bt"] < 1) & inside(x, cfg)] for x in cats])
        faint = np.concatenate([x["disk_h0"][(x["bt"] < 1) & inside(x, cfg) & (x["mag"] < 26)]
                                for x in cats])
        print(f"       disk h 10/50/90 %: whole catalogue "
              f"{'/'.join(f'{v:.3f}' for v in np.percentile(disks, [10, 50, 90]))}\", "
              f"i < 26 {'/'.join(f'{v:.3f}' for v in np.percentile(faint, [10, 50, 90]))}\""
              f"  (Stuff: {'/'.join(f'{v:.3f}' for v in STUFF_DISK_H)}\")")

    print("\n== 2. The paper's field (configs/stuff.yaml: F814W Vega, 0.206\", H0 = 65) ==")
    cfg = paper_config()
    cats = run(cfg, seeds)
    c = counts(cats, cfg)
    print(f"{'I <':>6}" + "".join(f"{m:>9d}" for m in STUFF_COUNTS) + "   per arcmin^2")
    print(f"{'ksb':>6}" + "".join(f"{c[m][0]:9.1f}" for m in STUFF_COUNTS))
    for lim in (28.0, 26.0, 25.0):
        sizes, halfl = [], []
        for x in cats:
            s = x[inside(x, cfg) & (x["mag"] <= lim)]
            # the dominant component's intrinsic sqrt(a b): as scale length / effective
            # radius (the catalogue's columns), and as half-light radius (disk: 1.678 h)
            disk = s["bt"] < 0.5
            a = np.where(disk, s["disk_h0"], s["bulge_re0"])
            q = np.where(disk, s["disk_q0"], s["bulge_q0"])
            sizes.append(a * np.sqrt(q))
            halfl.append(np.where(disk, 1.67835, 1.0) * a * np.sqrt(q))
        for label, sz in (("h or re", np.concatenate(sizes)),
                          ("half-light", np.concatenate(halfl))):
            hist, edges = np.histogram(sz, bins=np.arange(0, 1.0, 0.02))
            mode = 0.5 * (edges[hist.argmax()] + edges[hist.argmax() + 1])
            print(f"  I <= {lim:4.1f}, sqrt(ab) of {label:>10}: mean {sz.mean():.3f} +- "
                  f"{sz.std():.3f}\", peak {mode:.2f}\", median {np.median(sz):.3f}\"")
    print("  (paper, sect. 4: 'very peaked at around 0.2\"', mean sqrt(ab) 0.22 +- 0.13\"; its "
          "disk profile, sect. 3,\n   exp(-1.678 r / r_d), makes r_d a half-light radius)")

    print("\n== 3. Speed: 2048^2 to I = 28 (machine shared: timings are noisy) ==")
    best_model, best_cat = np.inf, np.inf
    for s in range(3):
        t0 = time.perf_counter()
        model = Model(cfg)  # (tables from the cache after the first run)
        t1 = time.perf_counter()
        cat = make_catalogue(cfg, np.random.default_rng(s), model=model)
        t2 = time.perf_counter()
        best_model, best_cat = min(best_model, t1 - t0), min(best_cat, t2 - t1)
    print(f"  library: tables {best_model:.2f} s + catalogue {best_cat:.2f} s "
          f"= {best_model + best_cat:.2f} s for {len(cat)} galaxies (best of 3)")
    with tempfile.TemporaryDirectory() as tmp:
        exe = os.path.join(os.path.dirname(sys.executable), "ksb-stuff")
        cmd = [exe, "-c", os.path.join(CONFIGS, "stuff.yaml"),
               "-o", os.path.join(tmp, "c.fits"), "-q", "--list", os.path.join(tmp, "c.list")]
        # cold: an empty table cache (ksb.cache); warm: the cache the cold run filled
        env = dict(os.environ, KSB_CACHE=os.path.join(tmp, "cache"))
        walls = []
        for _ in range(3):
            t0 = time.perf_counter()
            subprocess.run(cmd, check=True, env=env)
            walls.append(time.perf_counter() - t0)
        print(f"  ksb-stuff CLI end to end (imports, tables, FITS + list): {walls[0]:.2f} s "
              f"with an empty table cache, {min(walls[1:]):.2f} s with it filled")
    return 0
