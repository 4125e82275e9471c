"""Benchmark ksb-measure against GalSim's hsm KSB on the same objects.

Two comparisons, each in one run (the machine's load is printed with them):

1. **Whole processes** (issue 11): a 2048^2 field of 5000 noisy elliptical
   galaxies (rg 1.5-3.9 px) on a grid is written as FITS with its PEAKS
   table; ``ksb-measure IMAGE PEAKS -o SHAPES --threads 1`` runs as a
   process, and so does a small peer script that reads the same FITS image
   and table (fitsio), cuts a 25^2 stamp per object and runs
   ``galsim.hsm.EstimateShear(..., shear_est='KSB')`` on it and writes its
   results: process start, imports, reading and writing included in both.
   Best wall and CPU time of a few runs taken in turn; the ratio; the
   start-up floor (``python -c 'import numpy'``, ``ksb-measure --help``);
   and where ksb-measure's time goes (its stages timed in this process).
2. **Library calls**: ksb.measure.measure on a 20000-galaxy field against
   EstimateShear on stamps of 2000 of them, galaxies per second.

Not part of CI (make bench).

usage: bin/bench_measure.py [--n 20000] [--hsm 2000] [--whole-n 5000] [--repeat 3]
(one core: the executable calls :func:`ksb.bench.one_core` before numpy loads)
"""

import argparse
import contextlib
import os
import sys
import tempfile
import time

import galsim
import numpy as np

from .. import api, fits
from .. import measure as kernel
from ..cli import measure as measure_cli
from ..measure import MeasureConfig, measure
from .scaling import load, run, tool

#: the peer as a whole process: argv = IMAGE PEAKS OUT SKY (fitsio + GalSim only)
HSM_SCRIPT = """
import sys
import fitsio
import galsim
import numpy as np

image_path, peaks_path, out_path, sky = sys.argv[1], sys.argv[2], sys.argv[3], float(sys.argv[4])
img = fitsio.read(image_path).astype(np.float64)
peaks = fitsio.read(peaks_path, ext=1)
psf = galsim.Gaussian(sigma=1.2).drawImage(nx=25, ny=25, scale=1.0)
h = 12
out = np.zeros(len(peaks), dtype=[("e1", "f8"), ("e2", "f8"), ("flag", "i4")])
for k, (x, y, rg) in enumerate(zip(peaks["x"], peaks["y"], peaks["rg"])):
    ix, iy = int(round(x - 1)), int(round(y - 1))
    stamp = galsim.Image(img[iy - h:iy + h + 1, ix - h:ix + h + 1] - sky, scale=1.0)
    try:
        r = galsim.hsm.EstimateShear(stamp, psf, shear_est="KSB", guess_sig_gal=rg,
                                     strict=False)
        out[k] = (r.corrected_g1, r.corrected_g2, r.error_message != "")
    except galsim.GalSimError:
        out[k] = (np.nan, np.nan, 1)
fitsio.write(out_path, out, clobber=True)
"""


def field(n_obj, rng, spacing=24, npix=None):
    """A noisy image with n_obj Gaussian galaxies of sigma 1.0-2.6 px on a grid.

    ``npix``: the image's side (default: just the grid); the grid spacing is
    then the largest that fits it.
    """
    side = int(np.ceil(np.sqrt(n_obj)))
    if npix is None:
        npix = side * spacing + 2 * spacing
    else:
        spacing = npix // (side + 2)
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


def write_field(workdir, n_obj=5000, npix=2048, seed=1):
    """The whole-process field as FITS: (image path, peaks path); sky 100 ADU."""
    img, x, y, rg = field(n_obj, np.random.default_rng(seed), npix=npix)
    image, peaks = os.path.join(workdir, "image.fits"), os.path.join(workdir, "peaks.fits")
    fits.write_image(image, img)
    table = np.zeros(n_obj, dtype=[("id", "i4"), ("x", "f8"), ("y", "f8"), ("rg", "f8")])
    table["id"], table["x"], table["y"], table["rg"] = np.arange(1, n_obj + 1), x, y, rg
    fits.write_table(peaks, table)
    return image, peaks


def best_of(commands, repeat):
    """{name: (best wall, best CPU)} of whole processes, run in turn ``repeat`` times."""
    best = {name: (np.inf, np.inf) for name in commands}
    for _ in range(repeat):
        for name, cmd in commands.items():
            wall, cpu, _ = run(cmd)
            best[name] = (min(best[name][0], wall), min(best[name][1], cpu))
    return best


@contextlib.contextmanager
def stage_clock(targets):
    """Time the functions ``targets`` = [(module, name, label)] while inside (in this process)."""
    spent = {label: 0.0 for _, _, label in targets}
    saved = []
    for mod, name, label in targets:
        fn = getattr(mod, name)
        saved.append((mod, name, fn))

        def timed(*args, _fn=fn, _label=label, **kw):
            t = time.perf_counter()
            try:
                return _fn(*args, **kw)
            finally:
                spent[_label] += time.perf_counter() - t
        setattr(mod, name, timed)
    try:
        yield spent
    finally:
        for mod, name, fn in saved:
            setattr(mod, name, fn)


def stages(image, peaks, out):
    """Seconds per stage of one ksb-measure run in this process (imports already paid)."""
    targets = [(api, "read_science_image", "read image"), (api, "read_table", "read peaks"),
               (kernel, "PaddedImage", "pad image"), (kernel, "local_sky", "sky annuli"),
               (kernel, "_photometry", "flux, r_h"), (kernel, "_measure_chunk", "stamps"),
               (measure_cli, "write_table", "write shapes")]
    with stage_clock(targets) as spent:
        t = time.perf_counter()
        measure_cli.main([image, peaks, "-o", out, "-q", "--threads", "1"])
        total = time.perf_counter() - t
    spent["stamps"] -= spent["flux, r_h"]  # moments, flags, snr: the stamps minus photometry
    spent["moments etc."] = spent.pop("stamps")
    spent["other (options, tables)"] = total - sum(spent.values())
    return total, spent


def whole(n_obj, repeat):
    """Print the whole-process comparison (issue 11); returns the wall-time ratio."""
    with tempfile.TemporaryDirectory(prefix="bench_measure_") as d:
        image, peaks = write_field(d, n_obj)
        ksb = [tool("ksb-measure"), image, peaks, "-o", os.path.join(d, "shapes.fits"), "-q",
               "--threads", "1"]
        commands = {
            "ksb-measure": ksb,
            "ksb-measure --centroid iterate": ksb + ["--centroid", "iterate"],
            "GalSim hsm KSB": [sys.executable, "-c", HSM_SCRIPT, image, peaks,
                               os.path.join(d, "hsm.fits"), "100.0"],
            "python -c 'import numpy'": [sys.executable, "-c", "import numpy"],
            "ksb-measure --help": [tool("ksb-measure"), "--help"],
        }
        before = load()
        best = best_of(commands, repeat)
        after = load()
        total, spent = stages(image, peaks, os.path.join(d, "shapes2.fits"))
    hsm_wall, hsm_cpu = best["GalSim hsm KSB"]
    print(f"whole processes, 2048^2 field, {n_obj} galaxies, one core, best of {repeat} "
          f"(load {before:.2f} -> {after:.2f}):")
    for name, (wall, cpu) in best.items():
        ratio = (f"  hsm / this: {hsm_wall / wall:5.1f} x wall, {hsm_cpu / cpu:5.1f} x CPU"
                 if name.startswith("ksb-measure") and "help" not in name else "")
        print(f"  {name:32s} {wall:6.2f} s wall {cpu:6.2f} s CPU{ratio}")
    print(f"  where ksb-measure's {total:.2f} s after start-up go (in-process): "
          + ", ".join(f"{k} {v:.3f}" for k, v in spent.items()))
    return hsm_wall / best["ksb-measure"][0]


def main(argv=None):
    ap = argparse.ArgumentParser(prog="bench_measure", description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=20000, help="galaxies for ksb-measure (library)")
    ap.add_argument("--hsm", type=int, default=2000, help="galaxies for GalSim hsm (library)")
    ap.add_argument("--whole-n", type=int, default=5000,
                    help="galaxies of the 2048^2 whole-process field (0: skip it)")
    ap.add_argument("--repeat", type=int, default=3, help="whole-process runs of each")
    ap.add_argument("--seed", type=int, default=1)
    a = ap.parse_args(argv)
    if a.whole_n:
        whole(a.whole_n, a.repeat)
        print()
    rng = np.random.default_rng(a.seed)
    img, x, y, rg = field(a.n, rng)
    print(f"library calls, field {img.shape[1]}x{img.shape[0]}, {a.n} galaxies, rg "
          f"{rg.min():.2f}-{rg.max():.2f} px, one core (iterated centroid, as hsm's):")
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
