"""report FIELD CATALOGUE: input vs recovered shear of one field, in a few lines."""

from ..experiments.report import field_report
from ..fits import atomic_output
from .common import Tool


def run(r):
    text = "\n".join(field_report(r.inputs["FIELD"], r.inputs["CATALOGUE"])) + "\n"
    if r.output is None:
        print(text, end="")
        return
    with atomic_output(r.output) as tmp:
        with open(tmp, "w") as fh:
            fh.write(text)


TOOL = Tool(
    "report", "report",
    "Print a short report of one field of the chain: its image, the objects and stars "
    "used, the PSF anisotropy before and after correction, and the input shear against "
    "the tensor and scalar estimates with their relative errors (make demo).",
    [("FIELD", "directory holding the field's image.fits, psf.fits and shear.json"),
     ("CATALOGUE", "the ksb-stuff catalogue of the field (its header's G1, G2 are the "
      "input shear)")],
    (), run, stdout=True)


def main(argv=None):
    """Entry point (bin/report.py); returns the exit status."""
    return TOOL.main(argv)
