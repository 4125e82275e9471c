"""Hostile input, classes 4, 5 and 6 of issue 12: inputs whose columns exist but mean
nothing, PSF models that ksb-psffit did not write, sizes refused up front.

Each row is one case (id, what it checks, command, what must come out), run
on a fresh copy of the hostile fixture (:mod:`ksb.testing.hostile`): a
refusal is exit 2 with one line naming the file and the problem, nothing
written; a row that is flagged instead is exit 0 with the flag checked.
"""

import os

import fitsio
import numpy as np
import pytest

from ksb import flags as F
from ksb.fits import read_table
from ksb.testing.hostile import Case, play

MEASURE = ["image.fits", "PEAKS", "-o", "out.fits"]


def measure(peaks, *extra):
    return [peaks if a == "PEAKS" else a for a in MEASURE] + list(extra)


def shear(model):
    return ["shapes.fits", model, "-o", "out.fits"]


def image(name, data):
    return lambda d: fitsio.write(os.path.join(d, name), data, clobber=True)


def table(name):
    return read_table(name)[0]


def rows_flagged(rows, bit, nan="e1"):
    """check: the rows ``rows`` of out.fits carry ``bit`` and NaN ``nan``; the others
    of the table are measured (finite ``nan`` somewhere)."""
    def check(d, out, err):
        t = table("out.fits")
        assert ((t["flags"][rows] & bit) != 0).all(), t["flags"][rows]
        assert np.isnan(t[nan][rows]).all()
        others = np.setdiff1d(np.arange(len(t)), rows)
        if len(others):
            assert np.isfinite(t[nan][others]).any()
    return check


def n_rows(n):
    def check(d, out, err):
        assert len(table("out.fits")) == n
    return check


def finite_shear(d, out, err):
    import json
    s = json.loads(out)
    assert s["ngal"] > 10 and np.isfinite(s["g1"]) and np.isfinite(s["g2"])


def _cut(name, out):
    """The JSON summary says every object was cut by ``name`` (or an earlier cut)."""
    import json
    s = json.loads(out)
    assert s["ngal"] == 0 and s["cuts"][name] > 0, s
    return True


def sparse_image(name, n):
    """A FITS file claiming an n x n float32 image, the data a hole in the file
    (sparse: no disk used): what a reader would try to allocate."""
    def setup(d):
        cards = ["SIMPLE  =                    T", "BITPIX  =                  -32",
                 "NAXIS   =                    2", f"NAXIS1  = {n:20d}", f"NAXIS2  = {n:20d}",
                 "END"]
        head = "".join(c.ljust(80) for c in cards).ljust(2880).encode()
        data = -(-4 * n * n // 2880) * 2880
        with open(os.path.join(d, name), "wb") as fh:
            fh.write(head)
            fh.truncate(len(head) + data)
    return setup


def _no_star_at_the_last_scale():
    nstar = fitsio.read("out.fits", ext="PSHPSM")["nstar"]
    assert (nstar[:-1] > 0).all() and nstar[-1] == 0, nstar


N = 384  # the fixture image's side
CASES = [
    # -- class 4: columns that exist but mean nothing ----------------------------------
    Case("col-peaks-x-text", "PEAKS x a text column", "measure", measure("peaks_text_x.fits"),
         "peaks_text_x.fits", "column 'x' holds text, not numbers"),
    Case("col-peaks-x-vector", "PEAKS x a vector column", "measure",
         measure("peaks_vector_x.fits"), "peaks_vector_x.fits",
         "column 'x' holds 2 values per row"),
    Case("col-peaks-rg-text", "PEAKS rg a text column", "measure",
         measure("peaks_text_rg.fits"), "peaks_text_rg.fits", "column 'rg' holds text"),
    Case("col-peaks-flags-float", "PEAKS flags of 0.5: not a bit mask", "measure",
         measure("peaks_float_flags.fits"), "peaks_float_flags.fits",
         "flags are integer bit masks"),
    Case("col-peaks-no-rg", "PEAKS without rg and no --rg", "measure",
         measure("peaks_no_rg.fits"), "peaks_no_rg.fits", "no column 'rg'; give --rg"),
    Case("col-peaks-no-x", "PEAKS without x", "measure", measure("peaks_no_x.fits"),
         "peaks_no_x.fits", "no column 'x'"),
    Case("col-peaks-id-text", "PEAKS id a text column (id replaces ksb-measure's)",
         "measure", measure("peaks_text_id.fits"), "peaks_text_id.fits",
         "column 'id' holds text"),
    Case("col-peaks-nu-text", "PEAKS nu a text column", "measure",
         measure("peaks_text_nu.fits"), "peaks_text_nu.fits", "column 'nu' holds text"),
    Case("col-peaks-id-fraction", "PEAKS id of 0.5, 1.5, ...: not integers", "measure",
         measure("peaks_fraction_id.fits"), "peaks_fraction_id.fits", "not integers"),
    Case("col-peaks-columns-text", "--columns mapping x to a text column", "measure",
         measure("peaks_text_x.fits", "--columns", "x=x"), "peaks_text_x.fits",
         "column 'x' is not numeric"),
    Case("col-peaks-rg-1e6", "rg = 1e6 and 1e300 in PEAKS: those rows flagged EDGE and "
         "NaN, no 364 TiB stamp allocated; the others measured", "measure",
         measure("peaks_rg_1e6.fits"), status=0, check=rows_flagged([0, 1], F.EDGE)),
    Case("col-peaks-nonfinite", "NaN x, inf y, rg -1 and 0 in PEAKS: rows flagged, kept",
         "measure", measure("peaks_nonfinite.fits"), status=0,
         check=rows_flagged([0, 1, 2, 3], F.EDGE)),
    Case("col-peaks-far", "x = 1e300 in every row: all flagged EDGE (positions off the image "
         "are per-object failures)", "measure", measure("peaks_far.fits"), status=0,
         check=lambda d, o, e: (
             (table("out.fits")["flags"] & F.EDGE != 0).all() or pytest.fail("not EDGE"))),
    Case("col-peaks-empty", "an empty PEAKS table: an empty SHAPES table, exit 0", "measure",
         measure("peaks_empty.fits"), status=0, check=n_rows(0)),
    Case("col-peaks-rg-option-huge-box", "--rg 5000 on a 384^2 image: every row flagged "
         "EDGE, nothing allocated", "measure", measure("peaks.fits", "--rg", "5000"),
         status=0, check=lambda d, o, e: (
             (table("out.fits")["flags"] & F.EDGE != 0).all() or pytest.fail("not EDGE"))),
    Case("col-image-1e38", "an image of finite 1e38 pixels", "measure",
         ["huge_pixels.fits", "peaks.fits", "-o", "out.fits"], "huge_pixels.fits",
         "pixel values reach 1e\\+38"),
    Case("col-image-1e38-findpeaks", "ksb-findpeaks on finite 1e38 pixels", "findpeaks",
         ["huge_pixels.fits", "-o", "out.fits"], "huge_pixels.fits", "pixel values reach"),
    Case("col-image-hot-pixel", "one pixel of 1e12 on a sky of sigma 4: beyond the filters' "
         "range (gave thousands of false peaks)", "findpeaks",
         ["hot_pixel.fits", "-o", "out.fits"], "hot_pixel.fits",
         "times the sky noise: more than the 1e\\+08 the filters resolve"),
    Case("col-image-all-nan", "an all-NaN image", "findpeaks", ["allnan.fits", "-o", "out.fits"],
         "allnan.fits", "no finite pixels"),
    Case("col-image-all-masked", "every pixel masked: names the image", "findpeaks",
         ["image.fits", "-o", "out.fits", "--mask", "ones.fits"], "image.fits",
         "no (usable|finite) \\(?(finite, )?unmasked\\)? pixel"),
    Case("col-image-saturate-everything", "--saturate below every pixel: names the image",
         "findpeaks", ["image.fits", "-o", "out.fits", "--saturate", "-1e30"], "image.fits",
         "no usable"),
    Case("col-image-constant", "a constant image: no peak, exit 0", "findpeaks",
         ["const.fits", "-o", "out.fits"], status=0, check=n_rows(0)),
    Case("col-image-zeros", "an image of zeros: no peak, exit 0", "findpeaks",
         ["zeros.fits", "-o", "out.fits"], status=0, check=n_rows(0)),
    Case("col-image-cube", "a 3-D image", "findpeaks", ["cube.fits", "-o", "out.fits"],
         "cube.fits", "3-D image; a 2-D image is needed"),
    Case("col-image-a-table", "a table as IMAGE", "findpeaks",
         ["table_only.fits", "-o", "out.fits"], "table_only.fits", "holds no 2-D image"),
    Case("col-image-hdu-table", "--hdu 1 pointing at a table", "findpeaks",
         ["table_only.fits[1]", "-o", "out.fits"], "table_only.fits[1]",
         "HDU 1 is a table, not an image"),
    Case("col-image-hdu-missing", "IMAGE[5] of a one-HDU file", "measure",
         ["image.fits[5]", "peaks.fits", "-o", "out.fits"], "image.fits[5]",
         "has no HDU 5"),
    Case("col-weight-zero", "a weight map of zeros", "findpeaks",
         ["image.fits", "-o", "out.fits", "--weight", "zeros.fits"], "zeros.fits",
         "zero everywhere"),
    Case("col-weight-negative", "a weight map with negative values", "measure",
         measure("peaks.fits", "--weight", "neg.fits"), "neg.fits", "negative values",
         setup=image("neg.fits", -np.ones((N, N), np.float32))),
    Case("col-weight-nan", "NaN in a weight map (CFITSIO reads inf as NaN too): those "
         "pixels are bad, the run goes on", "findpeaks",
         ["image.fits", "-o", "out.fits", "--weight", "wnan.fits"], status=0,
         setup=image("wnan.fits", np.where(np.eye(N) > 0, np.nan, 0.05).astype(np.float32))),
    Case("col-weight-shape", "a weight map of another shape", "findpeaks",
         ["image.fits", "-o", "out.fits", "--weight", "small.fits"], "small.fits",
         "weight map shape"),
    Case("col-mask-shape", "a mask of another shape", "measure",
         measure("peaks.fits", "--mask", "small.fits"), "small.fits", "mask shape"),
    Case("col-flag-map-fraction", "a flag map of 0.5: not integers", "measure",
         measure("peaks.fits", "--flag-map", "half.fits"), "half.fits", "must hold integers",
         setup=image("half.fits", np.full((N, N), 0.5, np.float32))),
    Case("col-shapes-e1-text", "SHAPES e1 a text column (ksb-psffit)", "psffit",
         ["shapes_text_e1.fits", "image.fits", "-o", "out.fits"], "shapes_text_e1.fits",
         "column 'e1' holds text"),
    Case("col-shapes-e1-text-shear", "SHAPES e1 a text column (ksb-shear)", "shear",
         ["shapes_text_e1.fits", "psf.fits", "-o", "out.fits"], "shapes_text_e1.fits",
         "column 'e1' holds text"),
    Case("col-shapes-empty-psffit", "an empty SHAPES table: no star to fit", "psffit",
         ["shapes_empty.fits", "image.fits", "-o", "out.fits"], "shapes_empty.fits",
         "table is empty"),
    Case("col-shapes-all-nan", "SHAPES whose every position and shape is NaN", "psffit",
         ["shapes_all_nan.fits", "image.fits", "-o", "out.fits"], "shapes_all_nan.fits",
         "clean objects"),
    Case("col-shapes-mag-minus100-psffit", "mag -100 in five SHAPES rows: outliers, the "
         "locus found without them", "psffit",
         ["shapes_mag_minus100.fits", "image.fits", "-o", "out.fits"], status=0),
    Case("col-shapes-mag-minus100-shear", "mag -100 in five SHAPES rows: a finite shear",
         "shear", ["shapes_mag_minus100.fits", "psf.fits", "-o", "out.fits"], status=0,
         check=finite_shear),
    Case("col-shapes-snr-inf", "snr = inf in every SHAPES row: cut (no place in the weight "
         "space), not a crash of the k-d tree", "shear",
         ["shapes_snr_inf.fits", "psf.fits", "-o", "out.fits"], status=0,
         check=lambda d, out, err: _cut("nosnr", out)),
    Case("col-shapes-e1-1e30", "e1 = 1e30 in every SHAPES row: |chi| >= 1 is no "
         "positive-definite Q, cut (gave a field mean of 1e30)", "shear",
         ["shapes_e1_1e30.fits", "psf.fits", "-o", "out.fits"], status=0,
         check=lambda d, out, err: _cut("negeig", out)),
    Case("col-shapes-e1-1e30-psffit", "e1 = 1e30 for ksb-psffit: no star left", "psffit",
         ["shapes_e1_1e30.fits", "image.fits", "-o", "out.fits"], "shapes_e1_1e30.fits",
         "clean objects"),
    Case("col-shapes-flags-all", "flags = -1 (every bit): every object cut, NaN means and "
         "NGAL 0 said in a warning", "shear",
         ["shapes_flags_all.fits", "psf.fits", "-o", "out.fits"], status=0,
         check=lambda d, out, err: _cut("negeig", out) and "warning" in err),
    Case("col-shapes-not-shapes", "PEAKS given as SHAPES", "shear",
         ["peaks.fits", "psf.fits", "-o", "out.fits"], "peaks.fits", "no column 'e1'"),
    Case("col-cat-mag-minus100", "mag -100 in a catalogue: 1e54 e- (lam value too large "
         "before)", "skymaker", ["cat_mag_minus100.fits", "-o", "out.fits"],
         "cat_mag_minus100.fits", "row 1: mag -100 is .* brighter than"),
    Case("col-cat-x-nan", "x NaN in a catalogue", "skymaker", ["cat_x_nan.fits", "-o",
                                                                "out.fits"],
         "cat_x_nan.fits", "must be finite"),
    Case("col-cat-x-1e300", "x = 1e300 in a catalogue", "skymaker",
         ["cat_x_1e300.fits", "-o", "out.fits"], "cat_x_1e300.fits",
         "more than 1e9 pixels from the image"),
    Case("col-cat-bulge-re-1e30", "bulge_re 1e30 arcsec (5.9 EiB before)", "skymaker",
         ["cat_bulge_re_1e30.fits", "-o", "out.fits"], "cat_bulge_re_1e30.fits",
         "larger than the largest stamp"),
    Case("col-cat-disk-h-1e4", "disk_h 1e4 arcsec", "skymaker",
         ["cat_disk_h_huge.fits", "-o", "out.fits"], "cat_disk_h_huge.fits",
         "disk_h = 10000 arcsec"),
    Case("col-cat-disk-q-zero", "disk_q 0", "skymaker", ["cat_disk_q_zero.fits", "-o",
                                                          "out.fits"],
         "cat_disk_q_zero.fits", "disk_q must lie in \\(0, 1\\]"),
    Case("col-cat-bt-2", "bulge/total 2", "skymaker", ["cat_bt_2.fits", "-o", "out.fits"],
         "cat_bt_2.fits", "bt \\(bulge-to-total\\) must lie in \\[0, 1\\]"),
    Case("col-cat-bt-text", "bt a text column", "skymaker", ["cat_text_bt.fits", "-o",
                                                              "out.fits"],
         "cat_text_bt.fits", "column 'bt' holds text"),
    Case("col-cat-empty-table", "a catalogue table of no rows: an explicit empty catalogue "
         "(stars only), exit 0", "skymaker",
         ["cat_empty.fits", "-o", "out.fits", "--nx", "64", "--ny", "64"], status=0),
    Case("col-cat-gzipped", "a gzipped catalogue is read (as gzipped images are)", "skymaker",
         ["cat.fits.gz", "-o", "out.fits", "--nx", "64", "--ny", "64"], status=0),
    Case("col-list-gzipped", "a gzipped SkyMaker list is read", "skymaker",
         ["list.txt.gz", "-o", "out.fits", "--nx", "64", "--ny", "64"], status=0),
    Case("col-image-gzipped", "a gzipped image is read", "findpeaks",
         ["image.fits.gz", "-o", "out.fits"], status=0),
    Case("col-cat-garbage-gzip", "a file with the gzip magic that is not gzip", "skymaker",
         ["garbage.gz", "-o", "out.fits"], "garbage.gz", "not a readable gzip file"),
    Case("col-cat-empty-file", "an empty file as CATALOG: refused, not a stars-only image",
         "skymaker", ["empty", "-o", "out.fits"], "empty", "is empty"),
    Case("col-cat-comments-only", "a list of comments only: no object line", "skymaker",
         ["comments.txt", "-o", "out.fits"], "comments.txt", "holds no object line"),
    Case("col-cat-an-image", "an image as CATALOG", "skymaker", ["image.fits", "-o",
                                                                 "out.fits"],
         "image.fits", "holds no table"),
]

# -- class 5: PSF models that ksb-psffit does not write ---------------------------------
MODELS = [
    ("psf_pshpsm_reversed.fits", "PSHPSM rows in reverse order (gave G1 0.049 for 0.081)",
     "PSHPSM: rg must increase"),
    ("psf_pshpsm_nan.fits", "NaN in PSHPSM (gave NGAL 0, G1 NaN)", "PSHPSM: row 3: pshpsm"),
    ("psf_pshpsm_inf.fits", "inf in PSHPSM", "PSHPSM: row 1: pshpsm = inf"),
    ("psf_pshpsm_rg_nan.fits", "a NaN filter scale", "PSHPSM: row 5: rg = nan"),
    ("psf_pshpsm_rg_neg.fits", "a negative filter scale", "PSHPSM: rg must be positive"),
    ("psf_pshpsm_nstar_neg.fits", "a negative star count", "PSHPSM: nstar must be a count"),
    ("psf_pshpsm_sig_nan.fits", "NaN scatter where a scale has stars",
     "PSHPSM: row 2: pshpsm_sig = nan"),
    ("psf_pshpsm_no_stars.fits", "no scale with a star", "PSHPSM: no filter scale has a star"),
    ("psf_pshpsm_no_sig.fits", "PSHPSM without its pshpsm_sig column",
     "table has no column 'pshpsm_sig'"),
    ("psf_pshpsm_dup_rg.fits", "a filter scale twice", "PSHPSM: rg must increase"),
    ("psf_no_pshpsm.fits", "an empty PSHPSM table", "table is empty"),
    ("psf_qpoly_nan.fits", "a NaN q* coefficient", "QPOLY: row 1: q1 = nan"),
    ("psf_qpoly_missing_term.fits", "a polynomial term missing", "QPOLY: its rows"),
    ("psf_qpoly_dup_term.fits", "a polynomial term twice", "QPOLY: its rows"),
    ("psf_qpoly_order_mismatch.fits", "QPOLY's ORDER not STARS'", "QPOLY: ORDER = 3 differs"),
    ("psf_qpoly_xscale_zero.fits", "XSCALE 0", "QPOLY: XSCALE and YSCALE must be positive"),
    ("psf_qpoly_no_xoff.fits", "no XOFF card", "\\(QPOLY\\) has no XOFF"),
    ("psf_qpoly_text_xoff.fits", "XOFF a text card",
     "\\(QPOLY\\) XOFF = 'centre' is not a number"),
    ("psf_qpolyrg_nan.fits", "one NaN among a scale's coefficients",
     ("QPOLYRG: the coefficients of rg = 1 are neither all finite nor all NaN")),
    ("psf_qpolyrg_dup.fits", "a QPOLYRG row twice", "QPOLYRG: the rows of rg = 1"),
    ("psf_stars_ksbtool.fits", "KSBTOOL another tool's", "KSBTOOL is 'ksb-measure'"),
    ("psf_stars_no_ksbtool.fits", "no KSBTOOL", "KSBTOOL is None"),
    ("psf_stars_no_rhmax.fits", "no RHMAX", "\\(STARS\\) has no RHMAX"),
    ("psf_stars_imnaxis_zero.fits", "IMNAXIS1 0", "IMNAXIS1 = 0 is not a positive"),
    ("psf_stars_order_7.fits", "ORDER 7", "ORDER = 7 is not 0 ... 6"),
    ("psf_stars_order_text.fits", "ORDER a text card", "ORDER = 'two' is not a number"),
    ("psf_psfpix_nan.fits", "a NaN in the pixel PSF model's images",
     "PSFPIX: its coefficient images are not finite"),
    ("psf_psfpix_missing_term.fits", "a term of the pixel model missing",
     "PSFPIX: its rows \\(xpow, ypow\\) are not the terms"),
    ("psf_psfpix_side.fits", "PIXSIDE not the images' side", "PIXSIDE = 3 is not the images"),
    ("psf_psfpix_no_xoff.fits", "PSFPIX without XOFF", "\\(PSFPIX\\) has no XOFF"),
    ("shapes.fits", "a SHAPES table as PSFMODEL", "has no extension 'STARS'"),
    ("image.fits", "an image as PSFMODEL", "has no extension 'STARS'"),
]
CASES += [Case(f"psf-{name[:-5].replace('_', '-')}", what, "shear", shear(name), name,
               problem) for name, what, problem in MODELS]
CASES += [
    Case("psf-valid", "the model ksb-psffit wrote: a finite shear", "shear", shear("psf.fits"),
         status=0, check=finite_shear),
    Case("psf-valid-q-scale-rg", "the model with --q-scale rg (QPOLYRG validated)", "shear",
         shear("psf.fits") + ["--q-scale", "rg"], status=0, check=finite_shear),
]

# -- class 6: sizes refused up front --------------------------------------------------
LIMIT = "needs about .* GB of memory, more than the limit .* GB \\(--max-memory GB\\)"
CASES += [
    Case("size-skymaker-200000", "a 200000^2 ksb-skymaker image: the estimate and the "
         "limit, at once", "skymaker", ["cat.fits", "-o", "out.fits", "--nx", "200000",
                                        "--ny", "200000"],
         "--nx, --ny", "a 200000 x 200000 image .*" + LIMIT),
    Case("size-skymaker-1e6-wide", "a 1000000 x 1000 image", "skymaker",
         ["cat.fits", "-o", "out.fits", "--nx", "1000000", "--ny", "1000", "--max-memory",
          "10"], "--nx, --ny", LIMIT),
    Case("size-skymaker-optics", "an optics grid of 16384^2 (700 GB)", "skymaker",
         ["cat.fits", "-o", "out.fits", "--nx", "64", "--ny", "64", "--psf-optics-size",
          "16384"], "--psf-optics-size", "the optical PSF \\(a pupil grid of .*\\) " + LIMIT),
    Case("size-skymaker-short-wavelength", "--psf-wavelength 0.001: a pupil grid of 9e5^2 "
         "cells (5.8 TiB before)", "skymaker",
         ["cat.fits", "-o", "out.fits", "--nx", "64", "--ny", "64", "--psf-wavelength",
          "0.001"], "--psf-optics-size", "a pupil grid of 8\\.9\\d*e\\+05\\^2 cells.*" + LIMIT),
    Case("size-skymaker-stars", "1e8 stars per deg^2 over 1.3e4 deg^2", "skymaker",
         ["cat.fits", "-o", "out.fits", "--nx", "4000", "--ny", "4000", "--pixscale", "100",
          "--stars-density", "1e8", "--aureole-radius", "0"], "--stars-density",
         "internal stars " + LIMIT),
    Case("size-skymaker-gaussian-psf-no-optics", "a Gaussian PSF needs no optics grid: a "
         "huge optics size costs nothing", "skymaker",
         ["cat.fits", "-o", "out.fits", "--nx", "64", "--ny", "64", "--psf-model", "gaussian",
          "--psf-optics-size", "16384"], status=0),
    Case("size-stuff-200000", "a 200000^2 ksb-stuff field: refused before any galaxy is "
         "drawn", "stuff", ["-o", "out.fits", "--nx", "200000", "--ny", "200000"],
         "--nx, --ny", "a 200000 x 200000 field of .* galaxies " + LIMIT),
    Case("size-findpeaks-200000", "a 200000^2 image (its header): refused before reading",
         "findpeaks", ["huge.fits", "-o", "out.fits"], "huge.fits",
         "a 200000 x 200000 image " + LIMIT, setup=sparse_image("huge.fits", 200000)),
    Case("size-measure-200000", "ksb-measure on a 200000^2 image", "measure",
         ["huge.fits", "peaks.fits", "-o", "out.fits"], "huge.fits", LIMIT,
         setup=sparse_image("huge.fits", 200000)),
    Case("size-psffit-200000", "ksb-psffit on a 200000^2 image", "psffit",
         ["shapes.fits", "huge.fits", "-o", "out.fits"], "huge.fits", LIMIT,
         setup=sparse_image("huge.fits", 200000)),
    Case("size-psffit-big-scale", "--scales 1,2,1000 on a 384^2 image: the 1000 px scale "
         "has no star, no stamp allocated", "psffit",
         ["shapes.fits", "image.fits", "-o", "out.fits", "--scales", "1,2,1000"], status=0,
         check=lambda d, o, e: _no_star_at_the_last_scale()),
]
for tool, argv, part in (
        ("stuff", ["-o", "out.fits", "--nx", "2048", "--ny", "2048"], "field"),
        ("skymaker", ["cat.fits", "-o", "out.fits"], "image"),
        ("findpeaks", ["image.fits", "-o", "out.fits"], "image"),
        ("measure", ["image.fits", "peaks.fits", "-o", "out.fits"], "image"),
        ("psffit", ["shapes.fits", "image.fits", "-o", "out.fits"], "image"),
        ("shear", ["shapes.fits", "psf.fits", "-o", "out.fits"], "")):
    CASES.append(Case(f"size-max-memory-tiny-{tool}", f"ksb-{tool} --max-memory 0.001: "
                      "refused with the estimate and the limit", tool,
                      argv + ["--max-memory", "0.001"], None,
                      "needs about .* GB of memory, more than the limit 0.001 GB"))
    CASES.append(Case(f"size-max-memory-ample-{tool}", f"ksb-{tool} --max-memory 100: runs",
                      tool, (argv if tool != "stuff" else ["-o", "out.fits", "--nx", "64",
                                                          "--ny", "64"])
                      + ["--max-memory", "100"], status=0))


@pytest.mark.parametrize("case", CASES, ids=[c.id for c in CASES])
def test_hostile_data(case, case_dir):
    play(case, case_dir)


def test_a_psf_model_written_by_the_api_reads_back(tmp_path):
    """psf-api-write: ksb.psf.file.write without provenance cards still marks the file
    KSBTOOL = ksb-psffit, so that its own reader takes it."""
    from ksb.psf import file as psffile
    from ksb.psf.model import Normalisation, PSFModel, PshPsmTable, poly_terms

    terms = poly_terms(1)
    m = PSFModel(order=1, terms=terms, coef=np.zeros((3, 2)),
                 norm=Normalisation.for_image((100, 100)),
                 pshpsm=PshPsmTable(rg=np.array([1.0, 2.0]), mean=np.array([0.5, 0.6]),
                                    sigma=np.array([0.1, 0.1]), err=np.array([0.01, 0.01]),
                                    nstar=np.array([10, 10])),
                 image_shape=(100, 100), meta={"rh_max": 2.0, "nstars": 10})
    stars = np.zeros(3, dtype=[("x", "f8"), ("y", "f8"), ("used", "i2")])
    path = str(tmp_path / "m.fits")
    psffile.write(path, m, stars)
    back, _, head = psffile.read(path)
    assert head["KSBTOOL"] == "ksb-psffit" and back.terms == terms
