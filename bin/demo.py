#!/usr/bin/env python
"""make demo: a small field with a known shear, measured with ksb-measure.

Until the simulator and the PSF/shear tools land, the demo renders its own
field (Gaussian galaxies in 90-degree ring pairs, sheared, convolved with a
Gaussian PSF, plus stars, sky and noise), runs the ksb-measure command on it
with the true positions, and prints the scalar KSB estimate
<chi / P^g_s> with P^g = P^sh - P^sm tr(P*sh)/tr(P*sm) from the stars at each
galaxy's rg, next to the input shear.
"""

import argparse
import os
import subprocess
import sys

import fitsio
import numpy as np


def render(path, g, seed, n=512, psf_sigma=1.44, sky=500.0, noise=8.0):
    rng = np.random.default_rng(seed)
    yy, xx = np.mgrid[0:n, 0:n].astype(float)
    img = np.full((n, n), sky) + rng.normal(0, noise, (n, n))
    grid = np.arange(24, n - 24, 24.0)
    gx, gy = np.meshgrid(grid, grid)
    gx = gx.ravel() + rng.uniform(-0.5, 0.5, gx.size)
    gy = gy.ravel() + rng.uniform(-0.5, 0.5, gy.size)
    is_star = np.zeros(gx.size, bool)
    is_star[::9] = True
    s = np.array([[1 + g[0], g[1]], [g[1], 1 - g[0]]]) / np.sqrt(1 - g[0] ** 2 - g[1] ** 2)
    rg = np.zeros(gx.size)
    j = 0  # galaxy counter: galaxies 2i and 2i+1 are a 90-degree ring pair
    for k, (x, y) in enumerate(zip(gx, gy)):
        if is_star[k]:
            cov = np.eye(2) * psf_sigma**2
            flux = 4e4
        else:
            if j % 2 == 0:
                a, q, th = rng.uniform(1.2, 2.5), rng.uniform(0.4, 1.0), rng.uniform(0, np.pi)
                flux = rng.uniform(3e3, 2e4)
            else:
                th += np.pi / 2
            j += 1
            c, sn = np.cos(th), np.sin(th)
            rot = np.array([[c, -sn], [sn, c]])
            cov = s @ rot @ np.diag([a * a, (a * q) ** 2]) @ rot.T @ s.T + np.eye(2) * psf_sigma**2
        d = np.stack([xx - x, yy - y], -1)
        inv = np.linalg.inv(cov)
        img += flux / (2 * np.pi * np.sqrt(np.linalg.det(cov))) * np.exp(
            -0.5 * np.einsum("...i,ij,...j->...", d, inv, d))
        rg[k] = 1.566 * np.linalg.det(cov) ** 0.25  # the paper's rg for a Gaussian
    fitsio.write(path, img.astype("f4"), header=[{"name": "GAIN", "value": 1.0},
                                                 {"name": "MAGZP", "value": 30.0}], clobber=True)
    peaks = np.zeros(gx.size, dtype=[("x", "f8"), ("y", "f8"), ("rg", "f8"), ("star", "i2")])
    peaks["x"], peaks["y"], peaks["rg"], peaks["star"] = gx + 1, gy + 1, rg, is_star
    return peaks


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--workdir", default="work/demo")
    ap.add_argument("--g1", type=float, default=0.05)
    ap.add_argument("--g2", type=float, default=-0.03)
    ap.add_argument("--seed", type=int, default=1)
    a = ap.parse_args(argv)
    os.makedirs(a.workdir, exist_ok=True)
    image = os.path.join(a.workdir, "field.fits")
    peaks_path = os.path.join(a.workdir, "peaks.fits")
    shapes = os.path.join(a.workdir, "shapes.fits")
    peaks = render(image, (a.g1, a.g2), a.seed)
    fitsio.write(peaks_path, peaks, clobber=True)
    exe = os.path.join(os.path.dirname(sys.executable), "ksb-measure")
    cmd = [exe, image, peaks_path, "-o", shapes]
    print("$ " + " ".join(cmd), file=sys.stderr)
    subprocess.run(cmd, check=True)

    from ksb.measure import MeasureConfig, measure

    t = fitsio.read(shapes)
    ok = t["flags"] == 0
    gal = ok & (t["star"] == 0)
    star = ok & (t["star"] == 1)
    # stars remeasured at every galaxy's rg (Hoekstra et al. 1998)
    img = fitsio.read(image)
    sx, sy = t["x"][star], t["y"][star]
    rgs = t["rg"][gal]
    big = measure(img, np.tile(sx, rgs.size), np.tile(sy, rgs.size), np.repeat(rgs, sx.size),
                  MeasureConfig())
    ratio = ((big["psh11"] + big["psh22"]) / (big["psm11"] + big["psm22"])).reshape(
        rgs.size, sx.size)
    ratio = np.nanmean(ratio, axis=1)
    pg = 0.5 * ((t["psh11"] + t["psh22"])[gal] - ratio * (t["psm11"] + t["psm22"])[gal])
    g1 = np.mean(t["e1"][gal] / pg)
    g2 = np.mean(t["e2"][gal] / pg)
    n = gal.sum()
    e1 = np.std(t["e1"][gal] / pg) / np.sqrt(n)
    e2 = np.std(t["e2"][gal] / pg) / np.sqrt(n)
    print(f"objects {len(t)}, unflagged galaxies {n}, stars {star.sum()}")
    print(f"stars: mean chi = ({np.mean(t['e1'][star]):+.4f}, {np.mean(t['e2'][star]):+.4f})"
          " (round PSF: ~0)")
    print(f"input shear     g = ({a.g1:+.4f}, {a.g2:+.4f})")
    print(f"recovered (scalar KSB, ring pairs) g = ({g1:+.4f} +- {e1:.4f}, {g2:+.4f} +- "
          f"{e2:.4f})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
