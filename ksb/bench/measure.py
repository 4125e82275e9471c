"""Benchmark ksb-measure against GalSim's hsm KSB on the same objects.

Renders a field of noisy elliptical galaxies (rg 1.5-4 px) on a grid,
measures them all with ksb.measure.measure (one call, one core), and the
same objects with galsim.hsm.EstimateShear(..., shear_est='KSB') on stamps
cut from the same image.  Prints galaxies per second for both and their
ratio.  Not part of CI (make bench).

usage: bin/bench_measure.py [--n 20000] [--hsm 2000]   (one core: the
executable calls :func:`ksb.bench.one_core` before numpy loads)
"""

import argparse
import sys
import time

import galsim
import numpy as np

from ..measure import MeasureConfig, measure


def field(n_obj, rng, spacing=24):
    """A noisy image with n_obj Gaussian galaxies of sigma 1.0-2.6 px on a grid."""
    side = int(np.ceil(np.sqrt(n_obj)))
    npix = side * spacing + 2 * spacing
    img = rng.normal(100.0, 3.0, (npix, npix))
    k = np.arange(n_obj)
    cx = spacing + (k % side) * spacing + rng.uniform(-0.5, 0.5, n_obj)
    cy = spacing + (k // side) * spacing + rng.uniform(-0.5, 0.5, n_obj)
    sig = rng.uniform(1.0, 2.6, n_obj)           # observed size; rg = 1.5 sigma -> 1.5-3.9
    q = rng.uniform(0.5, 1.0, n_obj)
    th = rng.uniform(0, np.pi, n_obj)
    flux = rng.uniform(500, 5000, n_obj)
    h = 10
    ar = np.arange(-h, h + 1)
    for start in range(0, n_obj, 2000):     # render in batches (not timed)
        sl = slice(start, start + 2000)
        ix, iy = np.rint(cx[sl]).astype(int), np.rint(cy[sl]).astype(int)
        dx = ix[:, None, None] + ar[None, None, :] - cx[sl, None, None]
        dy = iy[:, None, None] + ar[None, :, None] - cy[sl, None, None]
        c, s = np.cos(th[sl])[:, None, None], np.sin(th[sl])[:, None, None]
        u, v = c * dx + s * dy, -s * dx + c * dy
        a, b = sig[sl, None, None] / np.sqrt(q[sl, None, None]), sig[sl, None, None] * np.sqrt(
            q[sl, None, None])
        stamp = flux[sl, None, None] / (2 * np.pi * a * b) * np.exp(
            -0.5 * (u**2 / a**2 + v**2 / b**2))
        rows = iy[:, None, None] + ar[None, :, None]
        cols = ix[:, None, None] + ar[None, None, :]
        np.add.at(img, (rows, cols), stamp)
    return img.astype(np.float32), cx + 1, cy + 1, 1.5 * sig  # float32, as from FITS


def bench_ksb(img, x, y, rg, repeat=3):
    cfg = MeasureConfig(centroid="iterate")  # hsm iterates its centroid too
    best = np.inf
    for _ in range(repeat):
        t0 = time.perf_counter()
        out = measure(img, x, y, rg, cfg)
        best = min(best, time.perf_counter() - t0)
    return best, out


def bench_hsm(img, x, y, rg, n):
    psf = galsim.Gaussian(sigma=1.2).drawImage(nx=25, ny=25, scale=1.0)
    h = 12
    done = 0
    t0 = time.perf_counter()
    for k in range(n):
        ix, iy = int(round(x[k] - 1)), int(round(y[k] - 1))
        stamp = galsim.Image(np.ascontiguousarray(img[iy - h:iy + h + 1, ix - h:ix + h + 1]
                                                  - 100.0), scale=1.0)
        try:
            galsim.hsm.EstimateShear(stamp, psf, shear_est="KSB", guess_sig_gal=rg[k],
                                     strict=False)
        except galsim.GalSimError:
            pass
        done += 1
    return time.perf_counter() - t0, done


def main(argv=None):
    ap = argparse.ArgumentParser(prog="bench_measure", description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=20000, help="galaxies for ksb-measure")
    ap.add_argument("--hsm", type=int, default=2000, help="galaxies for GalSim hsm (slower)")
    ap.add_argument("--seed", type=int, default=1)
    a = ap.parse_args(argv)
    rng = np.random.default_rng(a.seed)
    img, x, y, rg = field(a.n, rng)
    print(f"field {img.shape[1]}x{img.shape[0]}, {a.n} galaxies, rg {rg.min():.2f}-"
          f"{rg.max():.2f} px, one core", file=sys.stderr)
    t_ksb, out = bench_ksb(img, x, y, rg)
    rate_ksb = a.n / t_ksb
    ok = np.mean(out["flags"] == 0)
    t_hsm, n_hsm = bench_hsm(img, x, y, rg, min(a.hsm, a.n))
    rate_hsm = n_hsm / t_hsm
    print(f"ksb-measure : {rate_ksb:10.0f} galaxies/s  ({a.n} in {t_ksb:.2f} s, "
          f"{100 * ok:.1f} % unflagged)")
    print(f"GalSim hsm  : {rate_hsm:10.0f} galaxies/s  ({n_hsm} in {t_hsm:.2f} s, "
          "EstimateShear shear_est='KSB')")
    print(f"ratio       : {rate_ksb / rate_hsm:10.1f} x")
    return 0
