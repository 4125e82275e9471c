"""ksb-findpeaks against sep: speed and completeness (make bench-findpeaks).

1. **The paper's field, whole processes** (issue 11): ksb-stuff and
   ksb-skymaker make 2048^2 fields of Erben et al. (2001) (configs/stuff.yaml,
   configs/skymaker.yaml, PSF_1..3, with the truth table) and a pure-noise
   image of the same size, sky and noise.  ``ksb-findpeaks IMAGE -o PEAKS
   -c configs/chain.yaml --threads 1`` (with --deblend merge, the default,
   and none) and a small sep script (read the FITS image with fitsio,
   sep.Background, sep.extract, write the table) run as processes, start-up,
   reading and writing included, best of a few runs taken in turn; sep at
   1.5 sigma and at the threshold that gives, on the pure-noise image, as
   many false detections as ksb-findpeaks at nu_min = 4; ksb-findpeaks also
   on a copy of the image without its WCS cards (what importing astropy.wcs
   for the RA/Dec columns costs).
2. **Completeness on those fields**: of the galaxies with I < 24 (a
   detection within 2 px, each detection credited to its nearest true
   object of I < 25), for ksb-findpeaks with and without deblending and
   for sep, at the thresholds that give 10, 30, 100 false detections on the
   pure-noise image and at ksb-findpeaks' default nu_min = 4; also the true
   objects that got two detections (deblending that splits one object).
3. **A GalSim field** (4000 exponential galaxies and 200 Moffat stars,
   sigma 13 ADU) and a pure-noise image with the same sky and noise: the
   library times (ksb.detect.detect against sep.Background + sep.extract),
   false detections against threshold, position rms of isolated objects
   and completeness in magnitude bins at matched false-detection counts.

Timings taken while the machine is busy are noisy (the load average is
printed with them).  Usage:
    bin/bench_findpeaks.py [--fields 3] [--repeat 3] [--cache work/bench_findpeaks]
(one core: the executable calls :func:`ksb.bench.one_core` before numpy loads).
"""

import argparse
import dataclasses
import itertools
import os
import subprocess
import sys
import time

import numpy as np
import sep

from ..detect import FindConfig, detect, reselect
from ..fits import read_image, read_table, write_image
from ..selection import nearest_neighbour
from ..testing.galsim_fields import match, random_field
from . import CONFIGS
from .chain import without_wcs
from .measure import best_of
from .scaling import load, tool

#: the peer as a whole process: argv = IMAGE OUT THRESH PIXSTACK (fitsio + sep only)
SEP_SCRIPT = """
import sys
import fitsio
import numpy as np
import sep

image_path, out_path, thresh, pixstack = sys.argv[1], sys.argv[2], float(sys.argv[3]), int(sys.argv[4])
data = fitsio.read(image_path)
data = np.ascontiguousarray(data, dtype=data.dtype.newbyteorder("="))
sep.set_extract_pixstack(pixstack)
sep.set_sub_object_limit(4096)
bkg = sep.Background(data)
objects = sep.extract(data - bkg, thresh, err=bkg.globalrms, minarea=5)
fitsio.write(out_path, objects, clobber=True)
"""
#: the PSFs of the paper fields (configs/psf/psfP.yaml), one per field
PSFS = (1, 2, 3)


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


def paper_field(k, cache):
    """Paper field k (PSF_k): paths of its image and truth table (made once, then cached)."""
    d = os.path.join(cache, f"paper{k}")
    image, truth = os.path.join(d, "image.fits"), os.path.join(d, "truth.fits")
    if not os.path.exists(truth):
        os.makedirs(d, exist_ok=True)
        cat = os.path.join(d, "cat.fits")
        seed = str(100 + k)
        subprocess.run([tool("ksb-stuff"), "-c", os.path.join(CONFIGS, "stuff.yaml"), "-o", cat,
                        "-q", "--seed", seed], check=True)
        subprocess.run([tool("ksb-skymaker"), cat, "-c", os.path.join(CONFIGS, "skymaker.yaml"),
                        "-c", os.path.join(CONFIGS, "psf", f"psf{PSFS[k % len(PSFS)]}.yaml"),
                        "-o", image, "--truth", truth, "-q", "--seed", seed], check=True)
    return image, truth


def noise_field(cache, shape):
    """A pure-noise image of the paper field's sky and noise (configs/skymaker.yaml)."""
    from ..cli.skymaker import sky_config
    path = os.path.join(cache, "paper_noise.fits")
    if not os.path.exists(path):
        cfg = sky_config(os.path.join(CONFIGS, "skymaker.yaml"))
        rng = np.random.default_rng(2001)
        write_image(path, cfg.sky + rng.normal(0.0, cfg.sigma, shape))
    return path


def sep_pixstack(img, thresh):
    """The smallest of sep's pixel-stack sizes (default first) with which extract works."""
    for size in (300_000, 1_000_000, 3_000_000, 10_000_000):
        sep.set_extract_pixstack(size)
        try:
            run_sep(img, thresh)
            return size
        except Exception as exc:  # sep raises a bare Exception
            if "pixel buffer full" not in str(exc):
                raise
    return size


def sep_false_counts(noise, thresholds):
    bkg = sep_background(noise)
    return np.array([len(run_sep(noise, t, bkg)) for t in thresholds])


def matched(false_counts, target):
    """Index of the threshold whose false-detection count is nearest ``target``."""
    return int(np.argmin(np.abs(np.asarray(false_counts) - target)))


def paper_speed(image, noise, repeat, cache):
    """Whole-process times of ksb-findpeaks and sep on paper field 1; prints them."""
    img = read_image(image)[0].astype(np.float32)
    nimg = read_image(noise)[0].astype(np.float32)
    chain = os.path.join(CONFIGS, "chain.yaml")
    nu_false = int((detect(nimg, FindConfig()).peaks["nu"] >= 4.0).sum())
    thr = np.round(np.arange(0.8, 2.01, 0.025), 3)
    t_match = float(thr[matched(sep_false_counts(nimg, thr), nu_false)])
    out = os.path.join(cache, "speed")
    os.makedirs(out, exist_ok=True)
    ksb = [tool("ksb-findpeaks"), image, "-o", os.path.join(out, "peaks.fits"), "-c", chain,
           "-q", "--threads", "1"]
    commands = {"ksb-findpeaks": ksb, "ksb-findpeaks --deblend none": ksb + ["--deblend",
                                                                          "none"]}
    # the same image without its WCS cards: no astropy.wcs import for RA/Dec
    bare = without_wcs(image, os.path.join(out, "image_nowcs.fits"))
    commands["ksb-findpeaks, image without WCS"] = [ksb[0], bare, *ksb[2:]]
    for t in (1.5, t_match):
        commands[f"sep {t:g} sigma"] = [sys.executable, "-c", SEP_SCRIPT, image,
                                        os.path.join(out, "sep.fits"), str(t),
                                        str(sep_pixstack(img, t))]
    commands["python -c 'import numpy'"] = [sys.executable, "-c", "import numpy"]
    before = load()
    best = best_of(commands, repeat)
    after = load()
    print(f"whole processes on paper field 1 (2048^2, PSF_1), one core, best of {repeat} "
          f"(load {before:.2f} -> {after:.2f}); sep {t_match:g} sigma gives the "
          f"{nu_false} false detections of ksb-findpeaks' nu >= 4 on the pure-noise image:")
    for name, (wall, cpu) in best.items():
        print(f"  {name:32s} {wall:6.2f} s wall {cpu:6.2f} s CPU")
    w = {k: v[0] for k, v in best.items()}
    c = {k: v[1] for k, v in best.items()}
    for t in (1.5, t_match):
        sk = f"sep {t:g} sigma"
        print(f"  ratio ksb-findpeaks / {sk}: {w['ksb-findpeaks'] / w[sk]:.2f} wall, "
              f"{c['ksb-findpeaks'] / c[sk]:.2f} CPU")
    return w["ksb-findpeaks"] / w["sep 1.5 sigma"]


def paper_completeness(fields, noise):
    """Completeness of I < 24 galaxies at matched false-detection counts; prints it."""
    nimg = read_image(noise)[0].astype(np.float32)
    low = FindConfig(nu_min=3.0, nu_floor=2.4)
    modes = ("merge", "none")
    det_noise = detect(nimg, low, keep=True)
    grid = np.round(np.arange(3.5, 5.51, 0.02), 3)
    false = {m: np.array([len(reselect(det_noise, dataclasses.replace(low, nu_min=u,
                                                                      deblend=m)))
                          for u in grid]) for m in modes}
    thr = np.round(np.arange(0.8, 2.01, 0.025), 3)
    sep_false = sep_false_counts(nimg, thr)
    default_false = int(false["merge"][matched(grid, 4.0)])
    targets = (10, 30, 100, default_false)
    rows = {t: {k: [0, 0] for k in (*modes, "sep")} for t in targets}
    dups = {t: {k: 0 for k in (*modes, "sep")} for t in targets}
    ndet = {t: {k: 0 for k in (*modes, "sep")} for t in targets}
    ngal = 0
    for image, truth_path in fields:
        img, hdr = read_image(image)
        img = img.astype(np.float32)
        truth, _ = read_table(truth_path)
        n = img.shape[0]
        inside = ((truth["x"] > 3) & (truth["x"] < n - 2) & (truth["y"] > 3)
                  & (truth["y"] < n - 2))
        tt = truth[inside & (truth["mag"] < 25)]
        sel = ~tt["is_star"] & (tt["mag"] < 24)
        ngal += int(sel.sum())
        sat = float(hdr["SATURATE"]) if "SATURATE" in hdr else None
        det = detect(img, dataclasses.replace(low, saturate=sat), keep=True)
        for t in targets:
            found = {}
            for m in modes:
                cfg = dataclasses.replace(low, saturate=sat, deblend=m,
                                          nu_min=float(grid[matched(false[m], t)]))
                p = reselect(det, cfg)
                found[m] = (p["x"], p["y"])
            so = run_sep(img, float(thr[matched(sep_false, t)]))
            found["sep"] = (so["x"] + 1, so["y"] + 1)
            for k, (x, y) in found.items():
                owner, hit = match(x, y, tt["x"], tt["y"], 2.0)
                rows[t][k][0] += int(hit[sel].sum())
                rows[t][k][1] += int(sel.sum())
                _, cnt = np.unique(owner[owner >= 0], return_counts=True)
                dups[t][k] += int((cnt > 1).sum())
                ndet[t][k] += len(x)
    print(f"\ncompleteness of the {ngal} galaxies with I < 24 on {len(fields)} paper fields "
          "(a detection within 2 px), at the thresholds that give the same false detections "
          "on the pure-noise image; in brackets the detections and the true objects (I < 25) "
          "with two of them:")
    print("  false  ksb-findpeaks (deblend merge)  ksb-findpeaks (none)    sep")
    for t in targets:
        cells = []
        for k in (*modes, "sep"):
            a, b = rows[t][k]
            cells.append(f"{a / b:.4f} ({ndet[t][k]}, {dups[t][k]})")
        note = "  <- ksb-findpeaks' nu_min = 4" if t == default_false else ""
        print(f"  {t:5d}  {cells[0]:29s}  {cells[1]:22s}  {cells[2]}{note}")
    return rows


def galsim_section(args):
    """The GalSim field: library times, false detections, positions, completeness by mag."""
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
    det_low = detect(image, low, keep=True)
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
        fp = reselect(det_low, dataclasses.replace(low, nu_min=float(nu_cut)))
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


def main(argv=None):
    ap = argparse.ArgumentParser(prog="bench_findpeaks", description=__doc__.split("\n")[0])
    ap.add_argument("--n", type=int, default=2048, help="side of the GalSim field")
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--fields", type=int, default=3, help="paper fields for the completeness")
    ap.add_argument("--no-galsim", action="store_true", help="skip the GalSim field")
    ap.add_argument("--cache", default=os.path.join("work", "bench_findpeaks"))
    args = ap.parse_args(argv)
    fields = [paper_field(k, args.cache) for k in range(max(1, args.fields))]
    noise = noise_field(args.cache, read_image(fields[0][0])[0].shape)
    paper_speed(fields[0][0], noise, args.repeat, args.cache)
    paper_completeness(fields, noise)
    if not args.no_galsim:
        print()
        galsim_section(args)
    return 0
