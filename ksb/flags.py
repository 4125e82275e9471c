"""Per-object bit flags: one namespace for the whole chain.

Every table's ``flags`` column is an int32 bit mask built from the bits below.
A later step ORs in the flags of the table it read, so a bit set by
ksb-findpeaks is still visible in the output of ksb-shear.  Each bit is
defined once, here; the flag table of README.md is generated from
:data:`FLAGS` (:func:`markdown_table`, :mod:`ksb.cli.docs`).

Flags never delete rows: selection is a separate, configurable step.
"""

from collections import namedtuple

Flag = namedtuple("Flag", "name bit tool doc")

#: (name, bit value, tool that sets it, meaning)
FLAGS = (
    # ksb-measure
    Flag("EDGE", 1 << 0, "ksb-measure", "integration box extends off the image"),
    Flag("MASKED", 1 << 1, "ksb-measure", "NaN or masked pixel inside the integration box"),
    Flag("SATURATED", 1 << 2, "ksb-measure", "pixel at or above SATURATE inside the box"),
    Flag("NEGFLUX", 1 << 3, "ksb-measure", "weighted or aperture flux <= 0"),
    Flag("NEGEIG", 1 << 4, "ksb-measure", "an eigenvalue A^2 or B^2 of Q_ij is <= 0"),
    Flag("NOCONVERGE", 1 << 5, "ksb-measure", "weighted centroid did not converge"),
    Flag("WANDER", 1 << 6, "ksb-measure", "weighted centroid moved further than max_shift"),
    Flag("NOSKY", 1 << 7, "ksb-measure", "too few good pixels in the sky annulus"),
    # ksb-findpeaks
    Flag("DET_EDGE", 1 << 8, "ksb-findpeaks", "peak within 2 rf (the filter core) of the border"),
    Flag("DET_MASKED", 1 << 9, "ksb-findpeaks", "NaN/masked pixel within 2 rf of the peak"),
    Flag("DET_SATURATED", 1 << 10, "ksb-findpeaks", "saturated pixel within 2 rf of the peak"),
    # selection (ksb.selection, used by ksb-psffit and ksb-shear): why a row was cut
    Flag("SEL_BORDER", 1 << 12, "ksb-psffit/shear", "closer than border * rg to the image border"),
    Flag("SEL_DPOS", 1 << 13, "ksb-psffit/shear", "input-to-centroid offset dpos above max_dpos"),
    Flag("SEL_NEIGHBOUR", 1 << 14, "ksb-psffit/shear", "another object within neighbour * rg"),
    # ksb-psffit: star selection and PSF fit (STARS table)
    Flag("STAR_SATURATED", 1 << 15, "ksb-psffit",
         "star above SATURATE or off the locus's peak/flux line (saturated)"),
    Flag("PSF_CLIPPED", 1 << 16, "ksb-psffit",
         "star rejected by the sigma clipping of the q* polynomial fit"),
    Flag("PSF_RESCALE", 1 << 17, "ksb-psffit",
         "star dropped at one or more filter scales of the P*sh/P*sm table"),
)

_BY_NAME = {f.name: f for f in FLAGS}
assert len({f.bit for f in FLAGS}) == len(FLAGS), "flag bits must be unique"

# The bits as module constants (``ksb.flags.EDGE``), in the order of FLAGS
# (tests/test_core.py checks that the names match).
(EDGE, MASKED, SATURATED, NEGFLUX, NEGEIG, NOCONVERGE, WANDER, NOSKY,
 DET_EDGE, DET_MASKED, DET_SATURATED,
 SEL_BORDER, SEL_DPOS, SEL_NEIGHBOUR,
 STAR_SATURATED, PSF_CLIPPED, PSF_RESCALE) = (f.bit for f in FLAGS)
CONSTANTS = ("EDGE", "MASKED", "SATURATED", "NEGFLUX", "NEGEIG", "NOCONVERGE", "WANDER",
             "NOSKY", "DET_EDGE", "DET_MASKED", "DET_SATURATED", "SEL_BORDER", "SEL_DPOS",
             "SEL_NEIGHBOUR", "STAR_SATURATED", "PSF_CLIPPED", "PSF_RESCALE")


def bit(name):
    """Return the bit value of the flag called ``name``."""
    return _BY_NAME[name].bit


def names(value):
    """List the names of the flags set in the integer ``value``."""
    value = int(value)
    return [f.name for f in FLAGS if value & f.bit]


def mask(*flag_names):
    """OR together the named flags (``mask("EDGE", "MASKED")``)."""
    out = 0
    for n in flag_names:
        out |= bit(n)
    return out


def header_cards():
    """FITS header cards documenting every bit, for table headers."""
    return [(f"FLAG{f.bit.bit_length() - 1:02d}", f.name, f.doc[:47]) for f in FLAGS]


def markdown_table():
    """The flag table as Markdown (generated into README.md by :mod:`ksb.cli.docs`)."""
    rows = ["| bit | value | name | set by | meaning |", "|---|---|---|---|---|"]
    for f in FLAGS:
        doc = f.doc.replace("*", "\\*")  # P*sh: no Markdown emphasis
        rows.append(f"| {f.bit.bit_length() - 1} | {f.bit} | `{f.name}` | {f.tool} | {doc} |")
    return "\n".join(rows)
