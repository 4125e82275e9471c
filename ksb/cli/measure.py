"""ksb-measure IMAGE PEAKS -o SHAPES: KSB moments (IMCAT getshapes)."""

from .. import flags as F
from .. import schema
from ..config import Option
from ..errors import InputError
from ..fits import image_meta, read_mask, read_science_image, read_table, write_table
from ..measure import DEFAULT_MAGZP, MeasureConfig, measure
from ..progress import Progress
from .common import MASK, Tool

#: ksb-measure's own options (file-level); the measurement's are MeasureConfig's
RG = Option("rg", float, None, "pix", "Gaussian weight scale (sigma of W) for every object, "
            "instead of PEAKS' rg column", ge=0.05)

OPTIONS = (RG,) + MeasureConfig.options() + (MASK,)

DESCRIPTION = (
    "Method (Erben et al. 2001, sect. 2 and step 2 of sect. 5): local sky from "
    "a clipped annulus (SExtractor's mode estimate), subtracted; weighted "
    "centroid iterated from the PEAKS position (eq. (16)); Gaussian weight "
    "W(r) = exp(-r^2 / 2 rg^2) in the box |dx|, |dy| <= box_factor rg; "
    "chi = (Q11 - Q22, 2 Q12) / (Q11 + Q22); smear and shear polarisabilities "
    "P^sm, P^sh (KSB 1995 appendix, every term at the same sub-pixel offsets); "
    "snr = sum I W / (sigma_sky sqrt(sum W^2)) (eq. (17)). "
    "PEAKS: any FITS table with x, y (1-based) and rg (or give --rg); its other "
    "columns are carried through, its x, y become xin, yin and its flags are "
    "ORed in. "
    "Output columns: " + schema.help_columns("shapes") + ", then PEAKS' other columns; "
    "x, y are the weighted centroid. Rows are never dropped: "
    "failures are NaN plus flag bits " + ", ".join(f"{f.name}={f.bit}" for f in F.FLAGS[:8])
    + "."
)


def run(r):
    c = r.config
    image_path, peaks_path = r.inputs["IMAGE"], r.inputs["PEAKS"]
    image, header = read_science_image(image_path)
    peaks, _ = read_table(peaks_path, required=("x", "y"))
    if c["rg"] is None and "rg" not in peaks.dtype.names:
        raise InputError("table has no column 'rg'; give --rg PIX", peaks_path)
    mask = read_mask(c["mask"], image.shape) if c["mask"] else None
    meta = image_meta(header, {"saturate": c["saturate"], "magzp": c["magzp"]},
                      {"magzp": DEFAULT_MAGZP})
    cfg = r.make(MeasureConfig, saturate=meta["saturate"], magzp=meta["magzp"])
    rg = c["rg"] if c["rg"] is not None else peaks["rg"].astype(float)
    with Progress(len(peaks), "ksb-measure", quiet=r.quiet) as bar:
        shapes = measure(image, peaks["x"], peaks["y"], rg, cfg, mask=mask,
                         progress=bar.update)
    table = schema.carry(shapes, peaks, replace=("id", "nu"))
    cards = r.cards(previous=header.get("HISTORY", []))
    cards += [("MAGZP", meta["magzp"], "magnitude zero-point used"),
              ("SIGSKY", float(shapes["sigsky"][0]) if len(shapes) else float("nan"),
               "sky noise sigma used for snr [ADU]")]
    write_table(r.output, table, header=cards, table_name="shapes")
    nflag = int((table["flags"] != 0).sum()) if len(table) else 0
    r.log(f"{len(table)} objects measured, {nflag} flagged -> {r.output}")


TOOL = Tool(
    "ksb-measure", "measure",
    "Measure KSB weighted moments, ellipticities and polarisabilities of the "
    "objects in PEAKS on IMAGE (IMCAT getshapes, Erben et al. 2001).",
    [("IMAGE", "FITS image (2-D, sky need not be subtracted; NaN = bad pixel)."),
     ("PEAKS", "FITS table of positions (e.g. from ksb-findpeaks).")],
    OPTIONS, run, DESCRIPTION,
    configs=(MeasureConfig,))


def main(argv=None):
    """Console entry point; returns the exit status."""
    return TOOL.main(argv)

