"""ksb-stuff command line: outputs, header, SkyMaker list, errors."""

import fitsio
import numpy as np
import pytest

from ksb.cli.stuff import TOOL, main, stuff_config
from ksb.sim.skylist import read_skymaker_list
from ksb.sim.stuff import StuffConfig, make_catalogue

SMALL = ["--nx", "300", "--ny", "200", "--mag-limits", "16,26"]


def test_writes_catalogue_list_and_header(tmp_path, capsys):
    out, lst = tmp_path / "cat.fits", tmp_path / "cat.list"
    assert main(SMALL + ["-o", str(out), "--seed", "7", "--g1", "0.05", "--g2", "-0.02",
                         "--rotate", "90", "--list", str(lst)]) == 0
    assert capsys.readouterr().out == ""  # stdout stays clean
    t, h = fitsio.read(str(out), header=True)
    assert (h["G1"], h["G2"], h["SEED"], h["ROTATE"]) == (0.05, -0.02, 7, 90.0)
    assert h["NGAL"] == len(t) > 10 and h["PIXSCALE"] == 0.206
    assert "ksb-stuff" in str(h)
    units = {h[f"TTYPE{i}"]: h.get(f"TUNIT{i}", "") for i in range(1, h["TFIELDS"] + 1)}
    assert units["bulge_re"] == "arcsec" and units["disk_pa0"] == "deg"
    # the same as the library with the same seed
    cfg = StuffConfig(nx=300, ny=200, mag_limits=(16.0, 26.0))
    ref = make_catalogue(cfg, np.random.default_rng(7), g1=0.05, g2=-0.02, rotate=90.0)
    for name in ref.dtype.names:
        np.testing.assert_array_equal(t[name], ref[name], err_msg=name)
    # the SkyMaker list holds the rendered (sheared) shapes, in order
    sl = read_skymaker_list(lst)
    assert len(sl) == len(t) and np.all(sl["code"] == 200)
    for a, b in [("x", "x"), ("mag", "mag"), ("bt", "bt"), ("bulge_re", "bulge_re"),
                 ("disk_h", "disk_h"), ("disk_q", "disk_q"), ("disk_pa", "disk_pa"),
                 ("z", "z"), ("hubble_t", "hubble_t")]:
        np.testing.assert_allclose(sl[a], t[b], atol=1e-4, err_msg=a)


def test_config_file_and_command_line_precedence(tmp_path):
    cfgfile = tmp_path / "c.yaml"
    cfgfile.write_text("stuff:\n  nx: 250\n  ny: 250\n  mag_limits: [16, 25]\n  g1: 0.1\n"
                       "  disk:\n    thickness: 0.2\n  lf:\n    alpha: [-0.5, -0.5, -1, -1.2, "
                       "-1.5, -1.5]\n")
    out = tmp_path / "c.fits"
    assert main(["-c", str(cfgfile), "-o", str(out), "--g1", "0.02", "-q"]) == 0
    t, h = fitsio.read(str(out), header=True)
    assert h["G1"] == 0.02
    assert t["disk_q0"].min() >= 0.2 - 1e-12
    assert t["mag"].max() <= 25.0


def test_the_paper_config_runs(tmp_path):
    out = tmp_path / "p.fits"
    # configs/stuff.yaml on a smaller field: only nx/ny overridden
    assert main(["-c", "configs/stuff.yaml", "--nx", "200", "--ny", "200", "-o", str(out),
                 "-q"]) == 0
    h = fitsio.read_header(str(out), 1)
    assert h["BAND"] == "ACS_wfc_F814W" and h["MAGSYS"] == "vega"


@pytest.mark.parametrize("args, words", [
    (["--g1", "0.8", "--g2", "0.7"], "must be below 1"),
    (["--band", "Johnson_Q"], "no GalSim bandpass"),
    (["--bt", "1,0.5"], "entries for 6"),
    (["--sed-disk", "E,E,Sbc,Sbc,Scd,Sxx"], "no GalSim SED"),
    (["--mag-limits", "28,16"], "--mag-limits"),
    (["--inclination", "random"], "random"),
    (["--list", "/no/such/dir/x.list"], "output directory does not exist"),
])
def test_bad_input_one_line_exit_2_no_output(tmp_path, capsys, args, words):
    out = tmp_path / "bad.fits"
    assert main(SMALL + ["-o", str(out)] + args) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("ksb-stuff: error:") and words in err and "\n" not in err
    assert not out.exists()


def test_unknown_config_key_is_an_error(tmp_path, capsys):
    cfgfile = tmp_path / "c.yaml"
    cfgfile.write_text("stuff:\n  disk:\n    scale: 2\n")
    assert main(["-c", str(cfgfile), "-o", str(tmp_path / "o.fits")]) == 2
    assert "unknown option 'disk.scale'" in capsys.readouterr().err


def test_help_documents_units_and_conventions(capsys):
    assert main(["--help"]) == 0
    text = " ".join(capsys.readouterr().out.split())
    for words in ("semi-major", "1-based", "GalSim sign", "--disk-rstar", "kpc/h",
                  "--rotate", "SkyMaker", "--seed"):
        assert words in text, words


def test_defaults_are_the_library_defaults():
    d = StuffConfig()
    assert StuffConfig.from_values({o.name: o.default for o in TOOL.options}) == d
    assert stuff_config() == d


def test_options_are_declared_once_on_the_config():
    """The model's options are StuffConfig's fields; the CLI adds only its own."""
    names = [o.name for o in TOOL.options]
    assert names[:len(StuffConfig.options())] == [o.name for o in StuffConfig.options()]
    assert names[len(StuffConfig.options()):] == ["g1", "g2", "rotate", "list", "seed"]
    assert "lf.phistar" in names and "sed_bulge" in names


def test_paper_config_loads_as_the_library_config():
    cfg = stuff_config("configs/stuff.yaml")
    assert cfg == StuffConfig(h0=65.0, band="ACS_wfc_F814W")
    # the per-type SEDs are tuples of names, given "E,E,Sbc" on the command line
    sed = {o.name: o for o in TOOL.options}["sed_disk"]
    assert sed.convert("E, E,Sbc,Sbc,Scd,Im", "command line") == StuffConfig().sed_disk


def test_an_empty_catalogue_is_a_success(tmp_path):
    from ksb.fits import read_table
    out, lst = tmp_path / "e.fits", tmp_path / "e.list"
    assert main(["--nx", "20", "--ny", "20", "--mag-limits", "16,17", "-o", str(out),
                 "--list", str(lst), "-q"]) == 0
    t, h = read_table(str(out))
    assert len(t) == 0 and h["NGAL"] == 0 and "bulge_re0" in t.dtype.names
    assert len(read_skymaker_list(lst)) == 0


def test_list_and_catalogue_must_be_different_files(tmp_path, capsys):
    """--list X -o X used to leave only the list (the catalogue overwritten)."""
    out = tmp_path / "same.fits"
    assert main(SMALL + ["-o", str(out), "--list", str(out)]) == 2
    err = capsys.readouterr().err
    assert "two outputs are the same file" in err and not out.exists()
