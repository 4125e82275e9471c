"""Speed and checks of ksb-skymaker (make bench-skymaker).

1. Speed: a 2048^2 field of the paper (configs/skymaker.yaml: 0.206"/px,
   0.7" seeing, aureole on, the internal star field) from
   a. a stand-in catalogue of ~11,000 galaxies to I = 28 made here (counts
      slope 0.33 dex/mag from I = 17, disk scale lengths ~0.45" at I = 22
      shrinking 0.1 dex/mag, 20 % bulge-dominated), the field the issue
      names; and
   b. the default ksb-stuff catalogue (configs/stuff.yaml) (or give --catalog FILE).
   Timed end to end (the ksb-skymaker command, FITS output included) and in
   the library, with the time per stage.  SkyMaker itself takes 6.4-7 s on 2
   cores for such a field (issue 7); the target is <= 7 s.
2. The peer: GalSim draws a random subset of the same galaxies one by one
   in a Python loop (bulge + disk, the same truncation, convolved with the
   same PSF); its time per galaxy is scaled to the catalogue, and its
   stamps are compared with ours (flux, centroid, adaptive moments).
3. Table 2 of Erben et al. (2001): the raw KSB (chi_1, chi_2) of stars for the eight
   configs/psf/psfN.yaml, with the stars' rg from the Mexican-hat scale
   space (as ksb-findpeaks gives it) and from 1.566 x the
   Gaussian-equivalent sigma.

Timings taken while other jobs share the machine are noisy: the load
average is printed with them.
"""

import argparse
import os
import subprocess
import sys
import tempfile
import time

import galsim
import numpy as np

from ..cli.skymaker import sky_config as load
from ..cli.stuff import stuff_config
from ..experiments.psfcheck import star_anisotropy
from ..fits import read_table, write_table
from ..paper import PSF_ANISOTROPY
from ..sim.profiles import sersic_b
from ..sim.psf import PSFModel
from ..sim.render import BULGE_DISK, Renderer
from ..sim.skymaker import simulate, sources_from_table
from ..sim.stuff import make_catalogue
from ..testing.galsim_optics import galsim_psf
from . import CONFIGS


def standin_catalogue(n, nx, ny, rng, mmin=17.0, mmax=28.0, slope=0.33):
    """A stand-in for ksb-stuff: n galaxies with realistic magnitudes and sizes."""
    lo = 10 ** (slope * (mmin - mmax))
    mag = mmax + np.log10(rng.uniform(lo, 1, n)) / slope
    names = ("x", "y", "mag", "bt", "bulge_re", "bulge_q", "bulge_pa", "disk_h", "disk_q",
             "disk_pa")
    t = np.zeros(n, dtype=[("id", "i8")] + [(c, "f8") for c in names])
    t["id"] = np.arange(1, n + 1)
    t["x"], t["y"], t["mag"] = rng.uniform(0.5, nx + 0.5, n), rng.uniform(0.5, ny + 0.5, n), mag
    early = rng.random(n) < 0.2
    t["bt"] = np.where(early, rng.uniform(0.6, 1.0, n), rng.uniform(0.0, 0.4, n))
    h = 0.45 * 10 ** (-0.1 * (mag - 22)) * 10 ** rng.normal(0, 0.2, n)
    t["disk_h"], t["bulge_re"] = h, 0.6 * h * 10 ** rng.normal(0, 0.15, n)
    t["disk_q"], t["bulge_q"] = rng.uniform(0.15, 1, n), rng.uniform(0.5, 1, n)
    t["disk_pa"] = rng.uniform(-180, 180, n)
    t["bulge_pa"] = t["disk_pa"] + rng.normal(0, 5, n)
    return t


def stuff_catalogue(seed):
    """A default ksb-stuff catalogue (configs/stuff.yaml)."""
    cfg = stuff_config(os.path.join(CONFIGS, "stuff.yaml"))
    return make_catalogue(cfg, np.random.default_rng(seed))


def time_cli(cat_path, out, args=()):
    exe = os.path.join(os.path.dirname(sys.executable), "ksb-skymaker")
    cmd = [exe, cat_path, "-c", os.path.join(CONFIGS, "skymaker.yaml"), "-o", out,
           "--seed", "1", "-q", *args]
    best = np.inf
    for _ in range(2):
        t0 = time.perf_counter()
        subprocess.run(cmd, check=True)
        best = min(best, time.perf_counter() - t0)
    return best


def stages(table, cfg):
    """Library time, and a breakdown: PSF, plan, drawing, the rest."""
    t0 = time.perf_counter()
    sim = simulate(table, cfg, seed=1)
    total = time.perf_counter() - t0
    t0 = time.perf_counter()
    psf = PSFModel(cfg.psf, cfg.pixscale, (cfg.ny, cfg.nx))
    psf.stamp_otf(21)
    t_psf = time.perf_counter() - t0
    src, *_ = sources_from_table(table, cfg)
    r = Renderer(psf, cfg.trunc * cfg.sigma)
    t0 = time.perf_counter()
    plan = r.plan(src)
    t_plan = time.perf_counter() - t0
    buf = np.zeros((cfg.ny + 2 * cfg.margin, cfg.nx + 2 * cfg.margin))
    t0 = time.perf_counter()
    r.render(src, buf, origin=(-cfg.margin, -cfg.margin), plan=plan)
    t_draw = time.perf_counter() - t0
    return sim, total, t_psf, t_plan, t_draw


def galsim_peer(table, cfg, nsub, rng):
    """GalSim draws nsub galaxies one by one; time per galaxy and agreement."""
    p = cfg.pixscale
    psf_cfg = cfg.psf
    gs_psf = galsim_psf({t: c[0] for t, c in psf_cfg.aberrations.items()}, psf_cfg.seeing,
                        psf_cfg.drift, psf_cfg.drift_angle, psf_cfg.jitter,
                        psf_cfg.jitter_axis)
    fine = gs_psf.drawImage(nx=257, ny=257, scale=p / 2, method="no_pixel")
    gs_psf = galsim.InterpolatedImage(fine)
    src, *_ = sources_from_table(table, cfg)
    gal = np.flatnonzero(src.kind == BULGE_DISK)
    pick = rng.choice(gal, size=min(nsub, len(gal)), replace=False)
    sub = src.take(pick)
    sub.x[:] = sub.x - np.floor(sub.x) + 200.0   # isolated, on a fresh canvas each
    sub.y[:] = sub.y - np.floor(sub.y) + 200.0
    psf = PSFModel(psf_cfg, p, (cfg.ny, cfg.nx))
    r = Renderer(psf, cfg.trunc * cfg.sigma)
    plan = r.plan(sub)
    gsp = galsim.GSParams(folding_threshold=1e-3, maximum_fft_size=16384)
    t_gs, dflux, dcen, dsig, de = 0.0, [], [], [], []
    for i in range(len(sub)):
        one = sub.take([i])
        mine = np.zeros((401, 401))
        r.render(one, mine, plan={k: v[i:i + 1] for k, v in plan.items()})
        t0 = time.perf_counter()
        parts = []
        bt = one.bt[0]
        if bt > 0:
            n = one.bulge_n[0]
            c = r.tables[round(float(n), 3)].c[plan["bulge_rung"][i]]
            s = np.sqrt(one.bulge_q[0]) * p
            parts.append(galsim.Sersic(n, scale_radius=one.bulge_a[0] * s / sersic_b(n) ** n,
                                       trunc=c * one.bulge_a[0] * s, flux=one.flux[0] * bt,
                                       gsparams=gsp)
                         .shear(q=one.bulge_q[0], beta=one.bulge_pa[0] * galsim.radians))
        if bt < 1:
            c = r.tables[1.0].c[plan["disk_rung"][i]]
            s = np.sqrt(one.disk_q[0]) * p
            parts.append(galsim.Sersic(1, scale_radius=one.disk_a[0] * s,
                                       trunc=c * one.disk_a[0] * s,
                                       flux=one.flux[0] * (1 - bt), gsparams=gsp)
                         .shear(q=one.disk_q[0], beta=one.disk_pa[0] * galsim.radians))
        g = galsim.Convolve(galsim.Add(parts), gs_psf, gsparams=gsp)
        # on the whole 401^2 canvas: a stamp-sized GalSim image would lose
        # the PSF wings that ours folds back into its stamp
        ref = g.drawImage(nx=401, ny=401, scale=p,
                          offset=(one.x[0] - 200.0, one.y[0] - 200.0)).array
        t_gs += time.perf_counter() - t0
        dflux.append(mine.sum() / ref.sum() - 1)
        try:
            m1 = galsim.hsm.FindAdaptiveMom(galsim.Image(mine))
            m2 = galsim.hsm.FindAdaptiveMom(galsim.Image(ref.astype(float)))
            dcen.append(np.hypot(m1.moments_centroid.x - m2.moments_centroid.x,
                                 m1.moments_centroid.y - m2.moments_centroid.y))
            dsig.append(m1.moments_sigma / m2.moments_sigma - 1)
            de.append(max(abs(m1.observed_shape.e1 - m2.observed_shape.e1),
                          abs(m1.observed_shape.e2 - m2.observed_shape.e2)))
        except galsim.errors.GalSimHSMError:
            pass
    return t_gs / len(sub), [np.abs(np.array(v)) for v in (dflux, dcen, dsig, de)]


def main(argv=None):
    ap = argparse.ArgumentParser(prog="bench_skymaker", description=__doc__.split("\n\n")[0])
    ap.add_argument("--catalog", help="also time this FITS catalogue")
    ap.add_argument("--ngal", type=int, default=11000, help="stand-in catalogue size")
    ap.add_argument("--galsim", type=int, default=150, help="galaxies for the GalSim peer")
    ap.add_argument("--skip-aniso", action="store_true")
    a = ap.parse_args(argv)
    cfg = load(os.path.join(CONFIGS, "skymaker.yaml"))
    rng = np.random.default_rng(2001)
    cats = {"stand-in": standin_catalogue(a.ngal, cfg.nx, cfg.ny, rng)}
    cats["ksb-stuff default"] = stuff_catalogue(1)
    if a.catalog:
        cats[os.path.basename(a.catalog)] = read_table(a.catalog)[0]
    print(f"load average {os.getloadavg()[0]:.2f} (2 cores; timings noisy when > 1)")
    print("\n1. Speed, 2048^2 field, aureole on, internal stars")
    print(f"{'catalogue':>22} {'ngal':>6} {'nstar':>6} {'CLI s':>6} {'lib s':>6} "
          f"{'psf':>5} {'plan':>5} {'draw':>5}")
    with tempfile.TemporaryDirectory() as tmp:
        for name, cat in cats.items():
            path = os.path.join(tmp, "cat.fits")
            write_table(path, cat)
            t_cli = time_cli(path, os.path.join(tmp, "img.fits"))
            sim, total, t_psf, t_plan, t_draw = stages(cat, cfg)
            print(f"{name:>22} {sim.ngals:6d} {sim.nstars:6d} {t_cli:6.2f} {total:6.2f} "
                  f"{t_psf:5.2f} {t_plan:5.2f} {t_draw:5.2f}")
    print("   target <= 7 s (SkyMaker: 6.4-7 s on 2 cores)")

    if a.galsim:
        print(f"\n2. GalSim peer: {a.galsim} stand-in galaxies drawn one by one")
        per, (df, dc, ds, de) = galsim_peer(cats["stand-in"], cfg, a.galsim, rng)
        ng = len(cats["stand-in"])
        print(f"   GalSim {per * 1e3:.1f} ms per galaxy -> {per * ng:.0f} s for {ng} galaxies "
              f"(Python loop; the stars and the noise not counted)")
        print(f"   ours vs GalSim, max over galaxies: |dflux/flux| {df.max():.1e}, adaptive "
              f"|dcentroid| {dc.max():.1e} px, |dsigma/sigma| {ds.max():.1e}, |de| "
              f"{de.max():.1e} (medians {np.median(df):.1e}, {np.median(dc):.1e}, "
              f"{np.median(ds):.1e}, {np.median(de):.1e})")

    if not a.skip_aniso:
        print("\n3. Erben et al. (2001), table 2: raw KSB (chi1, chi2) of the stars at their rg")
        print(f"{'PSF':>6} {'paper':>14} {'rg scale space':>22} {'rg = 1.566 sigma':>22}")
        for k in range(1, 9):
            c = load(os.path.join(CONFIGS, "psf", f"psf{k}.yaml"))
            s = star_anisotropy(c)
            g = star_anisotropy(c, method="sigma")
            e1, e2 = PSF_ANISOTROPY[k]
            print(f"{'PSF_' + str(k):>6} ({e1:+.2f}, {e2:+.2f})   "
                  f"({s['e1']:+.3f}, {s['e2']:+.3f}) rg {s['rg']:.2f}   "
                  f"({g['e1']:+.3f}, {g['e2']:+.3f}) rg {g['rg']:.2f}")
    return 0
