#!/usr/bin/env python
"""make demo: a small field with a known shear through the KSB chain.

Until the simulator lands, the demo renders its own field (Gaussian
galaxies in 90-degree ring pairs, sheared, convolved with a Gaussian PSF,
plus stars, sky and noise) and runs ksb-findpeaks -> ksb-measure ->
ksb-psffit -> ksb-shear on it, then prints input vs recovered shear.
"""

import argparse
import json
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


def run(tool, *args):
    exe = os.path.join(os.path.dirname(sys.executable), tool)
    cmd = [exe, *args]
    print("$ " + " ".join(cmd), file=sys.stderr)
    return subprocess.run(cmd, check=True, stdout=subprocess.PIPE, text=True).stdout


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--workdir", default="work/demo")
    ap.add_argument("--g1", type=float, default=0.05)
    ap.add_argument("--g2", type=float, default=-0.03)
    ap.add_argument("--seed", type=int, default=1)
    a = ap.parse_args(argv)
    os.makedirs(a.workdir, exist_ok=True)
    f = {k: os.path.join(a.workdir, f"{k}.fits") for k in ("field", "peaks", "shapes", "psf",
                                                           "shear")}
    render(f["field"], (a.g1, a.g2), a.seed)
    run("ksb-findpeaks", f["field"], "-o", f["peaks"])
    run("ksb-measure", f["field"], f["peaks"], "-o", f["shapes"])
    run("ksb-psffit", f["shapes"], f["field"], "-o", f["psf"])
    s = json.loads(run("ksb-shear", f["shapes"], f["psf"], "-o", f["shear"],
                       "--seed", str(a.seed)))
    print(f"galaxies used {s['ngal']} of {s['nobj']} objects")
    print(f"input shear          g = ({a.g1:+.4f}, {a.g2:+.4f})")
    print(f"tensor estimate      g = ({s['g1']:+.4f} +- {s['g1err']:.4f}, "
          f"{s['g2']:+.4f} +- {s['g2err']:.4f})")
    print(f"scalar estimate      g = ({s['g1s']:+.4f} +- {s['g1serr']:.4f}, "
          f"{s['g2s']:+.4f} +- {s['g2serr']:.4f})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
