"""End-to-end driver (tests, ksb.bench.shear): image -> peaks -> shapes -> PSF -> shear.

Every step runs the console tool's ``main(argv)`` on files, as a user's
Makefile would.  Where the positions and scales come from is one function,
``peaks``: :func:`findpeaks_peaks` runs ksb-findpeaks on the image, as a user
would; :func:`truth_peaks` takes the truth positions and rg from adaptive
moments (to separate detection effects from measurement ones).
"""

import contextlib
import io
import json
import os

import fitsio
import numpy as np

from ..cli import findpeaks as findpeaks_cli
from ..cli import measure as measure_cli
from ..cli import psffit as psffit_cli
from ..cli import shear as shear_cli
from . import galsim_shear_fields as gf


def truth_peaks(image_path, image, header, truth, spec):
    """Position/scale source: truth positions and rg from adaptive moments."""
    return gf.peaks_from_truth(image, truth, spec.sky)


def findpeaks_peaks(image_path, image, header, truth, spec):
    """Position/scale source: ksb-findpeaks on the image.

    Positions, rg and nu are ksb-findpeaks' own.  Only the ``id`` column is
    relabelled with the nearest true object's id (within 1.5 px; others get
    ids above 10^6), so that the analysis can find ring-pair partners.
    """
    from scipy.spatial import cKDTree

    out = os.path.splitext(image_path)[0] + "_peaks_fp.fits"
    status, _ = run_tool(findpeaks_cli.main, [image_path, "-o", out, "-q"])
    assert status == 0, "ksb-findpeaks failed"
    pk = fitsio.read(out)
    pk = pk.astype(pk.dtype.newbyteorder("="))
    dist, idx = cKDTree(np.c_[truth["x"], truth["y"]]).query(np.c_[pk["x"], pk["y"]])
    ids = np.where(dist < 1.5, truth["id"][idx], 10**6 + np.arange(len(pk)))
    # a true object detected twice keeps its id only on the nearer detection
    order = np.argsort(dist)
    _, first = np.unique(ids[order], return_index=True)
    keep = np.zeros(len(pk), bool)
    keep[order[first]] = True
    pk["id"] = np.where(keep, ids, 2 * 10**6 + np.arange(len(pk)))
    return pk


def run_tool(main, argv):
    """Run a tool's main(argv); return (status, stdout)."""
    out = io.StringIO()
    with contextlib.redirect_stdout(out):
        status = main(argv)
    return status, out.getvalue()


def run_chain(workdir, spec, peaks=truth_peaks, psffit_args=(), shear_args=(), render=None):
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
                                        "-q"])
    assert st == 0, "ksb-measure failed"
    st, _ = run_tool(psffit_cli.main, [paths["shapes"], paths["image"], "-o", paths["psf"],
                                       "-q", *psffit_args])
    assert st == 0, "ksb-psffit failed"
    st, out = run_tool(shear_cli.main, [paths["shapes"], paths["psf"], "-o", paths["shear"],
                                        "-q", *shear_args])
    assert st == 0, "ksb-shear failed"
    summary = json.loads(out)
    summary["paths"] = paths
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
