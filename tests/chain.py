"""End-to-end driver for the tests and bin/bench_shear.py: image -> peaks -> shapes -> PSF -> shear.

Every step runs the console tool's ``main(argv)`` on files, as a user's
Makefile would.  Where the positions and scales come from is one function,
``peaks``: until ksb-findpeaks exists it is :func:`galsim_fields.peaks_from_truth`
(truth positions, rg from adaptive moments); swap it for a function that runs
ksb-findpeaks on the image.
"""

import contextlib
import io
import json
import os

import fitsio
import galsim_fields as gf
import numpy as np

from ksb.cli import measure as measure_cli
from ksb.cli import psffit as psffit_cli
from ksb.cli import shear as shear_cli


def truth_peaks(image_path, image, header, truth, spec):
    """Position/scale source: truth positions and rg from adaptive moments."""
    return gf.peaks_from_truth(image, truth, spec.sky)


def findpeaks_peaks(image_path, image, header, truth, spec):
    """Position/scale source: ksb-findpeaks on the image (when it exists)."""
    out = os.path.splitext(image_path)[0] + "_peaks_fp.fits"
    try:
        from ksb.cli import findpeaks as findpeaks_cli
    except ImportError:
        findpeaks_cli = None
    if findpeaks_cli is not None:
        status, _ = run_tool(findpeaks_cli.main, [image_path, "-o", out, "-q"])
    elif os.environ.get("KSB_FINDPEAKS_SRC"):
        # until the branches are merged: another checkout's ksb-findpeaks in a subprocess
        import subprocess
        import sys
        code = ("import sys; sys.meta_path = [f for f in sys.meta_path if 'editable' not in "
                "repr(f).lower()]; sys.path.insert(0, sys.argv.pop(1)); "
                "import ksb.cli.findpeaks as f; sys.exit(f.main(sys.argv[1:]))")
        status = subprocess.run([sys.executable, "-c", code, os.environ["KSB_FINDPEAKS_SRC"],
                                 image_path, "-o", out, "-q"], check=False).returncode
    else:
        raise RuntimeError("ksb-findpeaks is not available (set KSB_FINDPEAKS_SRC to a "
                           "checkout that has it)")
    assert status == 0, "ksb-findpeaks failed"
    return fitsio.read(out)


def run_tool(main, argv):
    """Run a tool's main(argv); return (status, stdout)."""
    out = io.StringIO()
    with contextlib.redirect_stdout(out):
        status = main(argv)
    return status, out.getvalue()


def run_chain(workdir, spec, peaks=truth_peaks, psffit_args=(), shear_args=(),
              measure_args=(), render=None):
    """Render ``spec``, run ksb-measure -> ksb-psffit -> ksb-shear; return the summary.

    Returns
    -------
    dict with the JSON summary of ksb-shear plus ``paths``.
    """
    os.makedirs(workdir, exist_ok=True)
    image, header, truth = render(spec) if render else gf.render(spec)
    paths = {k: os.path.join(workdir, f"{k}.fits")
             for k in ("image", "peaks", "shapes", "psf", "shear")}
    gf.write_field(paths["image"], image, header)
    pk = peaks(paths["image"], image, header, truth, spec)
    fitsio.write(paths["peaks"], pk, clobber=True)
    st, _ = run_tool(measure_cli.main, [paths["image"], paths["peaks"], "-o", paths["shapes"],
                                        "-q", *measure_args])
    assert st == 0, "ksb-measure failed"
    st, _ = run_tool(psffit_cli.main, [paths["shapes"], paths["image"], "-o", paths["psf"],
                                       "-q", *psffit_args])
    assert st == 0, "ksb-psffit failed"
    st, out = run_tool(shear_cli.main, [paths["shapes"], paths["psf"], "-o", paths["shear"],
                                        "-q", *shear_args])
    assert st == 0, "ksb-shear failed"
    summary = json.loads(out)
    summary["paths"] = paths
    summary["truth"] = truth
    return summary


def fit_m_c(g_true, g_meas, err=None):
    """Least-squares fit g_meas = (1 + m) g_true + c; returns m, c, sigma_m, sigma_c."""
    g_true = np.asarray(g_true, dtype=float)
    g_meas = np.asarray(g_meas, dtype=float)
    w = np.ones_like(g_true) if err is None else 1.0 / np.asarray(err, dtype=float) ** 2
    a = np.column_stack([g_true, np.ones_like(g_true)])
    cov = np.linalg.inv(a.T @ (a * w[:, None]))
    slope, c = cov @ (a.T @ (w * g_meas))
    return slope - 1.0, c, np.sqrt(cov[0, 0]), np.sqrt(cov[1, 1])
