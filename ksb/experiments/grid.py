"""The layout of the SkyMaker grid (Erben et al. 2001, sect. 6; ``make grid``).

A field is a directory ``GRID/psf<P>/s<K>/<I>/`` (image.fits, peaks.fits,
shapes.fits, psf.fits, shear.fits, shear.json), made from the catalogue
``GRID/cat/s<K>/<I>/cat.fits``, which all PSFs share.  P = 1..8, K = 1..7
(the shears of Erben et al. 2001, table 3), I = 1..N and, for ring pairs,
``<I>r``.  The catalogue's header holds the applied shear (G1, G2, written by
ksb-stuff): the one record of the true shear that the table reads.
"""

import glob
import os
import sys
import time

import fitsio

from ..errors import InputError


def field_dir(grid, p, k, i):
    """The directory of field I of PSF P and shear K."""
    return os.path.join(grid, f"psf{p}", f"s{k}", str(i))


def catalogue_path(grid, k, i):
    """The ksb-stuff catalogue of realisation I of shear K (shared by all PSFs)."""
    return os.path.join(grid, "cat", f"s{k}", str(i), "cat.fits")


def catalogue_shear(path):
    """(g1, g2) applied to a ksb-stuff catalogue: its header cards G1, G2."""
    if not os.path.exists(path):
        raise InputError("no such file (the catalogue holds the true shear)", path)
    try:
        header = fitsio.read_header(path, 1)
    except (OSError, ValueError):
        raise InputError("has no table in HDU 1: not a ksb-stuff catalogue", path) from None
    if "G1" not in header or "G2" not in header:
        raise InputError("no G1/G2 header cards: not a ksb-stuff catalogue", path)
    return float(header["G1"]), float(header["G2"])


def true_shear(grid, k, reals):
    """(g1, g2) of shear K from the catalogues of its realisations ``reals``.

    Raises
    ------
    InputError
        When a catalogue is missing or the realisations disagree.
    """
    shears = {i: catalogue_shear(catalogue_path(grid, k, i)) for i in reals}
    first = shears[reals[0]]
    for i, g in shears.items():
        if g != first:
            raise InputError(f"applied shear {g} differs from {first} of realisation "
                             f"{reals[0]}", catalogue_path(grid, k, i))
    return first


def report_progress(grid, total):
    """One line on stderr: fields done (their shear.json), time elapsed and left.

    The start time is ``GRID/.started`` (written by the Makefile); without it
    the clock starts now.
    """
    done = len(glob.glob(os.path.join(grid, "psf*", "s*", "*", "shear.json")))
    try:
        with open(os.path.join(grid, ".started")) as fh:
            t0 = float(fh.read().strip())
    except (OSError, ValueError):
        t0 = time.time()
    elapsed = time.time() - t0
    left = elapsed / done * (total - done) if done else float("nan")
    print(f"grid: {done}/{total} fields done, {elapsed / 60:.1f} min elapsed, "
          f"~{left / 60:.1f} min left", file=sys.stderr)
