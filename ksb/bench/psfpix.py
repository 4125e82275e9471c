"""ksb-psffit's pixel PSF model against PSFEx, both against the true PSF.

For each PSF family of :func:`ksb.bench.bias.psf_family` (``round``,
``optics``, ``varying``) a GalSim field (:mod:`ksb.testing.galsim_shear_fields`:
1024^2, 300 stars of mag 17.5-21.5 among ring-pair galaxies, sky not
subtracted, noise 4 ADU) is written as FITS and

* **ksb**: ksb-findpeaks, ksb-measure and ksb-psffit run on it as whole
  processes (as a user's Makefile runs them); the pixel model is read from
  HDU PSFPIX and the stars from PIXSTARS (role 1 fitted, 2 reserved);
* **PSFEx** (the peer, Bertin 2011): source-extractor makes an LDAC
  catalogue with vignettes of the image; it is cut to the stars ksb
  fitted (positions within ``--match`` px) and psfex fits a pixel basis
  (PSF_SAMPLING 1: image pixels), PSF_SIZE equal to ksb's side, the same
  polynomial degree (PSFVAR_DEGREES = --pix-order) in X_IMAGE, Y_IMAGE.

Both models are evaluated at the reserved stars (never fitted by either)
and compared with GalSim's true PSF there (drawn with the pixel, unit
sum): de1, de2 and dT/T of :func:`ksb.psf.pixel.weighted_shape` at ksb's
weight sigma (PIXWSIG), mean and rms (the scatter about the mean) over the
reserved stars.  The moments are taken about each image's own weighted
centroid, so that where each model puts the centre (PSFEx: its own
convention for the centre of the PSF_MASK images) does not matter.

Times are wall clock of whole processes: the catalogue (ksb-findpeaks +
ksb-measure, source-extractor) and the fit (ksb-psffit, psfex), each on one
thread.  Without source-extractor or psfex on PATH only ksb's figures are
reported.

usage: bin/bench_psfpix.py [--families round optics varying] [--workdir DIR]
[--json FILE] [--sex-args "-BACK_TYPE MANUAL -BACK_VALUE 300"] [--psfex-args ...]
(the extra options try the peer's variants: the true sky instead of
source-extractor's background mesh, psfex without PSF_RECENTER, ...)
"""

import argparse
import json
import os
import shutil
import subprocess
import sys
import tempfile
import time

import fitsio
import numpy as np

from ..psf import pixel as px
from ..psf.file import read_pixel
from ..testing import galsim_shear_fields as gf
from .bias import psf_family
from .scaling import tool

INSTALL = ("PSFEx peer skipped: source-extractor and psfex are not on PATH (Debian: "
           "apt-get install -y --no-install-recommends psfex source-extractor)")

#: what psfex reads from the catalogue (its defaults: CENTER_KEYS, PHOTFLUX_KEY,
#: PSFVAR_KEYS, the sample cuts) besides the vignettes
SEX_PARAMS = ("NUMBER", "X_IMAGE", "Y_IMAGE", "XWIN_IMAGE", "YWIN_IMAGE", "FLUX_APER(1)",
              "FLUXERR_APER(1)", "FLUX_RADIUS", "ELONGATION", "FLAGS", "SNR_WIN")


def sextractor_config(side, pixscale, aperture):
    """source-extractor's configuration: an LDAC catalogue with side^2 vignettes.

    The background is source-extractor's own mesh (the image's sky is not
    subtracted); no detection filter (the stars are bright: mag <= 21.5 is
    S/N > 100 here); one thread, as ksb's tools run in the benchmark.
    """
    return {"CATALOG_TYPE": "FITS_LDAC", "DETECT_THRESH": "3", "ANALYSIS_THRESH": "3",
            "DETECT_MINAREA": "5", "FILTER": "N", "PHOT_APERTURES": f"{aperture:g}",
            "GAIN_KEY": "GAIN", "SATUR_KEY": "SATURATE", "MAG_ZEROPOINT": "30.0",
            "PIXEL_SCALE": f"{pixscale:g}", "BACK_SIZE": "64", "BACK_FILTERSIZE": "3",
            "CHECKIMAGE_TYPE": "NONE", "WRITE_XML": "N", "NTHREADS": "1",
            "VERBOSE_TYPE": "QUIET"}


def psfex_config(side, order):
    """psfex's configuration, comparable with ksb-psffit's pixel model.

    A pixel basis sampled at the image's pixels, ``side`` wide, each pixel a
    polynomial of degree ``order`` in X_IMAGE, Y_IMAGE; each star's centre
    refitted (PSF_RECENTER, as ksb refits it); the stars are those ksb
    fitted, so psfex's own selection is opened wide (no automatic FWHM
    selection; its chi^2 rejection of outliers stays, as ksb's does).
    """
    return {"BASIS_TYPE": "PIXEL", "PSF_SAMPLING": "1.0", "PSF_SIZE": f"{side},{side}",
            "PSF_RECENTER": "Y", "CENTER_KEYS": "XWIN_IMAGE,YWIN_IMAGE",
            "PSFVAR_KEYS": "X_IMAGE,Y_IMAGE", "PSFVAR_GROUPS": "1,1",
            "PSFVAR_DEGREES": str(order), "SAMPLE_AUTOSELECT": "N",
            "SAMPLE_FWHMRANGE": "1.0,30.0", "SAMPLE_MINSN": "10", "SAMPLE_MAXELLIP": "0.5",
            "CHECKPLOT_TYPE": "NONE", "CHECKIMAGE_TYPE": "NONE", "WRITE_XML": "N",
            "NTHREADS": "1", "VERBOSE_TYPE": "QUIET"}


def write_config(path, cfg):
    """A SExtractor-style configuration file: one KEY value per line."""
    with open(path, "w") as f:
        for key, value in cfg.items():
            f.write(f"{key:18s} {value}\n")


def run(cmd, cwd=None):
    """Run a whole process; seconds of wall clock.  Raises RuntimeError on failure."""
    t0 = time.perf_counter()
    p = subprocess.run(cmd, cwd=cwd, capture_output=True, text=True)
    dt = time.perf_counter() - t0
    if p.returncode != 0:
        raise RuntimeError(f"{os.path.basename(cmd[0])} failed ({p.returncode}): "
                           f"{(p.stderr or p.stdout).strip()[-400:]}")
    return dt


def run_ksb(workdir, image, order):
    """ksb-findpeaks, ksb-measure, ksb-psffit on ``image``: paths and seconds."""
    p = {k: os.path.join(workdir, f"{k}.fits") for k in ("peaks", "shapes", "psf")}
    t_cat = run([tool("ksb-findpeaks"), image, "-o", p["peaks"], "-q"])
    t_cat += run([tool("ksb-measure"), image, p["peaks"], "-o", p["shapes"], "-q"])
    t_fit = run([tool("ksb-psffit"), p["shapes"], image, "-o", p["psf"], "-q",
                 "--pix-order", str(order)])
    return p, t_cat, t_fit


def restrict_catalogue(cat, out, x, y, tol):
    """Copy an LDAC catalogue keeping the objects within ``tol`` px of (x, y).

    The nearest detection of each (x, y) is kept, so that both fits see the
    same stars.  Returns the number kept.
    """
    from scipy.spatial import cKDTree

    obj = fitsio.read(cat, ext="LDAC_OBJECTS", columns=["X_IMAGE", "Y_IMAGE"])
    dist, idx = cKDTree(np.c_[obj["X_IMAGE"], obj["Y_IMAGE"]]).query(np.c_[x, y])
    keep = np.unique(idx[dist <= tol])
    shutil.copyfile(cat, out)
    with fitsio.FITS(out, "rw") as f:   # deleting rows keeps the LDAC layout intact
        f["LDAC_OBJECTS"].delete_rows(np.setdiff1d(np.arange(len(obj)), keep))
    return len(keep)


def run_psfex_peer(workdir, image, x, y, side, order, pixscale, tol, aperture, sex_extra=(),
                   psfex_extra=()):
    """source-extractor then psfex on the stars at (x, y): the .psf path, seconds, counts."""
    sex = shutil.which("source-extractor") or shutil.which("sex")
    param = os.path.join(workdir, "psfpix.param")
    with open(param, "w") as f:
        f.write("\n".join(SEX_PARAMS + (f"VIGNET({side},{side})",)) + "\n")
    write_config(os.path.join(workdir, "psfpix.sex"), sextractor_config(side, pixscale, aperture))
    write_config(os.path.join(workdir, "psfpix.psfex"), psfex_config(side, order))
    cat = os.path.join(workdir, "sex.cat")
    t_cat = run([sex, image, "-c", "psfpix.sex", "-PARAMETERS_NAME", "psfpix.param",
                 "-CATALOG_NAME", cat, *sex_extra], cwd=workdir)
    stars = os.path.join(workdir, "stars.cat")
    nkept = restrict_catalogue(cat, stars, x, y, tol)
    t_fit = run(["psfex", stars, "-c", "psfpix.psfex", "-PSF_DIR", workdir, *psfex_extra],
                cwd=workdir)
    path = os.path.join(workdir, "stars.psf")
    head = fitsio.read_header(path, ext="PSF_DATA")
    return path, t_cat, t_fit, {"matched": nkept, "loaded": int(head.get("LOADED", -1)),
                                "accepted": int(head.get("ACCEPTED", -1)),
                                "chi2": float(head.get("CHI2", np.nan))}


def psfex_images(path, x, y):
    """PSFEx's PSF (N, side, side) at 1-based (x, y), each normalised to unit sum.

    The PSF_MASK components are the coefficients of the monomials of the
    normalised context (X_IMAGE - POLZERO1) / POLSCAL1, (Y_IMAGE -
    POLZERO2) / POLSCAL2, in PSFEx's order: the power of Y outer, the power
    of X inner, total degree <= POLDEG1 (1, x, x^2, y, x y, y^2 for 2).
    """
    head = fitsio.read_header(path, ext="PSF_DATA")
    mask = np.asarray(fitsio.read(path, ext="PSF_DATA")["PSF_MASK"][0], dtype=float)
    if head.get("POLNAXIS") != 2 or head.get("POLNGRP") != 1:
        raise ValueError(f"{path}: not a single-group polynomial in X_IMAGE, Y_IMAGE")
    if abs(float(head["PSF_SAMP"]) - 1.0) > 1e-6:
        raise ValueError(f"{path}: PSF_SAMP = {head['PSF_SAMP']}, not image pixels")
    deg = int(head["POLDEG1"])
    u = (np.atleast_1d(x) - head["POLZERO1"]) / head["POLSCAL1"]
    v = (np.atleast_1d(y) - head["POLZERO2"]) / head["POLSCAL2"]
    basis = np.stack([u**i * v**j for j in range(deg + 1) for i in range(deg + 1 - j)], axis=1)
    if basis.shape[1] != mask.shape[0]:
        raise ValueError(f"{path}: {mask.shape[0]} components for degree {deg}")
    img = np.einsum("nt,tij->nij", basis, mask)
    return img / img.sum(axis=(1, 2), keepdims=True)


def true_images(psf, x, y, side, pixscale):
    """GalSim's PSF (with the pixel) at 1-based (x, y), centred, unit sum."""
    def draw(obj):
        a = obj.drawImage(nx=side, ny=side, scale=pixscale).array.astype(float)
        return a / a.sum()
    if callable(psf) and not hasattr(psf, "drawImage"):   # a PSF varying across the field
        return np.stack([draw(psf(xi, yi)) for xi, yi in zip(x, y)])
    return np.repeat(draw(psf)[None], len(x), axis=0)


def compare(model, truth, sigma):
    """Model - truth: mean and rms (scatter about the mean) of de1, de2, dT/T."""
    em, tm = px.weighted_shape(model, sigma)
    et, tt = px.weighted_shape(truth, sigma)
    out = {"n": int(len(model))}
    for key, vals in (("de1", em[:, 0] - et[:, 0]), ("de2", em[:, 1] - et[:, 1]),
                      ("dt", tm / tt - 1.0)):
        out[key] = float(np.mean(vals))
        out["s" + key] = float(np.std(vals, ddof=1)) if len(vals) > 1 else float("nan")
    return out


def run_family(name, args, have_peer, log):
    """One field of a PSF family through both fits: {model: figures}."""
    workdir = os.path.join(args.workdir, name)
    os.makedirs(workdir, exist_ok=True)
    psf = psf_family(name, args.n)
    spec = gf.FieldSpec(n=args.n, nstars=args.nstars, npairs=args.npairs, psf=psf,
                        noise=args.noise, seed=args.seed, layout=args.layout)
    image, header, _ = gf.render(spec)
    path = os.path.join(workdir, "image.fits")
    gf.write_field(path, image, header)
    p, t_cat, t_fit = run_ksb(workdir, path, args.pix_order)
    model = read_pixel(p["psf"])
    stars = fitsio.read(p["psf"], ext="PIXSTARS")
    fitted, reserved = stars[stars["role"] == px.FITTED], stars[stars["role"] == px.RESERVED]
    side, sigma = model.side, float(model.meta["weight_sigma"])
    truth = true_images(psf, reserved["x"], reserved["y"], side, spec.pixscale)
    out = {"ksb": {**compare(model.image(reserved["x"], reserved["y"]), truth, sigma),
                   "t_cat": t_cat, "t_fit": t_fit, "nfit": len(fitted)},
           "side": side, "weight_sigma": sigma}
    log(f"# {name}: ksb fitted {len(fitted)} stars, {len(reserved)} reserved, side {side}, "
        f"weight sigma {sigma:.2f} px")
    if have_peer:
        try:
            pth, t_cat, t_fit, info = run_psfex_peer(
                workdir, path, fitted["x"], fitted["y"], side, args.pix_order, spec.pixscale,
                args.match, args.aperture, args.sex_args.split(), args.psfex_args.split())
        except (RuntimeError, ValueError, OSError) as exc:
            log(f"# {name}: PSFEx failed: {exc}")
        else:
            img = psfex_images(pth, reserved["x"], reserved["y"])
            out["psfex"] = {**compare(img, truth, sigma), "t_cat": t_cat, "t_fit": t_fit,
                            "nfit": info["accepted"], **info}
            log(f"# {name}: PSFEx: {info['matched']} of ksb's {len(fitted)} stars matched, "
                f"{info['accepted']}/{info['loaded']} accepted, chi2/dof {info['chi2']:.2f}")
    return out


def print_table(results, args, stream=sys.stdout):
    print(f"pixel PSF model - true PSF at the reserved stars ({args.n}^2 GalSim fields, "
          f"{args.nstars} stars of mag 17.5-21.5, noise {args.noise:g} ADU, order "
          f"{args.pix_order}; rms = scatter about the mean; times: wall clock of whole "
          "processes, one thread)", file=stream)
    print(f"{'PSF':8s} {'model':6s} {'nfit':>5s} {'de1 mean':>9s} {'rms':>8s} "
          f"{'de2 mean':>9s} {'rms':>8s} {'dT/T mean':>10s} {'rms':>8s} {'t_cat s':>8s} "
          f"{'t_fit s':>8s}", file=stream)
    for name, res in results.items():
        for key in ("ksb", "psfex"):
            r = res.get(key)
            if r is None:
                continue
            print(f"{name:8s} {key:6s} {r['nfit']:5d} {r['de1']:+9.1e} {r['sde1']:8.1e} "
                  f"{r['de2']:+9.1e} {r['sde2']:8.1e} {r['dt']:+10.1e} {r['sdt']:8.1e} "
                  f"{r['t_cat']:8.2f} {r['t_fit']:8.2f}", file=stream)


def main(argv=None):
    """Run the benchmark; print the table (and write --json).  Returns 0."""
    ap = argparse.ArgumentParser(prog="bench_psfpix", description=__doc__.splitlines()[0])
    ap.add_argument("--families", nargs="*", default=["round", "optics", "varying"])
    ap.add_argument("--n", type=int, default=1024, help="image side (pixels)")
    ap.add_argument("--nstars", type=int, default=300)
    ap.add_argument("--npairs", type=int, default=200,
                    help="ring pairs of galaxies (FieldSpec's density on 1024^2)")
    ap.add_argument("--noise", type=float, default=4.0, help="pixel noise sigma (ADU)")
    ap.add_argument("--layout", choices=("grid", "random"), default="grid",
                    help="grid: one object per 26-pixel cell (a star's neighbours sit just "
                    "outside its stamp); random: uniform positions, as on the sky")
    ap.add_argument("--pix-order", type=int, default=2,
                    help="polynomial order of both models (ksb --pix-order, PSFVAR_DEGREES)")
    ap.add_argument("--match", type=float, default=1.0,
                    help="source-extractor detection within this of a ksb star (px)")
    ap.add_argument("--aperture", type=float, default=15.0,
                    help="PHOT_APERTURES: psfex's flux normalisation (diameter, px)")
    ap.add_argument("--sex-args", default="",
                    help="extra source-extractor options (-KEY value ...)")
    ap.add_argument("--psfex-args", default="", help="extra psfex options (-KEY value ...)")
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--workdir", default=None)
    ap.add_argument("--json", default=None, help="write the results here")
    args = ap.parse_args(argv)
    # absolute: source-extractor and psfex run in the family's directory
    args.workdir = os.path.abspath(args.workdir or tempfile.mkdtemp(prefix="bench_psfpix_"))
    have_peer = bool((shutil.which("source-extractor") or shutil.which("sex"))
                     and shutil.which("psfex"))
    if not have_peer:
        print(INSTALL)
    t0 = time.perf_counter()
    results = {name: run_family(name, args, have_peer, lambda s: print(s, flush=True))
               for name in args.families}
    print_table(results, args)
    print(f"# {time.perf_counter() - t0:.0f} s; load average {os.getloadavg()[0]:.1f}; "
          f"files in {args.workdir}")
    if args.json:
        with open(args.json, "w") as f:
            json.dump(results, f, indent=1)
    return 0
