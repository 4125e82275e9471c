"""A short, readable report of one field: input vs recovered shear (``make demo``).

The field's directory holds image.fits, psf.fits and shear.json (ksb-skymaker,
ksb-psffit, ksb-shear); its catalogue's header (ksb-stuff's G1, G2) gives the
input shear.  The relative errors are those of the paper's table 4
(Erben et al. 2001), for one image.
"""

import json
import math
import os

import fitsio

from ..errors import InputError
from .grid import catalogue_shear


def _need(path):
    if not os.path.exists(path):
        raise InputError("no such file (the field needs image.fits, psf.fits, shear.json)",
                         path)
    return path


def field_report(field, catalogue):
    """The report's lines.

    Parameters
    ----------
    field : str
        The field's directory.
    catalogue : str
        The ksb-stuff catalogue the field was made from.

    Returns
    -------
    list of str
    """
    with open(_need(os.path.join(field, "shear.json"))) as fh:
        s = json.loads(fh.read().strip().splitlines()[-1])
    g1t, g2t = catalogue_shear(catalogue)
    psf = fitsio.read_header(_need(os.path.join(field, "psf.fits")), 0)
    img = fitsio.read_header(_need(os.path.join(field, "image.fits")))
    lines = [
        f"field       {field}: {img['NAXIS1']}x{img['NAXIS2']} px of {img['PIXSCALE']}\", "
        f"seeing {img.get('SEEING', math.nan)}\"",
        f"objects     {s['nobj']} detected, {s['ngal']} galaxies used, "
        f"{psf.get('NSTARS', 0)} stars in the PSF fit (r_h {psf.get('RHLOCUS', 0):.2f} px)",
        f"PSF         mean star chi* = ({psf.get('E1STAR', 0):+.4f}, "
        f"{psf.get('E2STAR', 0):+.4f}), after correction ({psf.get('E1COR', 0):+.4f}, "
        f"{psf.get('E2COR', 0):+.4f})",
        f"input       g = ({g1t:+.4f}, {g2t:+.4f})",
    ]
    for name, k in (("tensor", ""), ("scalar", "s")):
        g1, g2 = s[f"g1{k}"], s[f"g2{k}"]
        e1, e2 = s[f"g1{k}err"], s[f"g2{k}err"]
        m1 = 100 * (g1 - g1t) / g1t if g1t else math.nan
        m2 = 100 * (g2 - g2t) / g2t if g2t else math.nan
        lines.append(f"{name:11s} g = ({g1:+.4f} +- {e1:.4f}, {g2:+.4f} +- {e2:.4f})   "
                     f"relative error ({m1:+.1f} %, {m2:+.1f} %)")
    return lines
