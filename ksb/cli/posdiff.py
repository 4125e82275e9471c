"""posdiff GRID -o POSDIFF.md: the paper's fig. 10 from a SkyMaker grid."""

import os

from ..config import Option
from ..errors import InputError
from ..experiments import posdiff
from .common import Tool

OPTIONS = (
    Option("psfs", str, "1", "", "the PSFs P of the fields measured (psf<P>/ directories), "
           "separated by spaces"),
    Option("shears", str, "1", "", "their shears K (s<K>/ directories; the paper's density "
           "and r_h come from shear 1)"),
    Option("reals", str, "1", "", "their images I (<I>/ directories; <I>r for a ring twin)"),
)

DESCRIPTION = (
    "For the objects without detection flags of each field (image.fits, peaks.fits) the "
    "peak-to-centroid offset dpos of Erben et al. 2001, sect. 5, step 3 (4), is measured "
    "in several ways side by side: IMCAT getshapes' d or the iterated centroid, at rg = "
    "1.2032 rf or IMCAT's 0.66 rf, from the 2-D or the paper's per-axis Newton step "
    "(ksb.experiments.posdiff lists them; the first is the chain's).  Writes POSDIFF.md "
    "(per variant and magnitude bin: count, quartiles of dpos, fraction below 0.1 px; "
    "also printed on stdout), posdiff.csv (the same numbers) and posdiff.png (the "
    "histograms, the paper's fig. 10) in its directory."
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
    t = posdiff.build(grid, names["psfs"], names["shears"], names["reals"], log=r.log)
    print("\n".join(posdiff.write(t, r.output, log=r.log)))


TOOL = Tool(
    "posdiff", "posdiff",
    "Make the paper's fig. 10 (Erben et al. 2001: the difference between the "
    "hfindpeaks position and the centroid) from fields of a SkyMaker grid (make posdiff).",
    [("GRID", "directory of the grid (make grid's GRID)")],
    OPTIONS, run, DESCRIPTION)


def main(argv=None):
    """Entry point (bin/posdiff.py); returns the exit status."""
    return TOOL.main(argv)
