"""skytable GRID -o TABLE.md: the paper's table 4 (Erben et al. 2001) from a SkyMaker grid."""

import os

from ..config import Option
from ..errors import InputError
from ..experiments import skytable
from ..experiments.grid import summarize
from .common import Tool

OPTIONS = (
    Option("psfs", str, "1 2 3 4 5 6 7 8", "", "the PSFs P of the grid's psf<P>/ "
           "directories, separated by spaces"),
    Option("shears", str, "1 2 3 4 5 6 7", "", "the shears K (Erben et al. 2001, table 3) "
           "of its s<K>/ directories"),
    Option("reals", str, "1 2 3 4 5 6 7 8 9 10", "", "the images I of each cell (<I>/ "
           "directories; <I>r for a ring twin), pasted together in this order"),
    Option("nboot", int, 200, "", "bootstrap resamplings of each cell's pasted catalogue",
           ge=2, le=100000),
    Option("seed", int, 1, "", "seed of the bootstrap; same grid + same seed = same table",
           ge=0, le=2**63 - 1),
    Option("tag", str, "", "", "read every field's shear_TAG.{json,fits} (a ksb-shear "
           "variant) instead of shear.*, and write cells_TAG.csv etc."),
    Option("skip_failed", bool, False, "", "make the table from the fields that finished, "
           "leaving out those that failed (their failed.json) or did not finish; the table "
           "says how many and why, failures.csv lists them (without: a missing field is an "
           "error)"),
)

DESCRIPTION = (
    "The grid is make grid's: field GRID/psf<P>/s<K>/<I>/ (image.fits, psf.fits, "
    "shear.fits, shear.json) from the catalogue GRID/cat/s<K>/<I>/cat.fits, whose header "
    "(G1, G2) gives the true shear.  Each cell's images are pasted together (Erben et al. "
    "2001, sect. 6): weighted means of the per-galaxy tensor and scalar estimates with "
    "ksb-shear's weights, bootstrap errors.  Writes TABLE.md (relative error (g - g_true) / "
    "g_true in per cent, objects per arcmin^2 and the stars' r_h from the first shear's "
    "images, as the paper's table; also printed on stdout) and, in its directory, "
    "table.csv (the same numbers), cells.csv (every cell's g, errors and count), "
    "shear_psf.png and angles.png (recovered vs input shear; shear position angles), "
    "each name with _TAG before the extension when --tag is given."
)


def run(r):
    c = r.config
    grid = r.inputs["GRID"]
    if not os.path.isdir(grid):
        raise InputError("not a directory (give the directory of a make grid)", grid)
    names = {k: c[k].split() for k in ("psfs", "shears", "reals")}
    for k, v in names.items():
        if not v:
            raise InputError("empty list", f"--{k}")
    table = skytable.build(grid, names["psfs"], names["shears"], names["reals"],
                           nboot=c["nboot"], seed=c["seed"], tag=c["tag"], log=r.detail,
                           skip_failed=c["skip_failed"])
    md = skytable.write(table, r.output, c["tag"], log=r.log)
    if table.left_out:
        r.log("warning: " + summarize(table.status))
    print("\n".join(md))


TOOL = Tool(
    "skytable", "skytable",
    "Make the paper's table 4 (Erben et al. 2001) and its figures from "
    "the fields of a SkyMaker grid (make table).",
    [("GRID", "directory of the grid (make grid's GRID)")],
    OPTIONS, run, DESCRIPTION)


def main(argv=None):
    """Entry point (bin/skytable.py); returns the exit status."""
    return TOOL.main(argv)
