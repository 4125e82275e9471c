"""Wall time and peak memory of ksb-skymaker, ksb-findpeaks and ksb-measure against image size.

For each size N (1024^2 to 8192^2 by default) ksb-stuff makes a catalogue of
the paper's field at that size (configs/stuff.yaml: the galaxy and star
densities of Erben et al. 2001, sect. 6.1, so the objects grow with the
area), ksb-skymaker renders it (PSF_1 with the aureole: configs/skymaker.yaml
and configs/psf/psf1.yaml), ksb-findpeaks detects on the image and ksb-measure
measures its peaks (configs/chain.yaml).  Every tool runs as a whole process,
as the Makefile runs it: the wall time, the CPU time and the peak resident
memory (``wait4``'s ``ru_maxrss`` of that one process, started from a bare
interpreter so that the benchmark's own memory does not count) include the
start-up and the FITS reading and writing.

Printed per tool and size: the objects, wall and CPU seconds, the peak
memory in MB and in units of the image's own bytes (4 N^2, float32), and the
wall time per N^2 log N^2 relative to the smallest size (constant for N log N
growth).  The checks: time grows no faster than N log N in pixels (the ratio
may rise by a noise margin between sizes), and the peak memory is at most
10x the image's bytes (at small sizes the ~60-110 MB of the interpreter,
numpy and scipy dominate: the check is made from 4096^2 up).  At 2048^2 the
ksb-skymaker figures are also set against the original SkyMaker's (issue 11:
77 MB on the 38,800-galaxy field; 6.4-7 s for an 11,000-galaxy field on a
quiet machine of this kind), with our time on that 11,000-galaxy stand-in
(ksb.bench.skymaker) measured in the same run.

Timings are noisy when other jobs share the machine: the load average is
printed with every row.  The catalogues are kept in --workdir and reused
(--fresh remakes them); the images, peaks and shapes are made in every run.
"""

import argparse
import json
import os
import subprocess
import sys

import numpy as np

from . import CONFIGS

#: the sizes of the table
SIZES = (1024, 2048, 4096, 8192)
#: the tools timed, in chain order
TOOLS = ("ksb-skymaker", "ksb-findpeaks", "ksb-measure")
#: peak memory allowed, in units of the image's own bytes (issue 11)
MEMORY_FACTOR = 10.0
#: smallest size at which the memory bound is checked (below, start-up dominates)
MEMORY_CHECK_FROM = 4096
#: the original SkyMaker (issue 11): peak memory on the 2048^2 field (MB) and
#: wall time on an 11,000-galaxy 2048^2 field (s, a quiet machine of this kind)
SKYMAKER_MB = 77.0
SKYMAKER_S = (6.4, 7.0)
#: a time ratio per N log N may rise by this factor between sizes (noise)
TIME_SLACK = 1.25


#: the process that starts each tool and reports its figures: a bare
#: interpreter (-S -E: a few MB), because a child's ``ru_maxrss`` starts from
#: the resident size of the process that spawned it (Linux carries the
#: parent's high-water mark across fork/vfork + exec)
RUNNER = (
    "import json, os, sys, time\n"
    "t = time.perf_counter()\n"
    "null = [(os.POSIX_SPAWN_OPEN, 1, os.devnull, os.O_WRONLY, 0)]\n"
    "pid = os.posix_spawn(sys.argv[1], sys.argv[1:], os.environ, file_actions=null)\n"
    "_, status, ru = os.wait4(pid, 0)\n"
    "print(json.dumps([time.perf_counter() - t, ru.ru_utime + ru.ru_stime, ru.ru_maxrss,\n"
    "                  os.waitstatus_to_exitcode(status)]))\n"
)


def run(cmd, env=None):
    """Run ``cmd`` as a whole process; (wall s, CPU s, peak RSS bytes) of that process.

    The peak is the process's own ``ru_maxrss`` (``os.wait4`` in a bare
    runner), not the maximum over all children as ``RUSAGE_CHILDREN`` has it;
    ``cmd[0]`` must be a path to an executable; ``env``: its environment
    (default: this one's).
    """
    out = subprocess.run([sys.executable, "-S", "-E", "-c", RUNNER, *cmd], check=True,
                         capture_output=True, text=True, env=env).stdout
    wall, cpu, maxrss, code = json.loads(out)
    if code:
        raise subprocess.CalledProcessError(code, cmd)
    return wall, cpu, maxrss_bytes(maxrss)


def maxrss_bytes(value):
    """``ru_maxrss`` in bytes (Linux counts kilobytes, macOS bytes)."""
    return int(value) * (1 if sys.platform == "darwin" else 1024)


def nlogn(npix):
    return npix * np.log(npix)


def time_growth(sizes, walls):
    """Wall time per N^2 log N^2, relative to the first size."""
    npix = np.asarray(sizes, float) ** 2
    w = np.asarray(walls, float)
    per = w / nlogn(npix)
    return per / per[0]


def check_time(sizes, walls, slack=TIME_SLACK):
    """Whether the time per N log N never rises by more than ``slack`` between sizes."""
    g = time_growth(sizes, walls)
    return bool(np.all(g[1:] <= g[:-1] * slack))


def check_memory(sizes, peaks, factor=MEMORY_FACTOR, from_size=MEMORY_CHECK_FROM):
    """Whether peak memory <= factor x the image's bytes (4 N^2) from ``from_size`` up."""
    return all(p <= factor * 4 * n * n for n, p in zip(sizes, peaks) if n >= from_size)


def tool(name):
    return os.path.join(os.path.dirname(sys.executable), name)


def load():
    return os.getloadavg()[0]


def field(n, workdir, fresh):
    """The catalogue of an n^2 field (made with ksb-stuff unless present)."""
    d = os.path.join(workdir, str(n))
    os.makedirs(d, exist_ok=True)
    cat = os.path.join(d, "cat.fits")
    if fresh or not os.path.exists(cat):
        subprocess.run([tool("ksb-stuff"), "-c", os.path.join(CONFIGS, "stuff.yaml"), "-o", cat,
                        "-q", "--seed", "1", "--nx", str(n), "--ny", str(n)], check=True)
    return d, cat


def commands(n, d, cat):
    """tool -> (command line, the FITS table whose rows are its objects)."""
    image, peaks, shapes = (os.path.join(d, f) for f in ("image.fits", "peaks.fits",
                                                         "shapes.fits"))
    chain = os.path.join(CONFIGS, "chain.yaml")
    return {
        "ksb-skymaker": ([tool("ksb-skymaker"), cat, "-c",
                          os.path.join(CONFIGS, "skymaker.yaml"), "-c",
                          os.path.join(CONFIGS, "psf", "psf1.yaml"), "-o", image, "-q",
                          "--nx", str(n), "--ny", str(n), "--seed", "1"], cat),
        "ksb-findpeaks": ([tool("ksb-findpeaks"), image, "-o", peaks, "-c", chain, "-q"], peaks),
        "ksb-measure": ([tool("ksb-measure"), image, peaks, "-o", shapes, "-c", chain, "-q"],
                        shapes),
    }


def count(path, ext=1):
    import fitsio
    with fitsio.FITS(path) as f:
        return f[ext].get_nrows()


def standin_time(workdir, ngal=11000):
    """ksb-skymaker on the 11,000-galaxy stand-in field of ksb.bench.skymaker (2048^2)."""
    from ..cli.skymaker import sky_config
    from ..fits import write_table
    from .skymaker import standin_catalogue
    cfg = sky_config(os.path.join(CONFIGS, "skymaker.yaml"))
    cat = os.path.join(workdir, "standin_cat.fits")
    write_table(cat, standin_catalogue(ngal, cfg.nx, cfg.ny, np.random.default_rng(2001)))
    cmd, _ = commands(2048, workdir, cat)["ksb-skymaker"]
    cmd[cmd.index("-o") + 1] = os.path.join(workdir, "standin_image.fits")
    return run(cmd)


def main(argv=None):
    ap = argparse.ArgumentParser(prog="bench_scaling", description=__doc__.split("\n\n")[0])
    ap.add_argument("--sizes", type=int, nargs="+", default=list(SIZES))
    ap.add_argument("--workdir", default="work/bench_scaling")
    ap.add_argument("--repeat", type=int, default=1, help="best of this many runs per cell")
    ap.add_argument("--fresh", action="store_true", help="remake the catalogues")
    ap.add_argument("--no-standin", action="store_true",
                    help="skip the 11,000-galaxy SkyMaker comparison field")
    a = ap.parse_args(argv)
    sizes = sorted(a.sizes)
    os.makedirs(a.workdir, exist_ok=True)
    print(f"load average {load():.2f} at the start (2 cores: timings are noisy above ~1)")
    rows = {t: [] for t in TOOLS}
    for n in sizes:
        d, cat = field(n, a.workdir, a.fresh)
        for name, (cmd, objects) in commands(n, d, cat).items():
            before = load()
            best = None
            for _ in range(max(1, a.repeat)):
                res = run(cmd)
                best = res if best is None or res[0] < best[0] else best
            rows[name].append((n, before) + best + (count(objects),))
            print(f"# {name} {n}^2: {best[0]:.2f} s, {best[2] / 2**20:.0f} MB "
                  f"(load {before:.2f})", file=sys.stderr)

    print("\n| tool | image | objects | wall s | CPU s | peak MB | peak / image | "
          "time / (N log N), rel. | load |")
    print("|---|---|---|---|---|---|---|---|---|")
    ok = True
    for name in TOOLS:
        r = rows[name]
        ns = [x[0] for x in r]
        growth = time_growth(ns, [x[2] for x in r])
        for (n, ld, wall, cpu, peak, nobj), g in zip(r, growth):
            ratio = peak / (4 * n * n)
            print(f"| {name} | {n}^2 | {nobj} | {wall:.2f} | {cpu:.2f} | {peak / 2**20:.0f} | "
                  f"{ratio:.1f}x | {g:.2f} | {ld:.2f} |")
        t_ok = check_time(ns, [x[2] for x in r])
        m_ok = check_memory(ns, [x[4] for x in r])
        ok &= t_ok and m_ok
        rows[name] = (r, t_ok, m_ok)
    print()
    for name in TOOLS:
        _, t_ok, m_ok = rows[name]
        print(f"{name}: time {'<=' if t_ok else 'GROWS FASTER THAN'} N log N; peak memory "
              f"{'<=' if m_ok else 'ABOVE'} {MEMORY_FACTOR:g}x the image from "
              f"{MEMORY_CHECK_FROM}^2 up")
    sky = [x for x in rows["ksb-skymaker"][0] if x[0] == 2048]
    if sky:
        _, _, wall, _, peak, _ = sky[0]
        print(f"\nksb-skymaker 2048^2, paper field: peak {peak / 2**20:.0f} MB = "
              f"{peak / 2**20 / SKYMAKER_MB:.2f}x SkyMaker's {SKYMAKER_MB:g} MB (target <= 2x)")
    if not a.no_standin:
        before = load()
        wall, cpu, peak = standin_time(a.workdir)
        lo, hi = SKYMAKER_S
        print(f"ksb-skymaker 2048^2, 11,000-galaxy stand-in: {wall:.2f} s wall, {cpu:.2f} s CPU "
              f"(load {before:.2f}) = {wall / hi:.2f}-{wall / lo:.2f}x SkyMaker's {lo:g}-{hi:g} s "
              f"on a quiet machine (target <= 0.5x), peak {peak / 2**20:.0f} MB")
    return 0 if ok else 1
