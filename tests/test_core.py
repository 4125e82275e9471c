"""The shared core: config, FITS I/O, provenance, flags, schema."""

from dataclasses import dataclass

import fitsio
import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from ksb import flags as F
from ksb import schema
from ksb.config import Config, Option, from_values, load, nested, param, resolve
from ksb.errors import ConfigError, InputError, KsbError, KsbValueError
from ksb.fits import atomic_output, image_meta, read_image, read_table, write_image, write_table
from ksb.provenance import unwrap, wrap

OPTS = (
    Option("alpha", float, 1.0, "pix", "a float", ge=0.0),
    Option("n", int, 3, "", "an int"),
    Option("mode", str, "a", "", "a choice", choices=("a", "b")),
    Option("switch", bool, False, "", "a switch"),
    Option("scales", tuple, (1.0, 2.0), "pix", "a list"),
    Option("psf.defocus", float, 0.0, "arcsec", "nested"),
)


def _yaml(tmp_path, text):
    p = tmp_path / "c.yaml"
    p.write_text(text)
    return str(p)


def test_config_flat_sections_nested_and_precedence(tmp_path):
    path = _yaml(tmp_path, "alpha: 2\nmeasure:\n  n: 5\n  psf:\n    defocus: 0.3\n"
                           "shear:\n  whatever: 1\n")
    got = load(path, OPTS, "measure")
    assert got == {"alpha": 2.0, "n": 5, "psf.defocus": 0.3}  # other sections ignored
    eff = resolve(OPTS, got, {"alpha": 9.0, "n": None})
    assert eff["alpha"] == 9.0 and eff["n"] == 5 and eff["mode"] == "a"
    assert load(_yaml(tmp_path, "psf:\n  defocus: 0.1\n"), OPTS, "measure") == {
        "psf.defocus": 0.1}
    assert load(_yaml(tmp_path, "scales: 1, 2.5\nswitch: yes\n"), OPTS, "measure") == {
        "scales": (1.0, 2.5), "switch": True}


@dataclass(frozen=True)
class _Inner(Config):
    width: float = param(2.0, "pix", "a width", gt=0.0)
    terms: tuple = param((0.0,), "arcsec", "c0 or c0,cx,cy", length=(1, 3))


@dataclass(frozen=True)
class _Outer(Config):
    lo: float = param(1.0, "pix", "low end", ge=0.0)
    hi: float = param(5.0, "pix", "high end")
    kind: str = param("a", "", "a choice", choices=("a", "b"))
    names: tuple = param(("E", "Sbc"), "", "names", item=str, name="sed.names")
    inner: _Inner = nested(_Inner)
    flat: _Inner = nested(_Inner, prefix="")
    internal: int = 7  # not an option

    def check(self):
        if self.hi <= self.lo:
            raise ConfigError(f"must exceed lo ({self.lo:g})", "hi")


def test_config_dataclass_options_declared_once():
    opts = {o.name: o for o in _Outer.options()}
    assert list(opts) == ["lo", "hi", "kind", "sed.names", "inner.width", "inner.terms",
                          "width", "terms"]
    assert opts["inner.width"].flag == "--inner-width" and opts["inner.width"].gt == 0.0
    assert opts["inner.width"].path == ("inner", "width")
    assert opts["width"].path == ("flat", "width")
    assert opts["sed.names"].default == ("E", "Sbc") and opts["sed.names"].item is str
    assert "internal" not in opts and _Outer.options(exclude=("lo",))[0].name == "hi"


def test_config_from_values_builds_nested_and_round_trips():
    c = from_values(_Outer, {"hi": 9.0, "inner.width": 3.0, "terms": [0.1, 0.2, 0.3],
                             "kind": None, "not_mine": 1}, lo=2.0)
    assert c.hi == 9.0 and c.lo == 2.0 and c.kind == "a"  # None keeps the default
    assert c.inner.width == 3.0 and c.flat.terms == (0.1, 0.2, 0.3) and c.flat.width == 2.0
    assert from_values(_Outer, c.values()) == c
    assert _Outer.from_values(c.values()) == c


@pytest.mark.parametrize("kw,needle", [
    ({"lo": -1.0}, "below the minimum"),
    ({"lo": float("nan")}, "not a finite number"),
    ({"hi": float("inf")}, "not a finite number"),
    ({"kind": "c"}, "not one of"),
    ({"hi": 0.5}, "hi: must exceed lo"),
    ({"flat": _Inner(width=1.0, terms=(1.0, 2.0, 3.0))}, None),
])
def test_config_dataclass_validates_every_value(kw, needle):
    if needle is None:
        _Outer(**kw)
        return
    with pytest.raises(ConfigError, match=needle):
        _Outer(**kw)


@pytest.mark.parametrize("kw,needle", [
    ({"width": 0.0}, "must be above 0"),
    ({"terms": (1.0, 2.0)}, "needs 1 or 3 values"),
    ({"terms": (1.0, float("nan"), 2.0)}, "not a finite number"),
])
def test_config_nested_dataclass_validates(kw, needle):
    with pytest.raises(ConfigError, match=needle):
        _Inner(**kw)


@pytest.mark.parametrize("opt,raw,want", [
    (Option("s", tuple, (), "", "floats"), "1, 2.5", (1.0, 2.5)),
    (Option("s", tuple, (), "", "floats"), 3, (3.0,)),
    (Option("s", tuple, (), "", "names", item=str), "E,Sbc", ("E", "Sbc")),
    (Option("n", int, 0, "", "an int"), "1e3", 1000),
    (Option("n", int, 0, "", "an int"), 4.0, 4),
    (Option("b", bool, False, "", "a switch"), "no", False),
])
def test_option_convert(opt, raw, want):
    assert opt.convert(raw, "command line") == want


@pytest.mark.parametrize("opt,raw", [
    (Option("s", tuple, (), "", "floats"), "1,nan,3"),
    (Option("x", float, 1.0, "", "a float"), "inf"),
    (Option("x", float, 1.0, "", "a float"), "1e999"),
    (Option("x", float, 1.0, "", "a float"), [1.0]),
    (Option("n", int, 0, "", "an int"), "2.5"),
    (Option("n", int, 0, "", "an int"), True),
    (Option("b", bool, False, "", "a switch"), 2),
    (Option("t", str, "", "", "text"), 5),
])
def test_option_convert_refuses(opt, raw):
    with pytest.raises(ConfigError, match="command line: "):
        opt.convert(raw, "command line")


def test_errors_are_also_builtin():
    assert issubclass(KsbValueError, ValueError) and issubclass(InputError, KsbValueError)
    assert issubclass(ConfigError, InputError) and issubclass(KsbValueError, KsbError)
    assert str(KsbValueError("must be below 1", "g1, g2")) == "g1, g2: must be below 1"


def test_yaml_nan_is_refused(tmp_path):
    with pytest.raises(ConfigError, match="alpha: nan is not a finite number"):
        load(_yaml(tmp_path, "alpha: .nan\n"), OPTS, "measure")


@pytest.mark.parametrize("text,needle", [
    ("alpah: 1\n", "unknown option 'alpah'"),
    ("alpha: -1\n", "below the minimum"),
    ("n: 2.5\n", "not a valid int"),
    ("mode: c\n", "not one of"),
    ("switch: maybe\n", "not a valid bool"),
    ("[1, 2]\n", "must be a YAML mapping"),
    ("alpha: [\n", "not valid YAML"),
    ("nosuch:\n  x: 1\n", "unknown section"),
])
def test_config_errors_name_file_and_key(tmp_path, text, needle):
    path = _yaml(tmp_path, text)
    with pytest.raises(ConfigError) as exc:
        load(path, OPTS, "measure")
    assert needle in str(exc.value) and path in str(exc.value)


def test_read_table_native_lowercase_and_empty(tmp_path):
    arr = np.zeros(3, dtype=[("X", ">f8"), ("Flags", ">i4")])
    arr["X"] = [1.0, 2.0, 3.0]
    p = str(tmp_path / "t.fits")
    fitsio.write(p, arr, clobber=True)
    t, hdr = read_table(p, required=("x",))
    assert t.dtype.names == ("x", "flags")
    assert t.dtype["x"].byteorder in "=<" and t["x"].tolist() == [1.0, 2.0, 3.0]
    fitsio.write(str(tmp_path / "e.fits"), arr[:0], clobber=True)
    e, _ = read_table(str(tmp_path / "e.fits"))
    assert len(e) == 0 and e.dtype.names == ("x", "flags")
    with pytest.raises(InputError, match="table is empty"):
        read_table(str(tmp_path / "e.fits"), nonempty=True)
    with pytest.raises(InputError, match="no column 'y'"):
        read_table(p, required=("x", "y"))


def test_write_table_units_docs_and_history(tmp_path):
    t = schema.empty("peaks", 2)
    p = str(tmp_path / "p.fits")
    write_table(p, t, header=[("HISTORY", "step one", ""), ("NGAL", 2, "count")],
                table_name="peaks")
    with fitsio.FITS(p) as f:
        h = f[1].read_header()
    names = [h[f"TTYPE{i}"] for i in range(1, h["TFIELDS"] + 1)]
    assert names == schema.names("peaks")
    assert h[f"TUNIT{names.index('x') + 1}"] == "pix"
    assert h["NGAL"] == 2
    _, hd = read_table(p)
    assert hd["HISTORY"] == ["step one"]


def test_read_image_dtype_dims_and_meta(tmp_path):
    p = str(tmp_path / "i.fits")
    write_image(p, np.ones((4, 5)), header=[("GAIN", 2.5, ""), ("MAGZP", 30.0, "")])
    img, hdr = read_image(p)
    assert img.shape == (4, 5) and img.dtype == np.float32
    meta = image_meta(hdr, {"gain": None, "magzp": 27.0}, {"saturate": 1e9})
    assert meta == {"gain": 2.5, "saturate": 1e9, "magzp": 27.0, "pixscale": None}
    fitsio.write(str(tmp_path / "d.fits"), np.ones((3, 3)), clobber=True)
    assert read_image(str(tmp_path / "d.fits"))[0].dtype == np.float64
    fitsio.write(str(tmp_path / "c.fits"), np.ones((2, 3, 3)), clobber=True)
    with pytest.raises(InputError, match="3-D image"):
        read_image(str(tmp_path / "c.fits"))


def test_atomic_output_leaves_nothing_on_failure(tmp_path):
    target = tmp_path / "out.fits"
    target.write_text("old")
    with pytest.raises(RuntimeError):
        with atomic_output(str(target)) as tmp:
            with open(tmp, "w") as fh:
                fh.write("half")
            raise RuntimeError("crash")
    assert target.read_text() == "old"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out.fits"]


@given(st.text(alphabet=st.characters(min_codepoint=32, max_codepoint=126), max_size=400))
def test_history_wrap_is_lossless(text):
    lines = wrap(text)
    assert all(len(line) <= 72 for line in lines)
    assert unwrap(lines) == [text]


def test_flags_unique_and_named():
    assert F.names(F.EDGE | F.NOCONVERGE) == ["EDGE", "NOCONVERGE"]
    assert F.mask("EDGE", "MASKED") == F.EDGE | F.MASKED
    assert "| 0 | 1 | `EDGE` |" in F.markdown_table()


def test_table_cache(tmp_path, monkeypatch):
    from ksb import cache

    monkeypatch.setenv("KSB_CACHE", str(tmp_path))
    calls = []

    def build():
        calls.append(1)
        return {"a": np.arange(3.0), "b": np.ones((2, 2))}

    first = cache.arrays("demo", [1, "x"], build)
    again = cache.arrays("demo", [1, "x"], build)
    assert len(calls) == 1 and np.array_equal(first["a"], again["a"])
    cache.arrays("demo", [1, "y"], build)           # another key: built
    assert len(calls) == 2
    for f in tmp_path.glob("demo-*.npz"):             # a corrupt entry is rebuilt
        f.write_bytes(b"junk")
    assert np.array_equal(cache.arrays("demo", [1, "x"], build)["b"], np.ones((2, 2)))
    assert len(calls) == 3
    monkeypatch.setenv("KSB_CACHE", "off")
    cache.arrays("demo", [1, "x"], build)
    assert len(calls) == 4


def test_carry_keeps_input_columns_and_ors_flags():
    out = schema.empty("shapes", 2, names=["id", "x", "y", "nu", "flags"])
    out["id"], out["flags"] = [7, 8], [1, 0]
    inp = np.zeros(2, dtype=[("id", "i8"), ("x", "f8"), ("nu", "f8"), ("flags", "i4"),
                             ("rf", "f4")])
    inp["id"], inp["nu"], inp["flags"], inp["rf"] = [1, 2], [5.0, 6.0], [256, 512], [1.5, 2.5]
    got = schema.carry(out, inp, replace=("id", "nu"))
    assert got.dtype.names == ("id", "x", "y", "nu", "flags", "rf")
    assert got["id"].tolist() == [1, 2] and got["nu"].tolist() == [5.0, 6.0]
    assert got["flags"].tolist() == [257, 512] and got["rf"].dtype == np.float32
    assert np.isnan(got["x"]).all()  # the input's x is re-measured, not carried


def test_write_table_states_conventions_once(tmp_path):
    p = str(tmp_path / "p.fits")
    write_table(p, schema.empty("peaks", 1), table_name="peaks")
    q = str(tmp_path / "q.fits")
    write_table(q, schema.empty("qpoly", 1), table_name="qpoly")
    with fitsio.FITS(p) as f, fitsio.FITS(q) as g:
        h, k = f[1].read_header(), g[1].read_header()
    assert h["PIXCONV"].strip() == "FITS" and h["FLAG00"].strip() == "EDGE"
    assert len([r for r in h.records() if r["name"] == "PIXCONV"]) == 1
    assert "PIXCONV" not in k and "FLAG00" not in k  # no positions, no flags


def test_flag_constants_match_the_table():
    assert F.CONSTANTS == tuple(f.name for f in F.FLAGS)
    for f in F.FLAGS:
        assert getattr(F, f.name) == f.bit == F.bit(f.name)
