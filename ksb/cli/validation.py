"""validation GRID -o PAGE.md: our table 4 beside the paper's, with the checks."""

import datetime
import glob
import os

from ..config import Option
from ..errors import InputError
from ..experiments import skytable, validation
from .common import Tool

OPTIONS = (
    Option("psfs", str, "1 2 3 4 5 6 7 8", "", "the PSFs P of the grid's psf<P>/ "
           "directories, separated by spaces"),
    Option("shears", str, "1 2 3 4 5 6 7", "", "the shears K (Erben et al. 2001, table 3)"),
    Option("reals", str, "1 2 3 4 5 6 7 8 9 10", "", "the images I of each cell, pasted "
           "together"),
    Option("nboot", int, 200, "", "bootstrap resamplings of each cell's pasted catalogue",
           ge=2, le=100000),
    Option("seed", int, 1, "", "seed of the bootstrap", ge=0, le=2**63 - 1),
    Option("commit", str, "?", "", "the commit the grid was made at (shown on the page)"),
    Option("command", str, "make validation", "", "the command that made the grid (shown)"),
)

DESCRIPTION = (
    "Reads the grid as make table does (each cell's finished images pasted, weighted means "
    "of the per-galaxy estimates with ksb-shear's weights, bootstrap errors; the fields that "
    "did not finish are listed on the page) and writes PAGE.md: "
    "the date, commit, grid and wall time (GRID/.started to the last shear.json); per PSF "
    "the galaxies per arcmin^2, the stars' r_h and the strong-shear medians of both "
    "estimators against the paper's (Erben et al. 2001, table 4) with the acceptance "
    "bounds; every cell's relative error +- its bootstrap error above the paper's. The "
    "grid's figures (shear_psf.png, angles.png, posdiff.png: make table, make posdiff) "
    "are copied into validation/ beside PAGE.md."
)


def wall_time(grid):
    """'H h MM min' from GRID/.started to the newest shear.json, or '?'."""
    try:
        with open(os.path.join(grid, ".started")) as fh:
            t0 = float(fh.read().strip())
    except (OSError, ValueError):
        return "?"
    done = glob.glob(os.path.join(grid, "psf*", "s*", "*", "shear.json"))
    if not done:
        return "?"
    minutes = (max(os.path.getmtime(p) for p in done) - t0) / 60
    return f"{int(minutes // 60)} h {round(minutes % 60):02d} min"


def run(r):
    c = r.config
    grid = r.inputs["GRID"]
    if not os.path.isdir(grid):
        raise InputError("not a directory (give the directory of a make grid)", grid)
    names = {k: c[k].split() for k in ("psfs", "shears", "reals")}
    for k, v in names.items():
        if not v:
            raise InputError("empty list", f"--{k}")
    t = skytable.build(grid, names["psfs"], names["shears"], names["reals"],
                       nboot=c["nboot"], seed=c["seed"], log=r.log, skip_failed=True)
    info = {"date": datetime.date.today().isoformat(), "commit": c["commit"],
            "command": c["command"], "wall": wall_time(grid)}
    validation.write(t, r.output, grid, info)
    r.log(f"-> {r.output}")


TOOL = Tool(
    "validation", "validation",
    "Write the validation page: the paper's table 4 of Erben et al. (2001) "
    "from a SkyMaker grid, every cell with its bootstrap error beside the paper's, and the "
    "acceptance checks (make validation).",
    [("GRID", "directory of the grid (make grid's GRID)")],
    OPTIONS, run, DESCRIPTION)


def main(argv=None):
    """Entry point (bin/validation.py); returns the exit status."""
    return TOOL.main(argv)
