"""make gauss: the semi-analytic Gaussian experiment of Erben et al. (2001, sect. 4).

Stuff galaxies as elliptical Gaussians, sheared exactly by the seven shears
of table summarytable, convolved analytically with a Gaussian PSF (0.7" at
0.2"/px; isotropic, then b*/a* = 0.9), point-sampled on isolated stamps and
measured with ksb.measure, noise-free and with sigma_sky = 13 ADU; tensor
and scalar KSB estimates with kNN weights and bootstrap errors.  Writes the
numbers behind figures weightbestfig, truevalues, measuredvalues,
noisevalues and rganisofig (CSV + Markdown), the figures (PNG) and
summary.md, which sets the paper's statements next to ours.

The science is in ksb.experiments.gauss; the files in
ksb.experiments.gauss_report; this is the command line (argparse, not the
:class:`ksb.cli.common.Tool` frame: it writes a directory of tables), run by
bin/gauss_experiment.py.  Progress on stderr (a bar when it is a terminal,
one line per step otherwise); -q silences it.
"""

import argparse
import datetime
import json
import os
import shlex
import sys
import time

from .. import __version__, threads
from ..errors import ConfigError, InputError
from ..progress import Progress
from .stuff import stuff_config

TOOL = "gauss_experiment"
#: the repository's ksb-stuff config (the default of --stuff-config)
STUFF_YAML = os.path.normpath(os.path.join(os.path.dirname(os.path.abspath(__file__)), "..",
                                           "..", "configs", "stuff.yaml"))


def parse(argv):
    from ..experiments.gauss import GaussConfig
    d = GaussConfig()
    p = argparse.ArgumentParser(prog=TOOL, description=__doc__.splitlines()[0],
                                formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    p.add_argument("--outdir", default="work/gauss", help="output directory (created)")
    p.add_argument("--stuff-config", default=STUFF_YAML,
                   help="ksb-stuff YAML (the Stuff model; its field is enlarged to hold N)")
    p.add_argument("--n", type=int, default=d.n, help="galaxies per catalogue (paper: ~75000)")
    p.add_argument("--nboot", type=int, default=d.nboot, help="bootstrap resamplings")
    p.add_argument("--seed", type=int, default=d.seed, help="random seed (catalogue, centres, "
                   "noise, bootstrap)")
    p.add_argument("--magzp", type=float, default=d.magzp, help="mag zero-point: flux = "
                   "10^(-0.4 (m - ZP)) ADU (paper sect. 6: 32.6)")
    p.add_argument("--sigma-sky", type=float, default=d.sigma_sky, help="sky noise, ADU/pixel")
    p.add_argument("--psf-a", type=float, default=d.psf_a, help="a* of the Gaussian PSF, px")
    p.add_argument("--psf-axis-ratio", type=float, default=d.psf_axis_ratio,
                   help="b*/a* of the anisotropic PSF")
    p.add_argument("--oversample", type=int, default=d.oversample,
                   help="1: point-sampled pixels; k: mean of k x k sub-pixel samples")
    p.add_argument("--star-correction", choices=("trace", "tensor"), default=d.star_correction,
                   help="P^g with <tr P*sh / tr P*sm> (paper step 6) or <(P*sm)^-1 P*sh>")
    p.add_argument("--knn", type=int, default=d.knn, help="neighbours for the weights")
    p.add_argument("--max-shift", type=float, default=d.max_shift,
                   help="largest centroid excursion from the start pixel, px")
    p.add_argument("--no-plots", action="store_true", help="tables only (no matplotlib)")
    p.add_argument("--threads", type=int, default=None, metavar="N",
                   help="threads for the FFTs and BLAS (default: the CPUs this process may "
                   f"use, here {threads.available()})")
    p.add_argument("-q", "--quiet", action="store_true", help="no progress on stderr")
    return p.parse_args(argv)


def main(argv=None):
    argv = sys.argv[1:] if argv is None else list(argv)
    args = parse(argv)
    from ..experiments import gauss, gauss_report

    def fail(msg):
        print(f"{TOOL}: error: {msg}", file=sys.stderr)
        return 2

    if args.threads is not None and args.threads < 1:
        return fail(f"--threads: must be at least 1, not {args.threads}")
    try:
        cfg = gauss.GaussConfig(n=args.n, nboot=args.nboot, seed=args.seed, magzp=args.magzp,
                                sigma_sky=args.sigma_sky, psf_a=args.psf_a,
                                psf_axis_ratio=args.psf_axis_ratio,
                                oversample=args.oversample, knn=args.knn,
                                star_correction=args.star_correction,
                                max_shift=args.max_shift)
    except ValueError as exc:
        return fail(str(exc))
    try:
        scfg = stuff_config(args.stuff_config)
    except (ConfigError, InputError) as exc:
        return fail(str(exc))
    os.makedirs(args.outdir, exist_ok=True)

    total = (2 * len(cfg.shears) + 1) * cfg.n + 30 * 16 * 2 * 2
    t0 = time.perf_counter()
    with Progress(total, "gauss", quiet=args.quiet) as bar:
        def log(msg):
            if args.quiet:
                return
            if bar.enabled:
                sys.stderr.write("\r\033[K")
            print(f"gauss: [{time.perf_counter() - t0:6.0f} s] {msg}", file=sys.stderr)

        with threads.limit(args.threads or threads.available()):
            res = gauss.run(cfg, scfg, progress=bar.update, log=log)
    now = datetime.datetime.now(datetime.timezone.utc).strftime("%Y-%m-%dT%H:%M:%SZ")
    provenance = [f"ksb {TOOL} {__version__} run {now}",
                  f"argv: {shlex.join([TOOL] + argv)}",
                  f"stuff config: {os.path.relpath(args.stuff_config)}",
                  "config: " + json.dumps(res.config, separators=(",", ":"))]
    paths = gauss_report.write_tables(res, args.outdir, provenance)
    paths.append(gauss_report.write_summary(res, args.outdir, provenance))
    if not args.no_plots:
        try:
            paths += gauss_report.figures(res, args.outdir)
        except ConfigError as exc:
            print(f"{TOOL}: warning: no figures: {exc}", file=sys.stderr)
    if not args.quiet:
        print(f"gauss: {len(paths)} files in {args.outdir} "
              f"({time.perf_counter() - t0:.0f} s); see {args.outdir}/summary.md",
              file=sys.stderr)
    return 0
