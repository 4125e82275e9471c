"""The shared core: config, FITS I/O, provenance, flags, schema."""

import fitsio
import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from ksb import flags as F
from ksb import schema
from ksb.config import Option, load, resolve
from ksb.errors import ConfigError, InputError
from ksb.fits import atomic_output, image_meta, read_image, read_table, write_image, write_table
from ksb.provenance import unwrap, wrap

OPTS = (
    Option("alpha", float, 1.0, "pix", "a float", vmin=0.0),
    Option("n", int, 3, "", "an int"),
    Option("mode", str, "a", "", "a choice", choices=("a", "b")),
    Option("switch", bool, False, "", "a switch"),
    Option("scales", list, [1.0, 2.0], "pix", "a list"),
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
        "scales": [1.0, 2.5], "switch": True}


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
    assert names == schema.TABLES["peaks"]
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
