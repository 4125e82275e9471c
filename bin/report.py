#!/usr/bin/env python
"""A short, readable report of one field: input vs recovered shear.

usage: report.py FIELD_DIR   (holding image.fits, psf.fits, shear.json; the
catalogue's header gives the input shear)
"""

import json
import os
import sys

import fitsio


def main(argv=None):
    argv = sys.argv[1:] if argv is None else argv
    field = argv[0]
    cat = argv[1] if len(argv) > 1 else None
    with open(os.path.join(field, "shear.json")) as fh:
        s = json.loads(fh.read().strip().splitlines()[-1])
    g1t = g2t = float("nan")
    if cat:
        h = fitsio.read_header(cat, 1)
        g1t, g2t = h.get("G1", g1t), h.get("G2", g2t)
    psf = fitsio.read_header(os.path.join(field, "psf.fits"), 0)
    img = fitsio.read_header(os.path.join(field, "image.fits"))
    print(f"field       {field}: {img['NAXIS1']}x{img['NAXIS2']} px of {img['PIXSCALE']}\", "
          f"seeing {img.get('SEEING', float('nan'))}\"")
    print(f"objects     {s['nobj']} detected, {s['ngal']} galaxies used, "
          f"{psf.get('NSTARS', 0)} stars in the PSF fit (r_h {psf.get('RHLOCUS', 0):.2f} px)")
    print(f"PSF         mean star chi* = ({psf.get('E1STAR', 0):+.4f}, "
          f"{psf.get('E2STAR', 0):+.4f}), after correction ({psf.get('E1COR', 0):+.4f}, "
          f"{psf.get('E2COR', 0):+.4f})")
    print(f"input       g = ({g1t:+.4f}, {g2t:+.4f})")
    for name, k in (("tensor", ""), ("scalar", "s")):
        g1, g2 = s[f"g1{k}"], s[f"g2{k}"]
        e1, e2 = s[f"g1{k}err"], s[f"g2{k}err"]
        m1 = 100 * (g1 - g1t) / g1t if g1t else float("nan")
        m2 = 100 * (g2 - g2t) / g2t if g2t else float("nan")
        print(f"{name:11s} g = ({g1:+.4f} +- {e1:.4f}, {g2:+.4f} +- {e2:.4f})   "
              f"relative error ({m1:+.1f} %, {m2:+.1f} %)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
