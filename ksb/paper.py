"""The numbers of Erben et al. (2001) that the experiments and benchmarks set against ours.

One place for the paper's tables (the LaTeX label of each in brackets):

* :data:`SHEARS_GAUSSIAN` -- table 1 (``summarytable``), the shears of the
  Gaussian experiment (sect. 4, ``make gauss``);
* :data:`PSF_ANISOTROPY` -- table 2 (``psfanisotab``), the raw KSB
  anisotropy of the eight SkyMaker PSFs (``configs/psf/psfN.yaml``);
* :data:`SHEARS_SKYMAKER` -- table 3 (``summary2table``), the shears of the
  SkyMaker experiment (sect. 6, ``make grid`` / ``make table``).

``python -m ksb.paper shear K`` prints "g1 g2" of shear K (1-7) of table 3:
the Makefile passes it to ksb-stuff, which writes it into the catalogue's
header (G1, G2), where the table and the report read it back.
"""

import sys

#: Erben et al. 2001, table 1 (summarytable): (g1, g2) of the Gaussian experiment
SHEARS_GAUSSIAN = ((0.01, 0.007), (0.03, 0.05), (0.15, 0.1), (0.25, 0.2), (0.08, 0.27),
                   (0.2, 0.14), (0.14, 0.2))

#: Erben et al. 2001, table 2 (psfanisotab): raw KSB (chi1, chi2) of the stars of
#: PSF_N at their own rg
PSF_ANISOTROPY = {1: (0.00, 0.00), 2: (0.00, 0.01), 3: (0.00, 0.00), 4: (0.00, 0.00),
                  5: (0.10, 0.07), 6: (0.06, 0.03), 7: (0.04, -0.03), 8: (0.00, 0.00)}

#: Erben et al. 2001, table 3 (summary2table): (g1, g2) of the SkyMaker experiment,
#: shear K = 1..7 at index K - 1
SHEARS_SKYMAKER = ((0.01, 0.007), (0.03, 0.05), (0.25, 0.2), (0.08, 0.14), (0.2, 0.27),
                   (0.2, 0.14), (0.14, 0.2))


def skymaker_shear(k):
    """(g1, g2) of shear ``k`` (1-based, as the grid's ``s<K>``) of table 3."""
    k = int(k)
    if not 1 <= k <= len(SHEARS_SKYMAKER):
        raise IndexError(f"shear {k}: table 3 has shears 1-{len(SHEARS_SKYMAKER)}")
    return SHEARS_SKYMAKER[k - 1]


def main(argv=None):
    """``python -m ksb.paper shear K``: print "g1 g2"; returns the exit status."""
    argv = sys.argv[1:] if argv is None else list(argv)
    if len(argv) != 2 or argv[0] != "shear":
        print("usage: python -m ksb.paper shear K", file=sys.stderr)
        return 2
    try:
        g1, g2 = skymaker_shear(argv[1])
    except (ValueError, IndexError) as exc:
        print(f"ksb.paper: error: {exc}", file=sys.stderr)
        return 2
    print(f"{g1!r} {g2!r}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
