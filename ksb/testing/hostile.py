"""A small valid chain and its hostile variants, for the tests of bad input (issue 12).

:func:`build` writes into a directory one small field through the whole
chain -- a 384^2 GalSim image with stars and galaxies, its PEAKS (truth
positions), SHAPES, PSF model and shear, a tiny ksb-stuff catalogue and a
SkyMaker list -- and next to them the hostile files: the same files with
one thing wrong (a text column where numbers belong, rg = 1e6, rows of a
PSF table reversed, NaN in it, a gzipped catalogue, a 1 x 1 image, ...).
Each is named for what is wrong with it.  :func:`run` runs a tool's
``main(argv)`` in-process and returns its status, stdout and stderr;
:func:`snapshot` records a directory (names, kinds, contents) so that a
test can assert that a refused run wrote nothing and changed no input.
"""

import contextlib
import dataclasses
import gzip
import hashlib
import importlib
import io
import os
import re
import shutil
import stat

import numpy as np

#: the tools by their short names (``ksb-<name>``)
TOOLS = ("stuff", "skymaker", "findpeaks", "measure", "psffit", "shear")

#: each tool's shortest valid command on the fixture's files, writing out.fits
#: (out.md for skytable) into the case directory
COMMANDS = {
    "stuff": ["-o", "out.fits", "--nx", "64", "--ny", "64"],
    "skymaker": ["cat.fits", "-o", "out.fits", "--nx", "64", "--ny", "64"],
    "findpeaks": ["image.fits", "-o", "out.fits"],
    "measure": ["image.fits", "peaks.fits", "-o", "out.fits"],
    "psffit": ["shapes.fits", "image.fits", "-o", "out.fits"],
    "shear": ["shapes.fits", "psf.fits", "-o", "out.fits"],
    "skytable": [".", "-o", "out.md"],
    "metacal": ["image.fits", "shapes.fits", "psf.fits", "-o", "out.fits"],
}


def run(tool, argv):
    """Run ``ksb-<tool>`` (or ``skytable``) in-process: (status, stdout, stderr)."""
    main = importlib.import_module(f"ksb.cli.{tool}").main
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        status = main(list(argv))
    return status, out.getvalue(), err.getvalue()


def snapshot(directory):
    """{relative path: what it is} for everything under ``directory``, hidden files
    included: a regular file by its SHA-1 (by size and mtime above 50 MB, for
    the sparse files of the size tests), a link by its target, others by kind."""
    out = {}
    for root, dirs, files in os.walk(directory):
        for name in dirs + files:
            full = os.path.join(root, name)
            rel = os.path.relpath(full, directory)
            st = os.lstat(full)
            if stat.S_ISLNK(st.st_mode):
                out[rel] = ("link", os.readlink(full))
            elif stat.S_ISDIR(st.st_mode):
                out[rel] = ("dir", stat.S_IMODE(st.st_mode))
            elif stat.S_ISREG(st.st_mode):
                if st.st_size > 50_000_000:
                    out[rel] = ("big", st.st_size, st.st_mtime_ns)
                else:
                    with open(full, "rb") as fh:
                        out[rel] = ("file", hashlib.sha1(fh.read()).hexdigest())
            else:
                out[rel] = ("special", stat.S_IFMT(st.st_mode))
    return out


def _field(d):
    """image.fits, peaks.fits, shapes.fits, psf.fits, shear.fits of one small field."""
    import fitsio

    from . import galsim_shear_fields as gf

    # 40 stars: enough for a pixel PSF model of order 1 (8 fitted stars per
    # term), so that its missing-term case has a term to take away
    spec = gf.FieldSpec(n=384, npairs=40, nstars=40, psf=gf.kolmogorov(g1=0.04, g2=-0.02),
                        g1=0.03, seed=31)
    image, header, truth = gf.render(spec)
    gf.write_field(os.path.join(d, "image.fits"), image, header)
    fitsio.write(os.path.join(d, "peaks.fits"), gf.peaks_from_truth(image, truth, spec.sky),
                 clobber=True)
    j = lambda n: os.path.join(d, n)
    for tool, argv in (
            ("measure", [j("image.fits"), j("peaks.fits"), "-o", j("shapes.fits")]),
            ("psffit", [j("shapes.fits"), j("image.fits"), "-o", j("psf.fits")]),
            ("shear", [j("shapes.fits"), j("psf.fits"), "-o", j("shear.fits")])):
        status, _, err = run(tool, argv + ["-q"])
        assert status == 0, err


def _catalogue(d):
    """cat.fits (a tiny ksb-stuff catalogue) and list.txt (a SkyMaker list)."""
    status, _, err = run("stuff", ["-o", os.path.join(d, "cat.fits"), "--nx", "96", "--ny", "96",
                                   "--mag-limits", "18,24", "--seed", "3", "-q"])
    assert status == 0, err
    with open(os.path.join(d, "list.txt"), "w") as fh:
        fh.write("# a SkyMaker list: a star and a galaxy\n100 20.0 20.0 20.0\n"
                 "200 48.0 48.0 21.0 0.5 0.3 0.8 10.0 0.5 0.7 30.0\n")


def _write_table(path, table, header=None):
    import fitsio
    with fitsio.FITS(path, "rw", clobber=True) as f:
        f.write(table, header=header)


def _copy_hdus(src, dst, change):
    """Copy the FITS file ``src`` to ``dst``, every HDU through ``change(extname,
    data, header) -> (data, header)``."""
    import fitsio
    with fitsio.FITS(src) as f:
        hdus = [(h.get_extname(), h.read(), h.read_header()) for h in f]
    with fitsio.FITS(dst, "rw", clobber=True) as out:
        for i, (ext, data, hdr) in enumerate(hdus):
            data = None if data is None else np.array(data)
            data, hdr = change(ext, data, hdr)
            if i == 0:
                out.write(data, header=hdr)
            else:
                out.write(data, header=hdr, extname=ext)


def _hostile(d):
    """The hostile variants, each named for what is wrong with it."""
    import fitsio

    j = lambda n: os.path.join(d, n)
    image = fitsio.read(j("image.fits"))
    peaks = fitsio.read(j("peaks.fits"))
    shapes = fitsio.read(j("shapes.fits"))
    cat = fitsio.read(j("cat.fits"))
    n = len(peaks)

    # images
    fitsio.write(j("one.fits"), np.ones((1, 1), np.float32), clobber=True)
    fitsio.write(j("two.fits"), np.ones((2, 40), np.float32), clobber=True)
    fitsio.write(j("cube.fits"), np.ones((3, 8, 8), np.float32), clobber=True)
    fitsio.write(j("const.fits"), np.full((64, 64), 100.0, np.float32), clobber=True)
    fitsio.write(j("allnan.fits"), np.full((64, 64), np.nan, np.float32), clobber=True)
    fitsio.write(j("huge_pixels.fits"), np.full((64, 64), 1e38, np.float32), clobber=True)
    hot = image.copy()
    hot[10, 10] = 1e12
    fitsio.write(j("hot_pixel.fits"), hot, clobber=True)
    fitsio.write(j("small.fits"), image[:64, :64].copy(), clobber=True)
    fitsio.write(j("zeros.fits"), np.zeros(image.shape, np.float32), clobber=True)
    fitsio.write(j("ones.fits"), np.ones(image.shape, np.float32), clobber=True)
    fitsio.write(j("flags.fits"), np.zeros(image.shape, np.int16), clobber=True)
    with open(j("image.fits"), "rb") as src, gzip.open(j("image.fits.gz"), "wb") as dst:
        shutil.copyfileobj(src, dst)
    _write_table(j("table_only.fits"), peaks)

    # PEAKS
    def peaks_with(name, **cols):
        dt = [(c, v.dtype, v.shape[1:]) if isinstance(v, np.ndarray) else (c, "f8")
              for c, v in cols.items()]
        t = np.zeros(n, dtype=dt)
        for c, v in cols.items():
            t[c] = v
        _write_table(j(name), t)

    text = np.array([b"abc"] * n)
    peaks_with("peaks_text_x.fits", x=text, y=peaks["y"], rg=peaks["rg"])
    peaks_with("peaks_vector_x.fits", x=np.stack([peaks["x"]] * 2, 1), y=peaks["y"],
               rg=peaks["rg"])
    peaks_with("peaks_text_rg.fits", x=peaks["x"], y=peaks["y"], rg=text)
    peaks_with("peaks_float_flags.fits", x=peaks["x"], y=peaks["y"], rg=peaks["rg"],
               flags=np.full(n, 0.5))
    peaks_with("peaks_no_rg.fits", x=peaks["x"], y=peaks["y"])
    peaks_with("peaks_text_id.fits", id=text, x=peaks["x"], y=peaks["y"], rg=peaks["rg"])
    peaks_with("peaks_text_nu.fits", x=peaks["x"], y=peaks["y"], rg=peaks["rg"], nu=text)
    peaks_with("peaks_fraction_id.fits", id=np.arange(n) + 0.5, x=peaks["x"], y=peaks["y"],
               rg=peaks["rg"])
    peaks_with("peaks_no_x.fits", y=peaks["y"], rg=peaks["rg"])
    big = peaks.copy()
    big["rg"][0] = 1e6
    big["rg"][1] = 1e300
    _write_table(j("peaks_rg_1e6.fits"), big)
    bad = peaks.copy()
    bad["x"][0], bad["y"][1], bad["rg"][2], bad["rg"][3] = np.nan, np.inf, -1.0, 0.0
    _write_table(j("peaks_nonfinite.fits"), bad)
    far = peaks.copy()
    far["x"][:] = 1e300
    _write_table(j("peaks_far.fits"), far)
    _write_table(j("peaks_empty.fits"), peaks[:0])

    # SHAPES
    m100 = shapes.copy()
    m100["mag"][:5] = -100.0
    _write_table(j("shapes_mag_minus100.fits"), m100)
    st = np.zeros(len(shapes), dtype=[(c, "S4") if c == "e1" else (c, shapes.dtype[c])
                                      for c in shapes.dtype.names])
    for c in shapes.dtype.names:
        st[c] = b"x" if c == "e1" else shapes[c]
    _write_table(j("shapes_text_e1.fits"), st)
    _write_table(j("shapes_empty.fits"), shapes[:0])
    for name, col, value in (("shapes_snr_inf.fits", "snr", np.inf),
                             ("shapes_e1_1e30.fits", "e1", 1e30),
                             ("shapes_flags_all.fits", "flags", -1)):
        t = shapes.copy()
        t[col][:] = value
        _write_table(j(name), t)
    nan = shapes.copy()
    for c in ("e1", "e2", "rg", "x"):
        nan[c][:] = np.nan
    _write_table(j("shapes_all_nan.fits"), nan)

    # PSF models that ksb-psffit does not write
    def model(name, change):
        _copy_hdus(j("psf.fits"), j(name), change)

    def on(extname, fn):
        def change(ext, data, hdr):
            return fn(data, hdr) if ext == extname else (data, hdr)
        return change

    def setcol(col, row, value):
        def fn(data, hdr):
            data[col][row] = value
            return data, hdr
        return fn

    def setkey(key, value):
        def fn(data, hdr):
            hdr[key] = value
            return data, hdr
        return fn

    def delkey(key):
        def fn(data, hdr):
            hdr.delete(key)
            return data, hdr
        return fn

    model("psf_pshpsm_reversed.fits", on("PSHPSM", lambda t, h: (t[::-1].copy(), h)))
    model("psf_pshpsm_nan.fits", on("PSHPSM", setcol("pshpsm", 2, np.nan)))
    model("psf_pshpsm_inf.fits", on("PSHPSM", setcol("pshpsm", 0, np.inf)))
    model("psf_pshpsm_rg_nan.fits", on("PSHPSM", setcol("rg", 4, np.nan)))
    model("psf_pshpsm_rg_neg.fits", on("PSHPSM", setcol("rg", 0, -1.0)))
    model("psf_pshpsm_nstar_neg.fits", on("PSHPSM", setcol("nstar", 3, -2)))
    model("psf_pshpsm_sig_nan.fits", on("PSHPSM", setcol("pshpsm_sig", 1, np.nan)))
    model("psf_pshpsm_no_stars.fits", on("PSHPSM", lambda t, h: (
        _set(_set(t, "nstar", 0), "pshpsm", np.nan), h)))
    model("psf_pshpsm_no_sig.fits", on("PSHPSM", lambda t, h: (_drop(t, "pshpsm_sig"), h)))
    model("psf_pshpsm_dup_rg.fits", on("PSHPSM", setcol("rg", 1, 1.0)))
    model("psf_qpoly_nan.fits", on("QPOLY", setcol("q1", 0, np.nan)))
    model("psf_qpoly_missing_term.fits", on("QPOLY", lambda t, h: (t[:-1].copy(), h)))
    model("psf_qpoly_dup_term.fits", on("QPOLY", lambda t, h: (
        np.concatenate([t[:-1], t[:1]]), h)))
    model("psf_qpoly_order_mismatch.fits", on("QPOLY", setkey("ORDER", 3)))
    model("psf_qpoly_xscale_zero.fits", on("QPOLY", setkey("XSCALE", 0.0)))
    model("psf_qpoly_no_xoff.fits", on("QPOLY", delkey("XOFF")))
    model("psf_qpoly_text_xoff.fits", on("QPOLY", setkey("XOFF", "centre")))
    model("psf_qpolyrg_nan.fits", on("QPOLYRG", setcol("q1", 0, np.nan)))
    model("psf_qpolyrg_dup.fits", on("QPOLYRG", lambda t, h: (
        np.concatenate([t[:-1], t[:1]]), h)))
    model("psf_stars_ksbtool.fits", on("STARS", setkey("KSBTOOL", "ksb-measure")))
    model("psf_stars_no_ksbtool.fits", on("STARS", delkey("KSBTOOL")))
    model("psf_stars_no_rhmax.fits", on("STARS", delkey("RHMAX")))
    model("psf_stars_imnaxis_zero.fits", on("STARS", setkey("IMNAXIS1", 0)))
    model("psf_stars_order_7.fits", on("STARS", setkey("ORDER", 7)))
    model("psf_stars_order_text.fits", on("STARS", setkey("ORDER", "two")))
    def image_nan(data, hdr):
        data["image"][0, 3, 3] = np.nan
        return data, hdr
    model("psf_psfpix_nan.fits", on("PSFPIX", image_nan))
    model("psf_psfpix_missing_term.fits", on("PSFPIX", lambda t, h: (t[:-1].copy(), h)))
    model("psf_psfpix_side.fits", on("PSFPIX", setkey("PIXSIDE", 3)))
    model("psf_psfpix_no_xoff.fits", on("PSFPIX", delkey("XOFF")))
    model("psf_no_pshpsm.fits", lambda ext, data, hdr: (
        (data[:0], hdr) if ext == "PSHPSM" else (data, hdr)))

    # catalogues
    def cat_with(name, col, row, value):
        c = cat.copy()
        c[col][row] = value
        _write_table(j(name), c)

    cat_with("cat_mag_minus100.fits", "mag", 0, -100.0)
    cat_with("cat_x_nan.fits", "x", 0, np.nan)
    cat_with("cat_x_1e300.fits", "x", 0, 1e300)
    disk = int(np.argmax(cat["bt"] < 1))   # a galaxy with a disk
    c = cat.copy()
    c["bt"][0], c["bulge_re"][0], c["bulge_q"][0] = 0.5, 1e30, 0.8  # ... and with a bulge
    _write_table(j("cat_bulge_re_1e30.fits"), c)
    cat_with("cat_disk_h_huge.fits", "disk_h", disk, 1e4)
    cat_with("cat_disk_q_zero.fits", "disk_q", disk, 0.0)
    cat_with("cat_bt_2.fits", "bt", 0, 2.0)
    ct = np.zeros(len(cat), dtype=[(c, "S4") if c == "bt" else (c, cat.dtype[c])
                                   for c in cat.dtype.names])
    for c in cat.dtype.names:
        ct[c] = b"half" if c == "bt" else cat[c]
    _write_table(j("cat_text_bt.fits"), ct)
    _write_table(j("cat_empty.fits"), cat[:0])
    with open(j("cat.fits"), "rb") as src, gzip.open(j("cat.fits.gz"), "wb") as dst:
        shutil.copyfileobj(src, dst)
    with open(j("list.txt"), "rb") as src, gzip.open(j("list.txt.gz"), "wb") as dst:
        shutil.copyfileobj(src, dst)
    with open(j("empty"), "w"):
        pass
    with open(j("comments.txt"), "w") as fh:
        fh.write("# nothing but a comment\n\n")
    with open(j("latin1.txt"), "wb") as fh:
        fh.write(b"100 10 10 20 \xe9\n")
    with open(j("garbage.gz"), "wb") as fh:
        fh.write(b"\x1f\x8b" + b"not really gzip" * 10)

    # config files
    with open(j("binary.yaml"), "wb") as fh:
        fh.write(b"\xff\xfe\x00\x01 not text")
    for name, text in (("good.yaml", "findpeaks:\n  nu_min: 5\n"),
                       ("nan.yaml", "nu_min: .nan\n"), ("inf.yaml", "nu_min: .inf\n"),
                       ("huge.yaml", "nu_min: 1e300\n"),
                       ("list_nan.yaml", "psffit:\n  scales: [1, .nan, 3]\n"),
                       ("section_nan.yaml", "measure:\n  box_factor: .nan\n"),
                       ("nested_inf.yaml", "skymaker:\n  psf: {seeing: .inf}\n"),
                       ("string_number.yaml", "nu_min: four\n"),
                       ("bool_number.yaml", "nu_min: true\n"),
                       ("not_mapping.yaml", "- a\n- list\n"),
                       ("bad_yaml.yaml", "nu_min: [1,\n"),
                       ("unknown.yaml", "no_such_option: 1\n")):
        with open(j(name), "w") as fh:
            fh.write(text)


def _set(t, col, value):
    t = t.copy()
    t[col] = value
    return t


def _drop(t, col):
    names = [c for c in t.dtype.names if c != col]
    out = np.zeros(len(t), dtype=[(c, t.dtype[c]) for c in names])
    for c in names:
        out[c] = t[c]
    return out


def build(directory):
    """Write the valid chain and its hostile variants into ``directory``; returns it."""
    os.makedirs(directory, exist_ok=True)
    _field(directory)
    _catalogue(directory)
    _hostile(directory)
    os.makedirs(os.path.join(directory, "adir"), exist_ok=True)
    return directory


# -- the cases ---------------------------------------------------------------------------

@dataclasses.dataclass
class Case:
    """One hostile input: what it checks, the command, what must come out.

    ``argv`` names files relative to the case's directory (the test runs
    there).  ``source`` is what the one-line error must name (the file or
    option at fault; None: any), ``problem`` a regular expression its
    problem must match; ``status`` 0 marks a case that must succeed (then
    ``check(directory, out, err)`` looks at the result).  ``setup(directory)``
    makes what the case needs beyond the fixture files (a link, a device).
    """

    id: str
    what: str
    tool: str
    argv: tuple
    source: object = None
    problem: str = ""
    setup: object = None
    check: object = None
    status: int = 2

    def __post_init__(self):
        self.argv = tuple(self.argv)


def _diff(before, after):
    keys = sorted(set(before) | set(after))
    return [f"{k}: {before.get(k)} -> {after.get(k)}" for k in keys
            if before.get(k) != after.get(k)]


def play(case, directory):
    """Run ``case`` in ``directory`` (the current directory) and assert the contract:
    a refusal is exit 2, one line ``TOOL: error: SOURCE: problem`` on stderr,
    nothing on stdout, and the directory exactly as it was (no output, no
    temporary file, every input untouched); a success is exit 0."""
    if case.setup is not None:
        case.setup(directory)
    before = snapshot(directory)
    status, out, err = run(case.tool, case.argv)
    after = snapshot(directory)
    name = case.tool if case.tool == "skytable" else f"ksb-{case.tool}"
    where = f"[{case.id}] {case.what}"
    if case.status != 0:
        assert status == case.status, f"{where}: exit {status}, not {case.status}: {err}"
        lines = err.splitlines()
        assert len(lines) == 1, f"{where}: stderr is not one line: {err!r}"
        head = f"{name}: error: "
        assert lines[0].startswith(head), f"{where}: {lines[0]!r}"
        if case.source is not None:
            assert lines[0].startswith(f"{head}{case.source}: "), \
                f"{where}: blames the wrong thing: {lines[0]!r} (want {case.source!r})"
        assert re.search(case.problem, lines[0]), \
            f"{where}: {lines[0]!r} does not say {case.problem!r}"
        assert out == "", f"{where}: stdout not empty: {out!r}"
        changed = _diff(before, after)
        assert not changed, f"{where}: a refused run changed files: {changed}"
    else:
        assert status == 0, f"{where}: exit {status}: {err}"
        if case.check is not None:
            case.check(directory, out, err)
        left = [k for k in after if os.path.basename(k).endswith(".tmp") and k not in before]
        assert not left, f"{where}: temporary files left: {left}"
    return status, out, err
