"""Speed of ksb-metacal: galaxies per second on one core, and a GalSim peer.

A 2048^2 GalSim field (ksb.testing.galsim_shear_fields: sky not
subtracted, an anisotropic Kolmogorov PSF, stars on a locus) goes through
ksb-findpeaks, ksb-measure and ksb-psffit; then

* ``--mode stamp``: :func:`ksb.metacal.metacal_objects` on every object of
  SHAPES (stamps, five images, fixnoise, the re-found peak and ksb-measure
  on each image) -- objects per second, with the share of the image
  operations and of the measurement;
* ``--mode image``: :func:`ksb.metadetect.metadetect` on the whole image
  (five sheared images, detection and measurement on each) -- detections
  per second;
* the peer: the same five images made with GalSim for ``--peer`` objects,
  as ngmix's metacal does (InterpolatedImage of the stamp and of the PSF
  image, Deconvolve, shear, Convolve with the round Gaussian target,
  drawImage), without the measurement -- objects per second and the ratio.

usage: bin/bench_metacal.py [--n 2048] [--peer 100]   (one core: the
executable calls :func:`ksb.bench.one_core` before numpy loads)
"""

import argparse
import os
import tempfile
import time

import numpy as np


def _best(fn, repeat):
    best, out = np.inf, None
    for _ in range(repeat):
        t0 = time.perf_counter()
        out = fn()
        best = min(best, time.perf_counter() - t0)
    return best, out


def galsim_peer(image, shapes, pixel, sigma, dg, nobj, half=16):
    """GalSim's metacal images (ngmix's recipe) for ``nobj`` objects; seconds per object."""
    import galsim

    from ..metacal import shear_steps

    target = galsim.Gaussian(sigma=sigma)
    idx = np.flatnonzero(np.isfinite(shapes["xin"]))[:nobj]
    t0 = time.perf_counter()
    for k in idx:
        x, y = shapes["xin"][k] - 1.0, shapes["yin"][k] - 1.0
        ix, iy = round(x), round(y)
        stamp = image[iy - half:iy + half + 1, ix - half:ix + half + 1] - shapes["sky"][k]
        if stamp.shape != (2 * half + 1, 2 * half + 1):
            continue
        gal = galsim.InterpolatedImage(galsim.Image(np.ascontiguousarray(stamp), scale=1.0),
                                       x_interpolant=galsim.Lanczos(15))
        psf = galsim.InterpolatedImage(galsim.Image(pixel.image([x + 1], [y + 1])[0],
                                                    scale=1.0),
                                       x_interpolant=galsim.Lanczos(15))
        deconv = galsim.Convolve(gal, galsim.Deconvolve(psf))
        for g1, g2 in shear_steps(dg).values():
            obj = galsim.Convolve(deconv.shear(g1=g1, g2=g2), target)
            obj.drawImage(nx=2 * half + 1, ny=2 * half + 1, scale=1.0, method="no_pixel")
    return (time.perf_counter() - t0) / len(idx)


def main(argv=None):
    from ..cli.metacal import measure_config, psf_grid
    from ..detect import FindConfig
    from ..fits import read_table
    from ..metacal import MetacalConfig, metacal_objects, target_sigma
    from ..metadetect import metadetect
    from ..psf.file import read as read_psfmodel
    from ..testing import chain
    from ..testing import galsim_shear_fields as gf

    ap = argparse.ArgumentParser(prog="bench_metacal", description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=2048, help="image side (pixels)")
    ap.add_argument("--npairs", type=int, default=2000, help="ring pairs of galaxies")
    ap.add_argument("--peer", type=int, default=100, help="objects for the GalSim peer")
    ap.add_argument("--repeat", type=int, default=2)
    ap.add_argument("--workdir", default=None)
    args = ap.parse_args(argv)
    workdir = args.workdir or tempfile.mkdtemp(prefix="bench_metacal_")
    os.makedirs(workdir, exist_ok=True)
    spec = gf.FieldSpec(n=args.n, npairs=args.npairs, nstars=250, cell=22,
                        psf=gf.kolmogorov(g1=0.04, g2=-0.02), gal_mag=(20.5, 24.0), seed=11)
    s = chain.run_chain(workdir, spec)
    p = s["paths"]
    image = fitsio_image(p["image"])
    shapes, head = read_table(p["shapes"])
    model, _, _ = read_psfmodel(p["psf"])
    cfg = MetacalConfig()
    mcfg = measure_config(head.get("HISTORY", []), lambda m: None, "", None, head.get("MAGZP"))
    sigma = target_sigma(psf_grid(model), cfg.dg, cfg.p_max, cfg.band)
    noise = np.random.default_rng(1).standard_normal(image.shape).astype(np.float32)
    from ..background import estimate
    back = estimate(image)
    n = len(shapes)
    t_stamp, _ = _best(lambda: metacal_objects(image, shapes, model.pixel, sigma, cfg, mcfg,
                                               noise=noise, background=back), args.repeat)
    # the measurement's share: ksb-measure five times on stamps of the same sizes
    from .. import metacal as mc

    # and the detection redone on the five images (--scale image: peak_and_scale)
    spent = {"measure_stamps": 0.0, "peak_and_scale": 0.0}
    originals = {name: getattr(mc, name) for name in spent}

    def timed(name):
        def call(*a, **k):
            t0 = time.perf_counter()
            out = originals[name](*a, **k)
            spent[name] += time.perf_counter() - t0
            return out
        return call

    for name in spent:
        setattr(mc, name, timed(name))
    try:
        metacal_objects(image, shapes, model.pixel, sigma, cfg, mcfg, noise=noise,
                        background=back)
    finally:
        for name, fn in originals.items():
            setattr(mc, name, fn)
    t_meas, t_peak = spent["measure_stamps"], spent["peak_and_scale"]
    from dataclasses import replace

    t_det, _ = _best(lambda: metacal_objects(image, shapes, model.pixel, sigma,
                                             replace(cfg, scale="detection"), mcfg,
                                             noise=noise, background=back), 1)
    t_image, tables = _best(lambda: metadetect(image, model.pixel, sigma, cfg,
                                               FindConfig(noise="measured"), mcfg, noise=noise),
                            1)
    ndet = len(tables["noshear"])
    t_peer = galsim_peer(image, shapes, model.pixel, sigma, cfg.dg, args.peer)
    load = os.getloadavg()[0]
    print(f"ksb-metacal speed, {args.n}^2 field, {n} objects (one core; load average "
          f"{load:.1f}: re-measure on a quiet machine)")
    print(f"  --mode stamp: {n / t_stamp:8.0f} objects/s ({1e3 * t_stamp / n:.3f} ms each; "
          f"measurement {100 * t_meas / t_stamp:.0f} %, detection redone "
          f"{100 * t_peak / t_stamp:.0f} %, image operations "
          f"{100 * (1 - (t_meas + t_peak) / t_stamp):.0f} %)")
    print(f"  --mode stamp --scale detection: {n / t_det:8.0f} objects/s")
    print(f"  --mode image: {ndet / t_image:8.0f} detections/s ({t_image:.1f} s for the "
          f"field: five sheared images, ksb-findpeaks and ksb-measure on each)")
    print(f"  GalSim peer (ngmix's recipe, images only): {1 / t_peer:8.0f} objects/s "
          f"({1e3 * t_peer:.2f} ms each); stamp mode is {t_peer * n / t_stamp:.0f} x faster")
    return 0


def fitsio_image(path):
    from ..fits import read_science_image
    return read_science_image(path)[0]
