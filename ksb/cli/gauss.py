"""make gauss: the semi-analytic Gaussian experiment of Erben et al. (2001, sect. 4).

Stuff galaxies as elliptical Gaussians, sheared exactly by the seven shears
of table 1, convolved analytically with a Gaussian PSF (0.7" at
0.2"/px; isotropic, then b*/a* = 0.9), point-sampled on isolated stamps and
measured with ksb.measure, noise-free and with sigma_sky = 13 ADU; tensor
and scalar KSB estimates with kNN weights and bootstrap errors.  Writes the
numbers behind figs. 4-8 (weightbestfig, truevalues, measuredvalues,
noisevalues, rganisofig: CSV + Markdown), the figures (PNG) and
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
    """The command line: the experiment's own options (GaussConfig's, declared
    there once) plus the files and switches of this command."""
    from ..experiments.gauss import GaussConfig
    p = argparse.ArgumentParser(prog=TOOL, description=__doc__.splitlines()[0])
    p.add_argument("--outdir", default="work/gauss", help="output directory (created) "
                   "[default: work/gauss]")
    p.add_argument("--stuff-config", default=STUFF_YAML,
                   help="ksb-stuff YAML (the Stuff model; its field is enlarged to hold N) "
                   "[default: the repository's configs/stuff.yaml]")
    for o in GaussConfig.options():
        unit = f"{o.unit}; " if o.unit else ""
        p.add_argument(o.flag, dest=o.name, default=None, metavar=o.unit.upper() or None,
                       help=f"{o.help} [{unit}default: {o.default_text()}]")
    p.add_argument("--no-plots", action="store_true", help="tables only (no matplotlib)")
    p.add_argument("--threads", type=int, default=None, metavar="N",
                   help="threads for the FFTs and BLAS (default: the CPUs this process may "
                   f"use, here {threads.available()})")
    p.add_argument("-q", "--quiet", action="store_true", help="no progress on stderr")
    return p.parse_args(argv)


def _config(args):
    """GaussConfig from the parsed options (each checked as its declaration says)."""
    from ..experiments.gauss import GaussConfig
    values = {o.name: o.convert(getattr(args, o.name), "command line")
              for o in GaussConfig.options()}
    return GaussConfig.from_values(values)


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
        cfg = _config(args)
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
