"""The per-field cost of the paper's grid, step by step (make bench-chain).

One field of ``make grid`` (PSF P, shear K, seed I) is made with the
Makefile's own command lines, each tool a whole process with ``--threads 1``
(at ``make -j2`` on two cores each field has one): ksb-stuff (the
catalogue, shared by the 8 PSFs), ksb-skymaker, ksb-findpeaks, ksb-measure,
ksb-psffit and ksb-shear.  Printed per step: the best wall and CPU seconds of
``--repeat`` runs (taken in turn), the peak memory, and the load average
before and after; then

* each tool's ``--help`` (issue 11: <= 0.3 s) and the time from its start
  to its first line on stderr (issue 11: <= 0.5 s);
* the analysis chain (findpeaks + measure + psffit + shear) per 2048^2 field
  on one core (issue 11: <= 3 s), with ``python -c "import numpy"`` as the
  floor of a process's start-up, measured in the same run, and the same chain
  on a copy of the image without its WCS cards (what importing astropy.wcs
  for the RA/Dec columns costs);
* the projected wall time of ``make -j2 table N=10`` (8 PSFs x 7 shears x 10
  seeds = 560 fields and 70 catalogues; issue 11: <= 60 min): (70 stuff +
  560 x (skymaker + chain)) / 2 jobs, the table itself not counted (seconds),
  and the share of each step in it; from the CPU seconds (a single-threaded
  step on a free core takes its CPU time) and from the wall seconds of this
  run (inflated by whatever else shares the machine).

The fields of several PSFs (--psfs) show how the cost depends on the PSF
(the detections per field).  Timings are noisy when other jobs share the
machine: the projection assumes two free cores.  Usage:
    bin/bench_chain.py [--psfs "1 5"] [--shear 2] [--seed 1] [--repeat 2] [--workdir DIR]
"""

import argparse
import os
import sys

import numpy as np

from ..paper import skymaker_shear
from . import CONFIGS
from .scaling import load, run, tool

#: the grid of make table N=10: PSFs, shears, seeds per (PSF, shear)
GRID_PSFS, GRID_SHEARS, GRID_N = 8, 7, 10
#: the analysis chain's steps (issue 11's 3 s)
CHAIN = ("ksb-findpeaks", "ksb-measure", "ksb-psffit", "ksb-shear")
#: every step of a field, in order
STEPS = ("ksb-stuff", "ksb-skymaker") + CHAIN


def commands(d, psf, shear, seed, npix=2048):
    """step -> command line of one grid field (the Makefile's, with --threads 1 -q)."""
    g1, g2 = skymaker_shear(shear)
    chain = os.path.join(CONFIGS, "chain.yaml")
    cat, image = os.path.join(d, "cat.fits"), os.path.join(d, "image.fits")
    peaks, shapes = os.path.join(d, "peaks.fits"), os.path.join(d, "shapes.fits")
    psfp = os.path.join(d, "psf.fits")
    opts = ["-q", "--threads", "1"]
    size = ["--nx", str(npix), "--ny", str(npix)]
    return {
        "ksb-stuff": [tool("ksb-stuff"), "-c", os.path.join(CONFIGS, "stuff.yaml"), "-o", cat,
                      *opts, "--seed", str(seed), "--g1", repr(g1), "--g2", repr(g2),
                      "--rotate", "0", *size],
        "ksb-skymaker": [tool("ksb-skymaker"), cat, "-c", os.path.join(CONFIGS, "skymaker.yaml"),
                         "-c", os.path.join(CONFIGS, "psf", f"psf{psf}.yaml"), "-o", image,
                         *opts, *size, "--seed", str(100000 * psf + 1000 * shear + seed)],
        "ksb-findpeaks": [tool("ksb-findpeaks"), image, "-o", peaks, "-c", chain, *opts],
        "ksb-measure": [tool("ksb-measure"), image, peaks, "-o", shapes, "-c", chain, *opts],
        "ksb-psffit": [tool("ksb-psffit"), shapes, image, "-o", psfp, "-c", chain, *opts],
        "ksb-shear": [tool("ksb-shear"), shapes, psfp, "-o", os.path.join(d, "shear.fits"),
                      "-c", chain, *opts, "--seed", "1"],
    }


#: the header cards of a celestial WCS (removed for the no-WCS timing)
WCS_KEYS = ("CTYPE1", "CTYPE2", "CRPIX1", "CRPIX2", "CRVAL1", "CRVAL2", "CD1_1", "CD1_2",
            "CD2_1", "CD2_2", "CUNIT1", "CUNIT2", "RADESYS", "EQUINOX", "LONPOLE", "LATPOLE")


def without_wcs(image, out):
    """A copy of ``image`` without its WCS cards (the tools then import no astropy)."""
    import fitsio
    data, hdr = fitsio.read(image, header=True)
    for key in WCS_KEYS:
        if key in hdr:
            hdr.delete(key)
    fitsio.write(out, data, header=hdr, clobber=True)
    return out


def chain_without_wcs(d, psf, shear, seed, repeat):
    """Best wall and CPU of the analysis chain on a copy of the field's image without WCS."""
    nd = os.path.join(d, "nowcs")
    os.makedirs(nd, exist_ok=True)
    without_wcs(os.path.join(d, "image.fits"), os.path.join(nd, "image.fits"))
    cmds = commands(nd, psf, shear, seed)
    best = {s: (np.inf, np.inf) for s in CHAIN}
    for _ in range(repeat):
        for s in CHAIN:
            wall, cpu, _ = run(cmds[s])
            best[s] = (min(best[s][0], wall), min(best[s][1], cpu))
    return best


def rows(path):
    from ..fits import read_table
    return len(read_table(path)[0])


def field_cost(d, psf, shear, seed, repeat):
    """{step: (best wall, best CPU, peak bytes)} of one field, steps run in order."""
    os.makedirs(d, exist_ok=True)
    cmds = commands(d, psf, shear, seed)
    best = {s: (np.inf, np.inf, 0) for s in STEPS}
    for _ in range(repeat):
        for s in STEPS:  # in order: each step reads what the one before wrote
            wall, cpu, peak = run(cmds[s])
            b = best[s]
            best[s] = (min(b[0], wall), min(b[1], cpu), max(b[2], peak))
    return best


def first_line(cmd, repeat):
    """Best seconds from the start of ``cmd`` to its first line on stderr with -v.

    The first line is the tool's ``start`` line, written with ``-v`` as soon as
    the options and inputs are checked (off a terminal and without -v it is
    held to the end, so that bad input stays one line): the start-up a user
    waits through before any work (issue 11: <= 0.5 s).
    """
    import subprocess
    import time
    cmd = [c for c in cmd if c != "-q"] + ["-v"]
    best = np.inf
    for _ in range(repeat):
        t0 = time.perf_counter()
        p = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
        p.stderr.readline()
        best = min(best, time.perf_counter() - t0)
        p.stderr.read()
        if p.wait():
            raise subprocess.CalledProcessError(p.returncode, cmd)
    return best


def projection(cost):
    """Seconds of make -j2 table N=10 from one field's step walls (two jobs at once)."""
    ncat = GRID_SHEARS * GRID_N
    nfield = GRID_PSFS * ncat
    total = {s: (ncat if s == "ksb-stuff" else nfield) * cost[s] for s in STEPS}
    return total, sum(total.values()) / 2.0


def main(argv=None):
    ap = argparse.ArgumentParser(prog="bench_chain", description=__doc__.split("\n")[0])
    ap.add_argument("--psfs", default="1 5", help="PSFs of the fields timed (configs/psf)")
    ap.add_argument("--shear", type=int, default=2)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--repeat", type=int, default=2)
    ap.add_argument("--workdir", default=os.path.join("work", "bench_chain"))
    args = ap.parse_args(argv)
    psfs = [int(p) for p in args.psfs.split()]
    floor = min(run([sys.executable, "-c", "import numpy"])[0] for _ in range(3))
    helps = {s: min(run([tool(s), "--help"])[0] for _ in range(3)) for s in STEPS}
    print("--help, whole process, best of 3: "
          + ", ".join(f"{s[4:]} {helps[s]:.2f} s" for s in STEPS)
          + f" (target <= 0.3 s; `python -c 'import numpy'` {floor:.2f} s)")
    per_psf = {}
    for p in psfs:
        d = os.path.join(args.workdir, f"psf{p}")
        before = load()
        cost = field_cost(d, p, args.shear, args.seed, args.repeat)
        after = load()
        per_psf[p] = cost
        nobj = rows(os.path.join(d, "peaks.fits"))
        print(f"PSF_{p}, shear {args.shear}, seed {args.seed} (2048^2, {nobj} peaks), one "
              f"core, best of {args.repeat} (load {before:.2f} -> {after:.2f}):")
        for s in STEPS:
            wall, cpu, peak = cost[s]
            print(f"  {s:14s} {wall:6.2f} s wall {cpu:6.2f} s CPU {peak / 2**20:6.0f} MB")
        chain = sum(cost[s][0] for s in CHAIN)
        chain_cpu = sum(cost[s][1] for s in CHAIN)
        print(f"  analysis chain (findpeaks + measure + psffit + shear): {chain:.2f} s wall, "
              f"{chain_cpu:.2f} s CPU (target <= 3 s; 4 x the start-up floor "
              f"`python -c 'import numpy'` {floor:.2f} s wall = {4 * floor:.2f} s)")
        cmds = commands(d, p, args.shear, args.seed)
        print("  first line of work (the start line on stderr, -v): "
              + ", ".join(f"{s[4:]} {first_line(cmds[s], args.repeat):.2f} s" for s in STEPS)
              + " (target <= 0.5 s)")
        nowcs = chain_without_wcs(d, p, args.shear, args.seed, args.repeat)
        print("  the same chain on a copy of the image without WCS (no RA/Dec, no sky-frame "
              f"shears): {sum(v[0] for v in nowcs.values()):.2f} s wall, "
              f"{sum(v[1] for v in nowcs.values()):.2f} s CPU ("
              + ", ".join(f"{s[4:]} {nowcs[s][1]:.2f}" for s in CHAIN) + " s CPU)")
    for k, label in ((1, "CPU (what two free cores would take)"), (0, "wall (this run's load)")):
        mean = {s: float(np.mean([per_psf[p][s][k] for p in psfs])) for s in STEPS}
        total, wall = projection(mean)
        print(f"\nmake -j2 table N=10 ({GRID_PSFS * GRID_SHEARS * GRID_N} fields, "
              f"{GRID_SHEARS * GRID_N} catalogues), projected from the mean {label} of PSF "
              f"{', '.join(map(str, psfs))}: {wall / 60:.1f} min (target <= 60 min); "
              "analysis chain per field "
              f"{sum(mean[s] for s in CHAIN):.2f} s; share of each step:")
        for s in sorted(STEPS, key=lambda s: -total[s]):
            print(f"  {s:14s} {total[s] / 2 / 60:6.1f} min  "
                  f"{100 * total[s] / sum(total.values()):5.1f} %")
    return 0
