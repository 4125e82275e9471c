"""ksb-measure from the command line: API equality, provenance, config, bad input."""

import hashlib
import os
import subprocess
import sys

import fitsio
import numpy as np
import pytest

from ksb.cli.measure import main
from ksb.fits import read_table
from ksb.measure import MeasureConfig, measure
from ksb.provenance import unwrap
from ksb.testing.gaussians import Mixture, covariance


@pytest.fixture
def field(tmp_path):
    rng = np.random.default_rng(7)
    n = 160
    img = 200.0 + rng.normal(0, 3.0, (n, n))
    pos = []
    for k in range(12):
        x, y = 20 + 12 * k + rng.uniform(-0.5, 0.5), 30 + 9 * k
        img += Mixture([3e3], [covariance(2.5, 1.7, k)], [x, y]).image((n, n))
        pos.append((x + 1, y + 1))
    pos = np.array(pos)
    img[5, 5] = np.nan
    image = tmp_path / "img.fits"
    hdr = [{"name": "GAIN", "value": 4.0}, {"name": "SATURATE", "value": 6e4},
           {"name": "MAGZP", "value": 27.5}]
    fitsio.write(str(image), img.astype("f4"), header=hdr, clobber=True)
    with fitsio.FITS(str(image), "rw") as f:
        f[0].write_history("made by the test fixture")
    peaks = np.zeros(len(pos), dtype=[("id", "i8"), ("x", "f8"), ("y", "f8"), ("rg", "f8"),
                                      ("nu", "f8"), ("flags", "i4"), ("extra", "f4")])
    peaks["id"] = np.arange(100, 100 + len(pos))
    peaks["x"], peaks["y"] = pos[:, 0] + 0.3, pos[:, 1] - 0.2
    peaks["rg"] = 3.0
    peaks["nu"] = 50.0
    peaks["flags"][0] = 1 << 8
    peaks["extra"] = np.arange(len(pos))
    ptab = tmp_path / "peaks.fits"
    fitsio.write(str(ptab), peaks, clobber=True)
    return {"image": str(image), "peaks": str(ptab), "img": img, "tab": peaks,
            "dir": tmp_path}


def test_cli_equals_api_and_carries_columns(field, capsys):
    out = str(field["dir"] / "shapes.fits")
    assert main([field["image"], field["peaks"], "-o", out, "-q"]) == 0
    got, hdr = read_table(out)
    api = measure(field["img"].astype("f4").astype(float), field["tab"]["x"],
                  field["tab"]["y"], field["tab"]["rg"],
                  MeasureConfig(saturate=6e4, magzp=27.5))
    for name in api.dtype.names:
        if name in ("id", "nu", "flags"):
            continue
        np.testing.assert_array_equal(got[name], api[name], err_msg=name)
    assert list(got["id"]) == list(field["tab"]["id"])       # ids from PEAKS
    assert np.all(got["nu"] == 50.0)
    assert got["flags"][0] & (1 << 8)                        # PEAKS flags ORed in
    assert list(got["extra"]) == list(field["tab"]["extra"])  # unknown columns carried
    assert capsys.readouterr().out == ""                     # stdout stays clean


def test_provenance_in_header(field):
    out = str(field["dir"] / "shapes.fits")
    assert main([field["image"], field["peaks"], "-o", out, "-q", "--box-factor", "3.5"]) == 0
    _, hdr = read_table(out)
    hist = "\n".join(unwrap(hdr["HISTORY"]))
    assert hist.splitlines()[0] == "made by the test fixture"  # input history first
    assert "ksb-measure" in hist and "argv:" in hist
    assert "config: box_factor = 3.5" in hist
    assert f"ksb-measure input IMAGE: {field['image']}" in hist.splitlines()
    assert hdr["KSBTOOL"] == "ksb-measure"
    assert hdr["MAGZP"] == 27.5
    assert all(len(line) <= 72 for line in hdr["HISTORY"])


def test_config_file_and_precedence(field):
    cfg = field["dir"] / "c.yaml"
    cfg.write_text("measure:\n  box_factor: 2.0\n  rg: 2.5\nfindpeaks:\n  nu_min: 5\n")
    out = str(field["dir"] / "a.fits")
    assert main([field["image"], field["peaks"], "-o", out, "-q", "-c", str(cfg)]) == 0
    a, hdr = read_table(out)
    assert np.all(a["rg"] == 2.5)
    assert "config: box_factor = 2.0" in "\n".join(hdr["HISTORY"])
    out2 = str(field["dir"] / "b.fits")
    assert main([field["image"], field["peaks"], "-o", out2, "-q", "-c", str(cfg),
                 "--rg", "3.25"]) == 0
    assert np.all(read_table(out2)[0]["rg"] == 3.25)


def test_empty_peaks_gives_empty_table(field):
    empty = field["dir"] / "empty.fits"
    fitsio.write(str(empty), field["tab"][:0], clobber=True)
    out = str(field["dir"] / "e.fits")
    assert main([field["image"], str(empty), "-o", out, "-q"]) == 0
    t, _ = read_table(out)
    assert len(t) == 0 and "e1" in t.dtype.names


def _bad_inputs(field):
    d = field["dir"]
    (d / "text.fits").write_text("not a fits file\n")
    fitsio.write(str(d / "cube.fits"), np.zeros((3, 8, 8), "f4"), clobber=True)
    fitsio.write(str(d / "nan.fits"), np.full((32, 32), np.nan, "f4"), clobber=True)
    noxy = np.zeros(3, dtype=[("a", "f8"), ("rg", "f8")])
    fitsio.write(str(d / "noxy.fits"), noxy, clobber=True)
    norg = np.zeros(3, dtype=[("x", "f8"), ("y", "f8")])
    fitsio.write(str(d / "norg.fits"), norg, clobber=True)
    cfg = d / "bad.yaml"
    cfg.write_text("box_factr: 3\n")
    img, pk = field["image"], field["peaks"]
    return {
        "missing image": [str(d / "nope.fits"), pk],
        "missing peaks": [img, str(d / "nope.fits")],
        "not FITS": [str(d / "text.fits"), pk],
        "3-D image": [str(d / "cube.fits"), pk],
        "all-NaN image": [str(d / "nan.fits"), pk],
        "table as image": [pk, pk],
        "image as table": [img, img],
        "no x column": [img, str(d / "noxy.fits")],
        "no rg column": [img, str(d / "norg.fits")],
        "bad option": [img, pk, "--box-factor", "abc"],
        "negative option": [img, pk, "--box-factor", "-1"],
        "unknown option": [img, pk, "--box-fctor", "2"],
        "unknown config key": [img, pk, "-c", str(cfg)],
        "missing config": [img, pk, "-c", str(d / "none.yaml")],
        "bad mask": [img, pk, "--mask", str(d / "cube.fits")],
    }


def _digest(path):
    with open(path, "rb") as fh:
        return hashlib.sha256(fh.read()).hexdigest()


def test_every_bad_input_is_one_line_exit_2_no_output(field, capsys):
    before = {p: _digest(p) for p in (field["image"], field["peaks"])}
    for label, args in _bad_inputs(field).items():
        out = field["dir"] / f"out_{label.replace(' ', '_')}.fits"
        status = main([*args, "-o", str(out)])
        err = capsys.readouterr().err
        assert status == 2, label
        lines = err.strip().splitlines()
        assert len(lines) == 1 and lines[0].startswith("ksb-measure: error: "), (label, err)
        assert "Traceback" not in err
        assert not out.exists(), label
        assert not [f for f in os.listdir(field["dir"]) if f.endswith(".tmp")], label
    after = {p: _digest(p) for p in before}
    assert before == after  # inputs never modified


def test_output_cannot_overwrite_input_and_dir_must_exist(field, capsys):
    assert main([field["image"], field["peaks"], "-o", field["peaks"]]) == 2
    assert main([field["image"], field["peaks"], "-o",
                 str(field["dir"] / "no" / "such" / "dir.fits")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 2 and all(e.startswith("ksb-measure: error: ") for e in err)


def test_help_documents_units_and_the_console_script_works():
    exe = os.path.join(os.path.dirname(sys.executable), "ksb-measure")
    res = subprocess.run([exe, "--help"], capture_output=True, text=True, check=True)
    text = " ".join(res.stdout.split())
    for needle in ["--box-factor", "[rg; default: 3.0]", "1-based FITS", "psm11", "--sky",
                   "exit status 2", "NOCONVERGE", "--centroid", "default: imcat"]:
        assert needle in text, needle


def test_layered_config_files(field):
    base = field["dir"] / "base.yaml"
    base.write_text("measure:\n  box_factor: 2.0\n  rg: 2.5\n")
    over = field["dir"] / "over.yaml"
    over.write_text("rg: 2.75\n")
    out = str(field["dir"] / "l.fits")
    assert main([field["image"], field["peaks"], "-o", out, "-q", "-c", str(base),
                 "-c", str(over)]) == 0
    t, hdr = read_table(out)
    assert np.all(t["rg"] == 2.75)
    assert "config: box_factor = 2.0" in "\n".join(unwrap(hdr["HISTORY"]))
