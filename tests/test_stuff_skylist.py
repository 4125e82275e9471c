"""SkyMaker ASCII list reader/writer (ksb.sim.skylist)."""

import numpy as np
import pytest

from ksb import schema
from ksb.errors import InputError
from ksb.sim.skylist import (
    format_skymaker_list,
    parse_skymaker_list,
    read_skymaker_list,
    write_skymaker_list,
)

# a line as Stuff prints it (13 fields) and one as SkyMaker re-prints it (+ noise area)
STUFF_LINE = ("200  1021.3456   17.0001  23.1234 0.320     0.412 0.703  +12.34     0.250 "
              "0.456  -77.70  0.91234  +2.0")
SKYMAKER_LINE = STUFF_LINE + "      123.45"


def test_fields_in_skymaker_order():
    t = parse_skymaker_list("# comment\n\n" + STUFF_LINE + "\n100 5.5 6.5 17.0\n")
    assert t.dtype == schema.dtype("skylist")
    g, s = t
    assert (g["id"], g["code"], s["id"], s["code"]) == (1, 200, 2, 100)
    expect = dict(x=1021.3456, y=17.0001, mag=23.1234, bt=0.32, bulge_n=4.0, bulge_re=0.412,  # noqa: C408
                  bulge_q=0.703, bulge_pa=12.34, disk_h=0.25, disk_q=0.456, disk_pa=-77.7,
                  z=0.91234, hubble_t=2.0)
    for k, v in expect.items():
        assert g[k] == pytest.approx(v), k
    assert (s["x"], s["y"], s["mag"]) == (5.5, 6.5, 17.0)
    assert np.isnan(s["bt"]) and np.isnan(s["disk_h"])
    assert parse_skymaker_list(SKYMAKER_LINE)[0]["hubble_t"] == 2.0


def test_sersic_code_210_and_defaults():
    t = parse_skymaker_list("210 1 2 20 0.5 2.5 0.3 0.8\n200 1 2 20\n",
                            rng=np.random.default_rng(1))
    assert (t["bulge_n"][0], t["bulge_re"][0], t["bulge_q"][0]) == (2.5, 0.3, 0.8)
    assert t["disk_h"][0] == 1.0 and t["z"][0] == 0.0
    assert (t["bt"][1], t["bulge_re"][1], t["disk_q"][1]) == (1.0, 1.0, 1.0)
    # missing angles are drawn (as SkyMaker does), reproducibly from the rng
    assert -180 <= t["bulge_pa"][1] < 180 and t["bulge_pa"][1] != t["disk_pa"][1]
    t2 = parse_skymaker_list("210 1 2 20 0.5 2.5 0.3 0.8\n200 1 2 20\n",
                             rng=np.random.default_rng(1))
    assert t2["bulge_pa"][1] == t["bulge_pa"][1]


def test_round_trip_keeps_order_and_values(tmp_path):
    rng = np.random.default_rng(3)
    t = schema.empty("skylist", 7)
    t["code"] = [200, 100, 210, 200, 100, 200, 210]
    t["id"] = np.arange(1, 8)
    for c in ("x", "y"):
        t[c] = rng.uniform(1, 2048, 7)
    t["mag"] = rng.uniform(18, 28, 7)
    gal = t["code"] != 100
    for c, lo, hi in [("bt", 0, 1), ("bulge_re", 0.001, 3), ("bulge_q", 0.1, 1),
                      ("bulge_pa", -180, 180), ("disk_h", 0.001, 3), ("disk_q", 0.05, 1),
                      ("disk_pa", -180, 180), ("z", 0, 6)]:
        t[c][gal] = rng.uniform(lo, hi, gal.sum())
    t["bulge_n"][gal] = np.where(t["code"][gal] == 210, 1.7, 4.0)
    t["hubble_t"][gal] = 4.0
    path = tmp_path / "a.list"
    write_skymaker_list(path, t, comments=["made by a test"])
    assert path.read_text().startswith("# made by a test\n")
    back = read_skymaker_list(path)
    assert list(back["code"]) == list(t["code"])
    for c in t.dtype.names:
        np.testing.assert_allclose(back[c], t[c], atol=1e-4, err_msg=c)


def test_catalogue_rows_become_galaxies():
    t = schema.empty("catalogue", 2)
    for c in t.dtype.names:
        if t.dtype[c].kind == "f":
            t[c] = 0.5
    text = format_skymaker_list(t)
    assert [line.split()[0] for line in text.splitlines()] == ["200", "200"]
    assert len(text.splitlines()[0].split()) == 13


@pytest.mark.parametrize("text, words", [
    ("200 1 2 abc\n", "line 1: not a list of numbers"),
    ("# c\n300 1 2 20 5\n", "line 2: code 300: raster objects are not supported"),
    ("999 1 2 20\n", "unknown object code"),
    ("200 1 2\n", "at least"),
    ("100 1 2 20 1 2\n", "too many"),
])
def test_bad_lines(text, words):
    with pytest.raises(InputError, match=words):
        parse_skymaker_list(text, source="x.list")


def test_missing_and_binary_file(tmp_path):
    with pytest.raises(InputError, match="no such file"):
        read_skymaker_list(tmp_path / "nope.list")
    p = tmp_path / "bin.list"
    p.write_bytes(b"\x00\xff\xfe")
    with pytest.raises(InputError, match="cannot read"):
        read_skymaker_list(p)
