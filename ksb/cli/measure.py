"""ksb-measure IMAGE PEAKS -o SHAPES: KSB moments (IMCAT getshapes)."""

import numpy as np

from .. import api, memory, schema
from .. import flags as F
from .. import wcs as skywcs
from ..config import Option
from ..fits import image_shape, table_rows, write_table
from ..measure import MeasureConfig
from ..progress import Progress
from ..provenance import merge
from .common import Tool
from .inputs import COLUMNS, MAPS, MASK, maps

#: ksb-measure's own options (file-level); the measurement's are MeasureConfig's
RG = Option("rg", float, None, "pix", "Gaussian weight scale (sigma of W) for every object, "
            "instead of PEAKS' rg column", ge=0.05, le=1e4)

OPTIONS = (RG,) + MeasureConfig.options() + MAPS + (COLUMNS,)
__all__ = ["MASK", "OPTIONS", "TOOL", "main"]

DESCRIPTION = (
    "Method (Erben et al. 2001, sect. 2 and step 2 of sect. 5): local sky from "
    "a clipped annulus (SExtractor's mode estimate), subtracted; weighted "
    "centroid iterated from the PEAKS position (eq. (16)); Gaussian weight "
    "W(r) = exp(-r^2 / 2 rg^2) in the box |dx|, |dy| <= box_factor rg; "
    "chi = (Q11 - Q22, 2 Q12) / (Q11 + Q22); smear and shear polarisabilities "
    "P^sm, P^sh (KSB 1995 appendix, every term at the same sub-pixel offsets); "
    "snr = sum I W / (sigma_sky sqrt(sum W^2)) (eq. (17)). "
    "With --weight, snr = sum I W / sqrt(sum W^2 / weight) and sigsky is each "
    "object's effective pixel sigma. "
    "PEAKS: any FITS table with x, y (1-based) and rg (or give --rg), e.g. a "
    "SExtractor FITS_1.0 or FITS_LDAC catalogue with --columns sextractor (its "
    "LDAC_OBJECTS table is found by name); its other "
    "columns are carried through, its x, y become xin, yin and its flags are "
    "ORed in. An image with a celestial WCS gives ra, dec [deg] (ICRS) of the "
    "centroid, and its WCS cards go into the header (ksb-shear's sky frame). "
    "Output columns: " + schema.help_columns("shapes") + ", then PEAKS' other columns; "
    "x, y are the weighted centroid. Rows are never dropped: "
    "failures are NaN plus flag bits " + ", ".join(f"{f.name}={f.bit}" for f in F.FLAGS[:8])
    + "."
)


def estimate(r, image="IMAGE", table="PEAKS"):
    """The memory of the measurement: the image and its padded copy (its size
    from the header), one chunk of stamps, the table's rows."""
    ny, nx = image_shape(r.inputs[image], r.config.get("hdu"))
    npix = ny * nx
    stamps = min(MeasureConfig.chunk_pixels, npix)
    return [(memory.MEASURE_PER_PIXEL * npix + memory.MEASURE_PER_STAMP_PIXEL * stamps,
             f"a {nx} x {ny} image", r.inputs[image]),
            (memory.PER_ROW * table_rows(r.inputs[table]), "the table", r.inputs[table])]


def run(r):
    c = r.config
    image_path, peaks_path = r.inputs["IMAGE"], r.inputs["PEAKS"]
    peaks, peaks_header, _ = api.peaks_input(peaks_path, c["columns"], c["rg"])
    with Progress(len(peaks), "ksb-measure", quiet=r.quiet) as bar:
        got = api.measure_shapes(image_path, peaks, rg=c["rg"], config=c,
                                 progress=bar.update, **maps(c))
    table = got.shapes
    cards = r.cards(previous=merge(got.header, peaks_header))
    sigsky = table["sigsky"].astype(float) if len(table) else []
    cards += [("MAGZP", got.magzp, "magnitude zero-point used"),
              ("SIGSKY", float(np.nanmedian(sigsky)) if np.isfinite(sigsky).any()
               else float("nan"), "sky noise sigma used for snr (median) [ADU]")]
    cards += skywcs.cards(got.header) if got.sky is not None else []
    write_table(r.output, table, header=cards, table_name="shapes", extname="SHAPES")
    nflag = int((table["flags"] != 0).sum()) if len(table) else 0
    r.log(f"{len(table)} objects measured, {nflag} flagged -> {r.output}")


TOOL = Tool(
    "ksb-measure", "measure",
    "Measure KSB weighted moments, ellipticities and polarisabilities of the "
    "objects in PEAKS on IMAGE (IMCAT getshapes, Erben et al. 2001).",
    [("IMAGE", ("FITS image (2-D, FILE[EXT] or --hdu; sky need not be subtracted; NaN = "
                "bad pixel; header SATURATE, MAGZP and the WCS used if present).")),
     ("PEAKS", ("FITS table of positions (from ksb-findpeaks, or a SExtractor catalogue "
                "with --columns sextractor; FILE[EXT] for another table HDU)."))],
    OPTIONS, run, DESCRIPTION,
    configs=(MeasureConfig,), estimate=estimate)


def main(argv=None):
    """Console entry point; returns the exit status."""
    return TOOL.main(argv)

