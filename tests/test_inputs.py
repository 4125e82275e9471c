"""Inputs at the boundary (issue 13): FILE[EXT], --hdu, weight and flag maps, column
mappings, packaged configs, --print-config, provenance merging, table metadata,
the Python API against the tools, packaging."""

import os
import re
import subprocess
import sys
import warnings

import fitsio
import numpy as np
import pytest
from astropy.io import fits

import ksb
from ksb import columns as colmap
from ksb import config as cfg
from ksb import provenance, schema
from ksb.cli import findpeaks as findpeaks_cli
from ksb.cli import measure as measure_cli
from ksb.errors import ConfigError, InputError, KsbValueError
from ksb.fits import (
    check_weight,
    flag_mask,
    parse_ext,
    read_image,
    read_table,
    split_spec,
    write_image,
    write_table,
)

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def _field(n=96, seed=3, sat=None):
    """A small noisy image with a few Gaussian objects (one saturated if ``sat``)."""
    rng = np.random.default_rng(seed)
    yy, xx = np.mgrid[:n, :n]
    img = rng.normal(100.0, 5.0, (n, n))
    for x0, y0, f in ((30.3, 40.7, 3000.0), (70.1, 20.5, 2000.0), (60.8, 70.2, 40000.0)):
        img += f / (2 * np.pi * 4) * np.exp(-((xx - x0) ** 2 + (yy - y0) ** 2) / 8)
    if sat is not None:
        np.minimum(img, sat, out=img)
    return img.astype(np.float32)


# -- FILE[EXT] -------------------------------------------------------------------------

@pytest.mark.parametrize("text, want", [("2", 2), ("0", 0), ("sci", "SCI"), ("SCI,2", ("SCI", 2)),
                                        (" ccd_1 ", "CCD_1"), (None, None), (3, 3)])
def test_parse_ext(text, want):
    assert parse_ext(text) == want


@pytest.mark.parametrize("text", ["", "-1", "a b", "SCI,x", "1:3", "#1"])
def test_parse_ext_refuses(text):
    with pytest.raises(InputError, match="extension"):
        parse_ext(text, "f.fits")


def test_split_spec(tmp_path):
    assert split_spec("a.fits[3]") == ("a.fits", 3)
    assert split_spec("dir/a.fits[SCI,1]") == ("dir/a.fits", ("SCI", 1))
    assert split_spec("a.fits") == ("a.fits", None)
    odd = tmp_path / "odd[1].fits"
    odd.write_bytes(b"")
    assert split_spec(str(odd)) == (str(odd), None)   # an existing name is a name
    with pytest.raises(InputError, match="cannot read the extension"):
        split_spec("a.fits[1][2]")


def _mef(path):
    primary = fits.PrimaryHDU()
    primary.header["GAIN"] = 2.5
    primary.header["HISTORY"] = "camera pipeline v7"
    one = fits.ImageHDU(np.ones((4, 5), np.float32), name="CCD1")
    two = fits.ImageHDU(np.full((6, 7), 2, np.int16), name="CCD2")
    two.header["INHERIT"] = True
    two.header["GAIN"] = 3.0
    two.header["SATURATE"] = 100.0
    tab = fits.BinTableHDU.from_columns([fits.Column("x", "D", array=[1.0])], name="CAT")
    fits.HDUList([primary, one, two, tab]).writeto(path)
    return path


def test_read_image_ext_hdu_inherit(tmp_path):
    p = _mef(str(tmp_path / "m.fits"))
    img, hdr = read_image(p)                       # the first 2-D image
    assert img.shape == (4, 5) and hdr["EXTNAME"] == "CCD1" and "GAIN" not in hdr
    img, hdr = read_image(p + "[2]")
    assert img.shape == (6, 7) and img.dtype == np.float32
    assert hdr["GAIN"] == 3.0 and hdr["SATURATE"] == 100.0      # its own keys win
    assert hdr["HISTORY"] == ["camera pipeline v7"]            # the primary's, inherited
    assert read_image(p + "[ccd2]")[0].shape == (6, 7)
    assert read_image(p, hdu="CCD2")[0].shape == (6, 7)
    assert read_image(p, hdu=1)[0].shape == (4, 5)
    assert read_image(p + "[1]", hdu=2)[0].shape == (4, 5)      # [EXT] beats --hdu
    for spec, hdu, problem in ((p + "[9]", None, "has no HDU 9"),
                               (p + "[CCD3]", None, "has no extension 'CCD3'"),
                               (p + "[3]", None, "HDU 3 is a table, not an image"),
                               (p + "[0]", None, "HDU 0 holds no image data"),
                               (p, "x y", "cannot read the extension")):
        with pytest.raises(InputError, match=re.escape(problem)):
            read_image(spec, hdu)
    t, _ = read_table(p + "[CAT]")
    assert t["x"].tolist() == [1.0]
    with pytest.raises(InputError, match="extension 1 is not a table"):
        read_table(p + "[1]")


def test_tools_take_file_ext_and_refuse_bad_ones(tmp_path, capsys):
    img = str(tmp_path / "f.fits")
    fits.HDUList([fits.PrimaryHDU(), fits.ImageHDU(_field(), name="SCI")]).writeto(img)
    out = str(tmp_path / "p.fits")
    assert findpeaks_cli.main([img + "[SCI]", "-o", out, "-q"]) == 0
    ref = fitsio.read(out)
    assert findpeaks_cli.main([img, "-o", out, "-q", "--hdu", "1"]) == 0
    np.testing.assert_array_equal(fitsio.read(out), ref)
    capsys.readouterr()
    for argv, problem in (([img + "[5]"], "has no HDU 5"), ([img + "[0]"], "no image data"),
                          ([img, "--hdu", "NOPE"], "has no extension 'NOPE'"),
                          ([img + "[1", ], "no such file"),
                          ([str(tmp_path / "none.fits[1]")], "no such file")):
        os.path.exists(out) and os.unlink(out)
        assert findpeaks_cli.main([*argv, "-o", out]) == 2
        err = capsys.readouterr().err
        assert problem in err and len(err.splitlines()) == 1, err
        assert not os.path.exists(out)
    # -o onto the input file, named with its extension, is refused
    assert findpeaks_cli.main([img + "[1]", "-o", img]) == 2
    assert "overwrite an input" in capsys.readouterr().err


# -- weight and flag maps ------------------------------------------------------------------

def test_weight_and_flag_map_validation():
    shape = (3, 4)
    w = np.ones(shape)
    w[0, 0] = np.nan
    assert check_weight(w, shape)[0, 0] == 0.0
    for bad, problem in ((-w, "negative"), (np.full(shape, np.inf), "infinite"),
                         (np.zeros(shape), "zero everywhere"), (np.ones((2, 2)), "shape")):
        with pytest.raises(InputError, match=problem):
            check_weight(bad, shape)
    flags = np.array([[0, 1, 2, 4], [0, 0, 8, 0], [3, 0, 0, 0]])
    assert flag_mask(flags, shape).sum() == 5
    assert flag_mask(flags, shape, bits=2).tolist()[0] == [False, False, True, False]
    assert flag_mask(flags.astype(float), shape, bits=1).sum() == 2
    with pytest.raises(InputError, match="integers"):
        flag_mask(flags + 0.5, shape)


def test_flag_map_and_weight_options(tmp_path, capsys):
    img = str(tmp_path / "i.fits")
    write_image(img, _field())
    flag = np.zeros((96, 96), np.int16)
    flag[35:46, 25:36] = 4                       # around the first object
    fmap = str(tmp_path / "flag.fits")
    fitsio.write(fmap, flag)
    out = str(tmp_path / "p.fits")
    assert findpeaks_cli.main([img, "-o", out, "-q"]) == 0
    plain = fitsio.read(out)
    assert findpeaks_cli.main([img, "-o", out, "-q", "--flag-map", fmap, "--flag-bits",
                               "1"]) == 0     # bit 4 not selected: nothing masked
    np.testing.assert_array_equal(fitsio.read(out), plain)
    assert findpeaks_cli.main([img, "-o", out, "-q", "--flag-map", fmap]) == 0
    got = fitsio.read(out)
    from ksb import flags as F
    hit = np.hypot(got["x"] - 31.3, got["y"] - 41.7) < 3
    assert not hit.any() or (got["flags"][hit] & F.DET_MASKED).all()
    wmap = str(tmp_path / "w.fits")
    fitsio.write(wmap, -np.ones((96, 96), np.float32))
    assert findpeaks_cli.main([img, "-o", out, "--weight", wmap]) == 2
    err = capsys.readouterr().err
    assert "w.fits: weight map has negative values" in err and len(err.splitlines()) == 1
    fitsio.write(str(tmp_path / "w2.fits"), np.ones((5, 5), np.float32))
    assert measure_cli.main([img, str(tmp_path / "p.fits"), "-o", str(tmp_path / "s.fits"),
                             "--weight", str(tmp_path / "w2.fits")]) == 2
    assert "weight map shape (5, 5) differs" in capsys.readouterr().err


def test_uniform_weight_map_equals_sigma_sky():
    """A constant weight map 1/s^2 gives what --sigma-sky s gives."""
    img = _field()
    s = 5.0
    a = ksb.findpeaks(img, sigma_sky=s)
    b = ksb.findpeaks(img, weight=np.full(img.shape, 1 / s**2))
    np.testing.assert_array_equal(a[["x", "y", "rg"]], b[["x", "y", "rg"]])
    np.testing.assert_allclose(a["nu"], b["nu"], rtol=2e-6)
    sa = ksb.measure(img, a, sigma_sky=s)
    sb = ksb.measure(img, a, weight=np.full(img.shape, 1 / s**2))
    inside = sa["flags"] == 0   # (off the image the weight map knows there is no noise)
    assert inside.sum() >= 2
    np.testing.assert_allclose(sa["snr"][inside], sb["snr"][inside], rtol=1e-12)
    np.testing.assert_allclose(sb["sigsky"][inside], s, rtol=1e-12)


# -- column mappings -----------------------------------------------------------------------

def test_column_mapping_parse_and_apply():
    m = colmap.parse("sextractor,x=XWIN_IMAGE, y = 1*YWIN_IMAGE,rg=FLUX_RADIUS*2")
    assert m["x"] == (1.0, "xwin_image", False) and m["rg"] == (2.0, "flux_radius", False)
    assert m["id"] == (1.0, "number", True)    # optional: left out without NUMBER
    assert colmap.PRESETS["sextractor"]["rg"][0] == pytest.approx(1.3296, abs=1e-4)
    for text, problem in (("foo", "neither a preset"), ("z=X", "cannot map 'z'"),
                          ("x=1.5", "is not COLUMN"), ("x=0*X", "non-zero"), (",", "empty")):
        with pytest.raises(InputError, match=problem):
            colmap.parse(text)
    t = np.zeros(2, dtype=[("number", "i4"), ("x_image", "f4"), ("flux_radius", "f4", (2,))])
    t["number"], t["x_image"], t["flux_radius"] = [5, 6], [1.5, 2.5], [[1, 9], [2, 9]]
    got = colmap.apply(t, colmap.parse("id=NUMBER,x=X_IMAGE,y=X_IMAGE,rg=2*FLUX_RADIUS"))
    assert got.dtype.names[:4] == ("id", "x", "y", "rg")
    assert got["rg"].tolist() == [2.0, 4.0] and got["id"].tolist() == [5, 6]
    assert "x_image" in got.dtype.names                 # carried through
    with pytest.raises(InputError, match="no column 'nope'"):
        colmap.apply(t, colmap.parse("x=nope"))
    nonum = colmap.apply(t[["x_image", "flux_radius"]], colmap.parse("sextractor,y=X_IMAGE"))
    assert "id" not in nonum.dtype.names and nonum["rg"][0] == pytest.approx(1.3296, 1e-4)
    with pytest.raises(InputError, match="id must be an integer"):
        colmap.apply(t, colmap.parse("id=X_IMAGE"))


# -- configs ---------------------------------------------------------------------------

def test_packaged_configs_by_name(tmp_path, capsys):
    names = cfg.packaged()
    assert {"chain", "skymaker", "stuff", "gaussian"} <= set(names)
    assert [f"psf{i}" for i in range(1, 9)] == [n for n in names if n.startswith("psf")]
    assert cfg.find("psf5").endswith(os.path.join("configs", "psf", "psf5.yaml"))
    with pytest.raises(ConfigError, match="no such config file.*psf1"):
        cfg.find("psf9")
    with pytest.raises(ConfigError, match="no such config file"):
        cfg.find("chain.yaml" if not os.path.exists("chain.yaml") else "nonexistent.yaml")
    from ksb.cli import skymaker as skymaker_cli
    assert skymaker_cli.main(["--print-config", "-c", "psf5"]) == 0
    assert "defocus:" in capsys.readouterr().out


@pytest.mark.parametrize("tool", ["findpeaks", "measure", "psffit", "shear", "skymaker",
                                  "stuff"])
def test_print_config_round_trips(tool, tmp_path, capsys):
    import importlib

    main = importlib.import_module(f"ksb.cli.{tool}").main
    extra = {"findpeaks": ["--nu-min", "5.5"], "measure": ["--box-factor", "2.5"],
             "psffit": ["--order", "1"], "shear": ["--nboot", "50"],
             "skymaker": ["--psf-seeing", "0.9", "--wcs-rotation", "12"],
             "stuff": ["--g1", "0.02"]}[tool]
    assert main(["--print-config", "-c", "chain", *extra]) == 0
    first = capsys.readouterr().out
    path = tmp_path / "eff.yaml"
    path.write_text(first)
    assert main(["--print-config", "-c", str(path)]) == 0
    assert capsys.readouterr().out == first
    assert first.startswith(f"{tool}:\n")


def test_missing_input_still_a_usage_error(capsys):
    assert findpeaks_cli.main(["-o", "x.fits"]) == 2
    assert "Missing argument 'IMAGE'" in capsys.readouterr().err
    assert findpeaks_cli.main(["image.fits"]) == 2
    assert "Missing option '-o'" in capsys.readouterr().err


# -- provenance ----------------------------------------------------------------------------

def test_history_merge_keeps_each_step_once():
    cat = provenance.history("ksb-stuff", ["ksb-stuff"], {}, {"a": 1})
    img = provenance.history("ksb-skymaker", ["ksb-skymaker"], {"CATALOG": "c"}, {},
                             previous=cat)
    peaks = provenance.history("ksb-findpeaks", ["ksb-findpeaks"], {"IMAGE": "i"}, {},
                               previous=img)
    merged = provenance.merge(["camera line"] + img, {"HISTORY": peaks})
    steps = [b[0].split()[0] for b in provenance.blocks(merged)]
    assert steps == ["camera", "ksb-stuff", "ksb-skymaker", "ksb-findpeaks"]
    assert provenance.merge(peaks, img) == peaks


def test_version_is_git_describe_in_a_checkout():
    v = provenance.version()
    assert v and " " not in v
    if os.path.exists(os.path.join(ROOT, ".git")):
        out = subprocess.run(["git", "-C", ROOT, "describe", "--tags", "--always", "--dirty"],
                             capture_output=True, text=True, check=False)
        if out.returncode == 0:
            assert v == out.stdout.strip()
    assert ksb.__version__ and ksb.__version__ != "0.0.0+unknown"


# -- table metadata --------------------------------------------------------------------------

def test_every_schema_unit_parses_in_astropy():
    import astropy.units as u

    with warnings.catch_warnings():
        warnings.simplefilter("error")
        for unit in schema.all_units():
            u.Unit(unit, format="fits")
    assert "adu" in schema.all_units() and "ADU" not in schema.all_units()


def test_table_metadata(tmp_path):
    t = schema.empty("catalogue", 2)
    p = str(tmp_path / "c.fits")
    write_table(p, t, header=[("NANKEY", float("nan"), "left out"), ("OK", 1.5, "kept"),
                              ("LONGVAL", "v" * 100, "long")], table_name="catalogue")
    with fits.open(p, checksum=True) as hdul:
        h = hdul[1].header
        assert hdul[1].name == "CATALOGUE"
        assert "NANKEY" not in h and h["OK"] == 1.5 and h["LONGVAL"] == "v" * 100
        assert h["LONGSTRN"] == "OGIP 1.0"
        i = [h[f"TTYPE{k}"] for k in range(1, h["TFIELDS"] + 1)].index("type") + 1
        assert h[f"TCOMM{i}"] == schema.column("catalogue", "type").doc   # in full
        assert "CHECKSUM" in hdul[0].header and "DATASUM" in h
    with open(p, "rb") as fh:
        raw = fh.read()
    cards = [raw[i:i + 80] for i in range(0, raw.index(b"END     ", 2880) + 80, 80)]
    pix = [k for k, c in enumerate(cards) if c.startswith(b"PIXCONV ")]
    assert len(pix) == 1 and not cards[pix[0] + 1].startswith(b"CONTINUE")
    assert b"'nan'" not in raw


# -- the Python API ----------------------------------------------------------------------------

def test_api_reads_the_header_as_the_tools_do(tmp_path):
    """ksb.findpeaks(file) and ksb.measure equal the tools column for column, SATURATE
    honoured in both (the array API too when given the header)."""
    img = _field(sat=800.0)
    p = str(tmp_path / "i.fits")
    write_image(p, img, header=[("SATURATE", 800.0, ""), ("MAGZP", 27.0, "")])
    out = str(tmp_path / "p.fits")
    assert findpeaks_cli.main([p, "-o", out, "-q"]) == 0
    cli, _ = read_table(out)
    for api in (ksb.findpeaks(p), ksb.findpeaks(img, header={"SATURATE": 800.0})):
        assert api.dtype.names == cli.dtype.names
        for name in cli.dtype.names:
            np.testing.assert_array_equal(api[name], cli[name], err_msg=name)
    from ksb import flags as F
    assert (cli["flags"] & F.DET_SATURATED).any()
    assert len(ksb.findpeaks(img)) != len(cli) or not (
        ksb.findpeaks(img)["flags"] & F.DET_SATURATED).any()   # without the header: not
    shapes = str(tmp_path / "s.fits")
    assert measure_cli.main([p, out, "-o", shapes, "-q"]) == 0
    scli, _ = read_table(shapes)
    sapi = ksb.measure(p, out)
    for name in scli.dtype.names:
        np.testing.assert_array_equal(sapi[name], scli[name], err_msg=name)
    assert np.isfinite(scli["mag"]).any() and ksb.measure.MeasureConfig is not None
    with pytest.raises(KsbValueError, match="unknown option 'nu_mim'"):
        ksb.findpeaks(img, nu_mim=3)


def test_import_ksb_is_cheap_and_exposes_the_api():
    code = ("import sys, ksb; heavy = [m for m in ('numpy', 'astropy', 'fitsio', 'scipy', "
            "'click', 'ksb.api') if m in sys.modules]; print(heavy); "
            "print(callable(ksb.findpeaks), callable(ksb.measure), callable(ksb.shear), "
            "callable(ksb.psffit), ksb.SkyConfig.__name__)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True).stdout.splitlines()
    assert out[0] == "[]"
    assert out[1] == "True True True True SkyConfig"


def test_version_option(capsys):
    assert findpeaks_cli.main(["--version"]) == 0
    out = capsys.readouterr().out
    assert out.startswith("ksb-findpeaks, version ") and provenance.version() in out


def test_without_galsim_ksb_stuff_says_which_extra(tmp_path):
    """pip install ksb without [sim]: ksb-stuff gives a one-line hint, exit 2;
    ksb-skymaker needs no GalSim."""
    code = ("import sys; sys.modules['galsim'] = None\n"
            "from ksb.cli import {tool} as t\n"
            "sys.exit(t.main({argv!r}))")
    env = {**os.environ, "KSB_CACHE": "off"}
    stuff = [sys.executable, "-c", code.format(tool="stuff", argv=[
        "-o", str(tmp_path / "c.fits"), "--nx", "64", "--ny", "64"])]
    out = subprocess.run(stuff, capture_output=True, text=True, env=env, check=False)
    assert out.returncode == 2 and out.stderr.count("\n") == 1, out.stderr
    assert "pip install 'ksb[sim]'" in out.stderr and not (tmp_path / "c.fits").exists()
    listfile = tmp_path / "l.list"
    listfile.write_text("100 32.0 32.0 20.0\n")
    sky = [sys.executable, "-c", code.format(tool="skymaker", argv=[
        str(listfile), "-o", str(tmp_path / "i.fits"), "--nx", "64", "--ny", "64", "-q",
        "--stars-density", "0", "--aureole-radius", "0", "--psf-model", "gaussian"])]
    out = subprocess.run(sky, capture_output=True, text=True, env=env, check=False)
    assert out.returncode == 0, out.stderr


def test_make_help_lists_every_target():
    with open(os.path.join(ROOT, "Makefile")) as fh:
        text = fh.read()
    targets = set()
    for line in text.splitlines():
        m = re.match(r"^([a-z][a-z0-9_-]*(?:\s+[a-z][a-z0-9_-]*)*)\s*:(?!=)", line)
        if m and not line.startswith("\t"):
            targets.update(m.group(1).split())
    m = re.search(r"\$\(addprefix table-,\$\(TAGS\)\)", text)
    if m:
        targets.update(f"table-{t}" for t in re.search(r"^TAGS := (.*)$", text,
                                                       re.MULTILINE).group(1).split())
    out = subprocess.run(["make", "-s", "-C", ROOT, "help"], capture_output=True, text=True,
                         check=True).stdout
    listed = set(re.findall(r"^make ([a-z][a-z0-9_-]*)", out, re.MULTILINE))
    assert targets - listed == set(), out
