"""The analysis tools' input options, declared once: HDU, masks, weights, flags, columns.

Every file name may also be written ``FILE[EXT]`` (:mod:`ksb.fits`); the
options here say what to read where a name gives no extension, and which
extra pixel maps to use.  The reading itself is :func:`ksb.api.pixel_maps`
(the same for the tools and the Python API).
"""

from ..columns import RG_PER_RH
from ..config import Option
from .common import MASK  # declared there, one of the pixel maps here

HDU = Option("hdu", str, None, "", "HDU of IMAGE and of the --mask, --weight and --flag-map "
             "files where a name gives no [EXT]: a number (0 = primary) or an EXTNAME; "
             "default: the first 2-D image. Any name may be written FILE[N] or "
             "FILE[EXTNAME] (quote it for the shell)")
WEIGHT = Option("weight", str, None, "", "weight map of the same shape: inverse variance per "
                "pixel (ADU^-2), 0 = bad pixel (masked); the noise per pixel in nu and snr is "
                "then 1/sqrt(weight) instead of one sky sigma")
FLAG_MAP = Option("flag_map", str, None, "", "flag map of the same shape (an integer image, "
                  "e.g. SExtractor's FLAG_IMAGE): pixels with any of --flag-bits set are bad "
                  "(masked)")
FLAG_BITS = Option("flag_bits", int, None, "", "the bits of --flag-map that make a pixel bad; "
                   "default: any non-zero flag", ge=1, le=2**63 - 1)
COLUMNS = Option("columns", str, None, "", "which PEAKS columns give x, y, rg, id, nu: "
                 "'x=X_IMAGE,y=Y_IMAGE,rg=1.33*FLUX_RADIUS' (COLUMN, FACTOR*COLUMN), or the "
                 "preset 'sextractor' (id=NUMBER, x=X_IMAGE, y=Y_IMAGE, "
                 f"rg={RG_PER_RH:.4f}*FLUX_RADIUS: a Gaussian's half-light radius times "
                 "1.107/sqrt(ln 2) is the KSB rg of Erben et al. 2001, sect. 4), optionally "
                 "followed by overrides ('sextractor,x=XWIN_IMAGE,y=YWIN_IMAGE')")

#: the pixel-map options, in the order --help shows them
MAPS = (HDU, MASK, WEIGHT, FLAG_MAP, FLAG_BITS)


def maps(config):
    """The pixel-map keyword arguments of :mod:`ksb.api` from a run's option values."""
    return {o.name: config[o.name] for o in MAPS}
