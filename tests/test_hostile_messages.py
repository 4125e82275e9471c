"""Hostile input, class 8 of issue 12: messages that blame the wrong thing, and
warnings that reach stderr as tracebacks.

The rows run in-process on a copy of the hostile fixture
(:func:`ksb.testing.hostile.play`: exit 2, one line, the right file named);
the warning rows run the tools as a user does, in a subprocess without the
test suite's warning filters, and look for any warning text on stderr.
"""

import os
import subprocess
import sys
import warnings

import numpy as np
import pytest

from ksb.errors import InputError
from ksb.psf.fit import fit_q, min_stars
from ksb.testing.hostile import Case, play, run


def _write(path, text):
    with open(path, "w") as fh:
        fh.write(text)


CASES = [
    Case("blame-option-not-catalogue", "--pixscale nan with a broken catalogue: the option "
         "is blamed (options are checked before any file is read)", "skymaker",
         ["cat_x_nan.fits", "-o", "out.fits", "--pixscale", "nan"], "command line",
         "pixscale: nan is not a finite number"),
    Case("blame-option-not-image", "--rf-min nan with an all-NaN image: the option",
         "findpeaks", ["allnan.fits", "-o", "out.fits", "--rf-min", "nan"], "command line",
         "rf_min: nan"),
    Case("blame-config-directory", "-c adir: 'is a directory', not 'no such config file'",
         "measure", ["image.fits", "peaks.fits", "-o", "out.fits", "-c", "adir"], "adir",
         "is a directory, not a config file"),
    Case("blame-1x1-image-psffit", "a 1x1 image: the image is blamed, not SHAPES", "psffit",
         ["shapes.fits", "one.fits", "-o", "out.fits"], "one.fits",
         "image is 1 x 1 pixels: too small"),
    Case("blame-1x1-image-measure", "a 1x1 image for ksb-measure: the image, not PEAKS",
         "measure", ["one.fits", "peaks.fits", "-o", "out.fits"], "one.fits",
         "image is 1 x 1 pixels"),
    Case("blame-1x1-image-findpeaks", "a 1x1 image: too small, not 'the sky noise is zero'",
         "findpeaks", ["one.fits", "-o", "out.fits"], "one.fits", "image is 1 x 1 pixels"),
    Case("blame-2-row-image", "a 40 x 2 image", "findpeaks", ["two.fits", "-o", "out.fits"],
         "two.fits", "image is 40 x 2 pixels: too small \\(at least 3 x 3\\)"),
    Case("blame-other-image-psffit", "SHAPES of a 384^2 image with a 64^2 IMAGE: the image "
         "is blamed, not SHAPES' stars", "psffit",
         ["shapes.fits", "small.fits", "-o", "out.fits"], "small.fits",
         "64 x 64 pixels, but .* objects of shapes.fits lie off it.*not the image"),
    Case("blame-order-stars", "--order 6 with 26 stars: the minimum is the one formula",
         "psffit", ["shapes.fits", "image.fits", "-o", "out.fits", "--order", "6"],
         "shapes.fits", f"order 6 needs at least {min_stars(6)}"),
    Case("blame-clip-stars", "clipping to few stars: the same minimum", "psffit",
         ["shapes.fits", "image.fits", "-o", "out.fits", "--clip-nsigma", "0.01",
          "--clip-iter", "5"], "shapes.fits", f"order 2 needs at least {min_stars(2)}"),
    Case("blame-empty-file-catalogue", "an empty file as CATALOG: refused (no table), not "
         "a stars-only image with exit 0", "skymaker", ["empty", "-o", "out.fits"], "empty",
         "is empty: neither a FITS table nor a SkyMaker list"),
    Case("blame-dev-null-catalogue", "/dev/null as CATALOG: refused", "skymaker",
         ["/dev/null", "-o", "out.fits"], "/dev/null", "not a regular file"),
    Case("blame-mask-file", "a mask of the wrong shape: the mask is named, not the image",
         "findpeaks", ["image.fits", "-o", "out.fits", "--mask", "small.fits"], "small.fits",
         "mask shape \\(64, 64\\) differs from the image's \\(384, 384\\)"),
    Case("blame-all-masked-image", "every pixel masked: the image named (not 'image')",
         "findpeaks", ["image.fits", "-o", "out.fits", "--mask", "ones.fits"], "image.fits",
         "no (usable|finite)"),
    Case("blame-psf-for-shapes", "a PSF model as SHAPES: SHAPES named", "shear",
         ["psf.fits", "psf.fits", "-o", "out.fits"], "psf.fits", "no column"),
    Case("blame-missing-hdu", "image.fits[SCI]: no such extension, the HDUs listed",
         "findpeaks", ["image.fits[SCI]", "-o", "out.fits"], "image.fits[SCI]",
         "has no extension 'SCI' \\(HDUs: 0\\)"),
    Case("blame-no-history-then-bad-input", "SHAPES without ksb-measure HISTORY that "
         "fails: the one error line only (the note about HISTORY dropped)", "psffit",
         ["shapes_all_nan.fits", "image.fits", "-o", "out.fits"], "shapes_all_nan.fits",
         "clean objects"),
    Case("blame-psffit-input-order", "IMAGE and SHAPES swapped: SHAPES named", "psffit",
         ["image.fits", "shapes.fits", "-o", "out.fits"], None,
         "(image.fits: holds no table|shapes.fits: holds no 2-D image)"),
    Case("blame-shear-input-order", "PSFMODEL and SHAPES swapped", "shear",
         ["psf.fits", "shapes.fits", "-o", "out.fits"], None, "(no column|STARS)"),
    Case("blame-catalogue-is-image", "an image as CATALOG", "skymaker",
         ["image.fits", "-o", "out.fits"], "image.fits", "holds no table"),
    Case("blame-unknown-section", "a config section of no tool", "findpeaks",
         ["image.fits", "-o", "out.fits", "-c", "sect.yaml"], "sect.yaml",
         "unknown section 'nosuchtool'",
         setup=lambda d: _write(os.path.join(d, "sect.yaml"), "nosuchtool: {a: 1}\n")),
]


@pytest.mark.parametrize("case", CASES, ids=[c.id for c in CASES])
def test_hostile_messages(case, case_dir):
    play(case, case_dir)


def test_the_minimum_star_count_is_one_number():
    """blame-min-stars-unit: before and after the clipping the q* fit asks for the same
    minimum, min_stars(order) = terms + 1, and says so."""
    rng = np.random.default_rng(1)
    u, v = rng.uniform(-1, 1, (2, 5))
    with pytest.raises(InputError, match=f"order 2 needs at least {min_stars(2)}"):
        fit_q(u, v, rng.normal(0, 1, (5, 2)), 2, 1.0, 1)
    u, v = rng.uniform(-1, 1, (2, 9))
    q = np.zeros((9, 2))
    q[:4] = 10.0   # four outliers: the clipping leaves 5 < 6
    with pytest.raises(InputError, match=f"order 2 needs at least {min_stars(2)}"):
        fit_q(u, v, q + rng.normal(0, 1e-3, q.shape), 2, 1.0, 1)
    assert min_stars(2) == 6 and min_stars(0) == 1


#: images and commands that used to print RuntimeWarnings before their error line
WARNING_CASES = [
    ("warn-1x1-findpeaks", "findpeaks", ["one.fits", "-o", "out.fits"]),
    ("warn-3x3-findpeaks", "findpeaks", ["three.fits", "-o", "out.fits"]),
    ("warn-3x3-measure", "measure", ["three.fits", "peaks.fits", "-o", "out.fits"]),
    ("warn-thin-findpeaks", "findpeaks", ["thin.fits", "-o", "out.fits"]),
    ("warn-one-finite-pixel", "findpeaks", ["lonely.fits", "-o", "out.fits"]),
    ("warn-constant-measure", "measure", ["const.fits", "peaks.fits", "-o", "out.fits"]),
    ("warn-all-nan-shapes-psffit", "psffit", ["shapes_all_nan.fits", "image.fits", "-o",
                                              "out.fits"]),
    ("warn-all-nan-shapes-shear", "shear", ["shapes_all_nan.fits", "psf.fits", "-o",
                                            "out.fits"]),
    ("warn-empty-shapes-shear", "shear", ["shapes_empty.fits", "psf.fits", "-o", "out.fits"]),
    ("warn-far-peaks-measure", "measure", ["image.fits", "peaks_far.fits", "-o", "out.fits"]),
    ("warn-rg-1e6-measure", "measure", ["image.fits", "peaks_rg_1e6.fits", "-o", "out.fits"]),
    ("warn-zeros-measure", "measure", ["zeros.fits", "peaks.fits", "-o", "out.fits"]),
]


@pytest.fixture
def odd_images(case_dir):
    import fitsio
    rng = np.random.default_rng(5)
    fitsio.write("three.fits", rng.normal(100, 3, (3, 3)).astype(np.float32), clobber=True)
    fitsio.write("thin.fits", rng.normal(100, 3, (3, 300)).astype(np.float32), clobber=True)
    lonely = np.full((50, 50), np.nan, np.float32)
    lonely[20, 20] = 5.0
    fitsio.write("lonely.fits", lonely, clobber=True)
    return case_dir


@pytest.mark.parametrize("id,tool,argv", WARNING_CASES, ids=[c[0] for c in WARNING_CASES])
def test_no_warning_reaches_stderr(id, tool, argv, odd_images):
    """warn-*: run as a user does (a subprocess, Python's default warning filters):
    stderr holds no warning and no traceback, only the tool's own lines; a refusal
    is one line."""
    code = f"import sys; from ksb.cli.{tool} import main; sys.exit(main(sys.argv[1:]))"
    env = {k: v for k, v in os.environ.items() if k != "PYTHONWARNINGS"}
    p = subprocess.run([sys.executable, "-c", code, *argv], capture_output=True, text=True,
                       cwd=odd_images, env=env, timeout=300, check=False)
    assert p.returncode in (0, 2), p.stderr
    assert "Warning" not in p.stderr and "Traceback" not in p.stderr, p.stderr
    lines = p.stderr.splitlines()
    if p.returncode == 2:
        assert len(lines) == 1 and lines[0].startswith(f"ksb-{tool}: error: "), lines
    else:
        assert all(f"ksb-{tool}: " in line for line in lines), lines


def test_a_warning_is_one_line_with_verbose_and_silent_without(monkeypatch, tmp_path):
    """warn-frame: a Python warning inside a run is one line with -v (``warning: ...``),
    nothing without; never the two-line file:line form."""
    from ksb.cli import stuff

    real = stuff.TOOL.run

    def noisy(r):
        warnings.warn("something odd", RuntimeWarning)
        warnings.warn("something odd", RuntimeWarning)   # the same one: said once
        real(r)
    monkeypatch.setattr(stuff.TOOL, "run", noisy)
    monkeypatch.setattr(warnings, "filters", [])   # not the test suite's "error"
    argv = ["-o", str(tmp_path / "c.fits"), "--nx", "64", "--ny", "64"]
    status, _, err = run("stuff", argv)
    assert status == 0 and "odd" not in err, err
    status, _, err = run("stuff", argv + ["-v"])
    said = [line for line in err.splitlines() if "odd" in line]
    assert status == 0 and len(said) == 1, err
    assert said[0].endswith("ksb-stuff: warning: RuntimeWarning: something odd"), said
