"""ksb-findpeaks against sep on the same 2048^2 field: speed and completeness.

Renders (GalSim) a 2048^2 field of exponential galaxies and Moffat stars
with known positions, sky and Gaussian noise, and a pure-noise image with the
same sky and noise.  Prints

* the wall time (best of a few runs, one thread) of ksb.detect.detect
  (background + 19 filter levels + linking) and of sep.Background +
  sep.extract;
* the number of detections each tool makes on the pure-noise image as a
  function of its threshold, and from it the thresholds that give the same
  false-detection count (10, 30, 100 per 2048^2 field);
* at those matched thresholds, each tool's completeness (a true object with
  a detection within 2 px) in magnitude bins.

Timings taken while the machine is busy are noisy.  Usage:
    bin/bench_findpeaks.py [--n 2048] [--seed 1] [--cache work/bench_findpeaks]
(one core: the executable calls :func:`ksb.bench.one_core` before numpy loads).
"""

import argparse
import itertools
import os
import sys
import time

import numpy as np
import sep

from ..detect import FindConfig, detect
from ..selection import nearest_neighbour
from ..testing.galsim_fields import match, random_field


def field(n, seed, cache):
    path = os.path.join(cache, f"field_{n}_{seed}.npz") if cache else None
    if path and os.path.exists(path):
        z = np.load(path)
        return z["image"], z["noise"], z["truth"]
    t = time.perf_counter()
    scale = (n / 2048) ** 2
    image, truth = random_field(n=n, n_gal=int(4000 * scale), n_star=int(200 * scale),
                                seed=seed, mag_range=(18.0, 25.5), star_mag_range=(16.0, 24.0))
    rng = np.random.default_rng(seed + 1000)
    noise = 170.0 + rng.normal(0, 13.0, (n, n))
    print(f"# rendered {len(truth)} objects in {time.perf_counter() - t:.1f} s", file=sys.stderr)
    if path:
        os.makedirs(cache, exist_ok=True)
        np.savez(path, image=image, noise=noise, truth=truth)
    return image, noise, truth


def best_time(fn, repeat):
    best = np.inf
    out = None
    for _ in range(repeat):
        t = time.perf_counter()
        out = fn()
        best = min(best, time.perf_counter() - t)
    return best, out


def sep_background(img):
    """sep's background of ``img``: (background-subtracted float32 image, global rms)."""
    data = np.ascontiguousarray(img, dtype=np.float32)
    bkg = sep.Background(data)
    return data - bkg, bkg.globalrms


def run_sep(img, thresh, bkg=None):
    """sep.Background + sep.extract; ``bkg`` reuses a sep_background(img) result."""
    sub, rms = bkg if bkg is not None else sep_background(img)
    return sep.extract(sub, thresh, err=rms, minarea=5)


def main(argv=None):
    ap = argparse.ArgumentParser(prog="bench_findpeaks", description=__doc__.split("\n")[0])
    ap.add_argument("--n", type=int, default=2048)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--cache", default=os.path.join("work", "bench_findpeaks"))
    args = ap.parse_args(argv)
    sep.set_extract_pixstack(10_000_000)
    sep.set_sub_object_limit(4096)
    image, noise, truth = field(args.n, args.seed, args.cache)
    n = args.n

    cfg = FindConfig()
    t_fp, det = best_time(lambda: detect(image, cfg), args.repeat)
    t_sep, objs = best_time(lambda: run_sep(image, 1.5), args.repeat)
    print(f"field {n}x{n}: {len(truth)} objects ({truth['is_star'].sum()} stars), sky 170, "
          f"sigma 13 ADU")
    print(f"time  ksb-findpeaks (nu >= 4, {len(det.rf)} levels): {t_fp:.2f} s, "
          f"{len(det.peaks)} objects")
    print(f"time  sep Background + extract (1.5 sigma, minarea 5): {t_sep:.2f} s, "
          f"{len(objs)} objects")
    print(f"ratio ksb-findpeaks / sep: {t_fp / t_sep:.1f}")

    # false detections on pure noise as a function of the threshold
    low = FindConfig(nu_min=3.0, nu_floor=2.4)  # the default floor of nu_min = 4
    nu_noise = np.sort(detect(noise, low).peaks["nu"])[::-1]
    sep_thr = np.round(np.arange(0.6, 3.01, 0.025), 3)
    noise_bkg = sep_background(noise)
    sep_false = np.array([len(run_sep(noise, t, noise_bkg)) for t in sep_thr])
    fp_field = detect(image, low).peaks
    print("\nfalse detections on the pure-noise image vs threshold")
    print("  ksb-findpeaks nu_min:   " + "  ".join(
        f"{u:.1f}:{int((nu_noise >= u).sum())}" for u in (3.5, 4.0, 4.5, 5.0, 5.5)))
    print("  sep thresh (sigma):     " + "  ".join(
        f"{t:.1f}:{int(c)}" for t, c in zip(sep_thr, sep_false)
        if abs(t * 2 - round(t * 2)) < 1e-9))

    # position accuracy of isolated, unflagged objects (no other object within 12 px)
    iso = nearest_neighbour(truth["x"], truth["y"]) > 12.0
    d2t, _ = match(det.peaks["x"], det.peaks["y"], truth["x"], truth["y"], 2.0)
    ok = (d2t >= 0) & iso[np.maximum(d2t, 0)] & (det.peaks["flags"] == 0)
    off = np.hypot(det.peaks["x"][ok] - truth["x"][d2t[ok]],
                   det.peaks["y"][ok] - truth["y"][d2t[ok]])
    nu_ok = det.peaks["nu"][ok]
    star_ok = truth["is_star"][d2t[ok]]
    print("\nposition rms (px) of isolated unflagged objects vs nu (stars | galaxies)")
    for lo, hi in ((4, 7), (7, 15), (15, 50), (50, 200), (200, np.inf)):
        row = []
        for sel_t in (star_ok, ~star_ok):
            sel = sel_t & (nu_ok >= lo) & (nu_ok < hi)
            row.append(f"{np.sqrt(np.mean(off[sel] ** 2)):.3f} (N={sel.sum()})" if sel.sum()
                       else "   -   ")
        print(f"  nu {lo:>3}-{hi:<4}  " + "  |  ".join(row))

    bins = np.arange(18.0, 25.51, 0.5)
    gal = ~truth["is_star"]
    print("\ncompleteness (detection within 2 px) at matched false-detection counts")
    for nfalse in (10, 30, 100):
        if nfalse > len(nu_noise):
            continue
        nu_cut = nu_noise[nfalse - 1]
        k = int(np.argmin(np.abs(sep_false - nfalse)))
        t_cut = sep_thr[k]
        fp = fp_field[fp_field["nu"] >= nu_cut]
        so = run_sep(image, t_cut)
        _, f_fp = match(fp["x"], fp["y"], truth["x"], truth["y"], 2.0)
        _, f_sep = match(so["x"] + 1, so["y"] + 1, truth["x"], truth["y"], 2.0)
        print(f"\n  false = {nfalse}: ksb-findpeaks nu >= {nu_cut:.2f} ({len(fp)} detections), "
              f"sep thresh = {t_cut:.2f} ({sep_false[k]} false, {len(so)} detections)")
        print(f"  overall: ksb-findpeaks {f_fp.mean():.3f}  sep {f_sep.mean():.3f}   "
              f"(galaxies {f_fp[gal].mean():.3f} vs {f_sep[gal].mean():.3f})")
        print("   mag    N   findpeaks   sep")
        for lo, hi in itertools.pairwise(bins):
            sel = gal & (truth["mag"] >= lo) & (truth["mag"] < hi)
            if sel.sum() >= 10:
                print(f"  {lo:4.1f} {sel.sum():5d}   {f_fp[sel].mean():.3f}     "
                      f"{f_sep[sel].mean():.3f}")
    return 0
