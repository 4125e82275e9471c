"""The calibrated estimate (ksb.calibration) and the ksb-metacal / ksb-shear
--calibration metacal command lines."""

import json
import os

import fitsio
import numpy as np
import pytest

from ksb import calibration as cal
from ksb import schema
from ksb.cli import metacal as metacal_cli
from ksb.cli import shear as shear_cli
from ksb.metacal import shear_steps
from ksb.selection import SelectionConfig
from ksb.testing import chain
from ksb.testing import galsim_shear_fields as gf


def test_smoothstep_and_ramp():
    z = np.linspace(-1, 2, 301)
    s = cal.smoothstep(z)
    assert s[0] == 0 and s[-1] == 1 and np.all(np.diff(s) >= 0)
    assert cal.smoothstep(0.5) == pytest.approx(0.5)
    np.testing.assert_array_equal(cal.ramp([0.5, 1.5, np.nan], 1.0, 1.0), [0.0, 1.0, 0.0])


def _catalogues(g, n=4000, seed=0, dg=0.01, select_on=None):
    """Five synthetic catalogues of one galaxy population: chi = e0 + R (g + g_s), R = 0.5.

    With ``select_on`` the S/N of each object responds to the shear along it
    (a selection that responds: R_S != 0).
    """
    rng = np.random.default_rng(seed)
    half = rng.normal(0.0, 0.25, (n // 2, 2))
    e0 = np.concatenate([half, -half])           # ring pairs: no shape noise
    snr0 = np.tile(rng.uniform(5.0, 60.0, n // 2), 2)
    tables = {}
    for name, (s1, s2) in shear_steps(dg).items():
        t = schema.empty("shapes", n)
        t["id"] = np.arange(1, n + 1)
        t["x"] = rng.uniform(50, 1950, n) if name == "noshear" else tables["noshear"]["x"]
        t["y"] = rng.uniform(50, 1950, n) if name == "noshear" else tables["noshear"]["y"]
        gs = np.array([g[0] + s1, g[1] + s2])
        e = e0 + 0.5 * gs
        t["e1"], t["e2"] = e[:, 0], e[:, 1]
        snr = snr0 * (1.0 + (5.0 * e0[:, 0] * gs[0] if select_on else 0.0))
        t["snr"] = snr
        t["rg"], t["rh"], t["mag"], t["flux"], t["b2"], t["dpos"] = 3.0, 3.0, 24.0, 100.0, 1.0, 0.0
        for c in ("psm11", "psm12", "psm21", "psm22", "psh11", "psh12", "psh21", "psh22"):
            t[c] = 0.1
        t["flags"] = 0
        tables[name] = t
    return tables


def test_composition_jacobian_matches_the_shear_matrices():
    """J = d g_tot / d dg of S(dg) S(g), g_tot from the symmetric part of the product."""
    from scipy.linalg import sqrtm

    from ksb.metacal import shear_matrix

    def gtot(m):
        p = np.real(sqrtm(m @ m.T))
        return np.array([p[0, 0] - p[1, 1], 2.0 * p[0, 1]]) / (p[0, 0] + p[1, 1])

    g, h = np.array([0.25, -0.2]), 1e-6
    num = np.column_stack([(gtot(shear_matrix(*(e * h)) @ shear_matrix(*g))
                            - gtot(shear_matrix(*(-e * h)) @ shear_matrix(*g))) / (2 * h)
                           for e in np.eye(2)])
    assert np.allclose(cal.composition_jacobian(g), num, atol=1e-8)


@pytest.mark.parametrize("g", [(0.02, 0.02), (0.25, 0.2), (-0.3, 0.1)])
def test_isotropic_shear_exact_at_large_shear(g):
    """<chi> = f(|g|^2) g, R = D J: the isotropic form recovers g, the linear one is high."""
    g = np.array(g)
    x = g @ g
    f, fp = 1.1 / (1.0 + 0.8 * x), -0.88 / (1.0 + 0.8 * x) ** 2     # some f and its f'
    chi = f * g
    d = f * np.eye(2) + 2.0 * fp * np.outer(g, g)
    r = d @ cal.composition_jacobian(g)
    assert np.allclose(cal.isotropic_shear(r, chi, iters=8), g, rtol=1e-6, atol=1e-9)
    lin = np.linalg.solve(r, chi)
    assert abs(np.hypot(*lin) / np.hypot(*g) - 1) > 0.5 * x
    # batched (the bootstrap's shape)
    gb = cal.isotropic_shear(np.stack([r, r]), np.stack([chi, chi]), iters=8)
    assert np.allclose(gb, g[None], rtol=1e-6, atol=1e-9)


def test_isotropic_shear_is_nan_outside_the_unit_disc():
    """A response too small for the mean ellipticity (a noisy R from few galaxies) has
    no shear with |g| < 1: NaN, where the iteration used to run off to |g| ~ 50 (a
    cell of the paper's grid at -28605 %); the well-posed rows of a batch are kept."""
    chi = np.array([0.1, 0.12])
    r_ok = 0.8 * np.eye(2)
    r_small = np.array([[0.09, 0.01], [-0.02, 0.08]])       # R^-1 chi has |g| > 1
    assert np.hypot(*np.linalg.solve(r_small, chi)) > 1
    g = cal.isotropic_shear(np.stack([r_ok, r_small]), np.stack([chi, chi]))
    assert np.isfinite(g[0]).all() and np.hypot(*g[0]) < 1
    assert np.isnan(g[1]).all()
    # an iterate that leaves the disc after a start inside it: NaN too, never a
    # number from a Jacobian 1 - |g|^2 of the wrong sign
    r_edge = 0.2 * np.eye(2)
    start = np.linalg.solve(r_edge, chi)
    assert np.hypot(*start) < 1
    g = cal.isotropic_shear(r_edge, chi, iters=8)
    assert np.isnan(g).all() or np.hypot(*g) < 1


@pytest.mark.parametrize("select_on", [False, True])
def test_metacal_shear_recovers_g_with_its_selection_response(select_on):
    g = (0.03, -0.02)
    tabs = _catalogues(g, select_on=select_on)
    sel = SelectionConfig(max_dpos=0.0, neighbour=0.0, border=0.0)
    cfg = cal.CalibrationConfig(mcal_snr_min=15.0)
    cs = cal.metacal_shear(tabs, (2000, 2000), 0.01, sel, cfg, rh_min=2.0, nboot=50,
                           rng=np.random.default_rng(1))
    # the galaxies' own response is 0.5; a cut on an S/N that grows with
    # e0_1 g_1 selects e0_1 > 0 more when g_1 > 0: R_11 > R_gamma,11
    np.testing.assert_allclose(cs.r_gamma, 0.5 * np.eye(2), atol=1e-10)
    if select_on:
        assert cs.r[0, 0] - cs.r_gamma[0, 0] > 0.01
    np.testing.assert_allclose(cs.g, g, atol=1e-3 if not select_on else 4e-3)
    assert np.all(np.isfinite(cs.g_err)) and np.all(cs.g_err > 0)
    table = cal.shear_table(tabs, cs, 0.01)
    assert len(table) == cs.ngal["noshear"]
    np.testing.assert_allclose(table["r11"], 0.5)


def test_a_noise_peak_is_not_a_neighbour():
    """A noise peak (its measurement found no flux, no positive eigenvalues,
    or S/N below the detection threshold) is re-found anywhere on each
    sheared image: counted as a neighbour, one took a galaxy's weight from
    6.4 in SHEAR_1P to 0 in SHEAR_1M.  A measured neighbour still cuts."""
    t = _catalogues((0.0, 0.0), n=8)["noshear"]
    t["x"] = [100.0, 104.0, 500.0, 504.0, 900.0, 904.0, 1300.0, 1304.0]
    t["y"] = 100.0
    t["flags"][1] = cal.NEGEIG          # junk beside galaxy 0
    t["snr"][5] = 2.0                   # a peak below the detection threshold beside 4
    t["snr"][7] = cal.NEIGHBOUR_SNR_MIN  # a faint neighbour at the threshold beside 6
    sel = SelectionConfig(max_dpos=0.0, border=0.0, neighbour=3.0)
    cfg = cal.CalibrationConfig(mcal_snr_min=0.0)
    w, counts = cal.galaxy_weights(t, (2000, 2000), sel, cfg, rh_min=2.0, mag_min=None)
    # 2 and 3 cut each other (4 px < 3 rg); 0 and 4 keep their weight; 6 is cut
    assert w[0] == 1.0 and w[4] == 1.0
    assert w[2] == 0.0 and w[3] == 0.0 and w[6] == 0.0
    # 2, 3, 5, 6 and 7 (the faint 5 and 7 have a neighbour that counts)
    assert counts["neighbour"] == 5


@pytest.fixture(scope="module")
def chain_field(tmp_path_factory):
    d = tmp_path_factory.mktemp("mcal")
    spec = gf.FieldSpec(n=640, npairs=90, nstars=60, g1=0.03, g2=-0.02, seed=3, cell=26)
    s = chain.run_chain(str(d), spec)
    return s["paths"], d


def test_metacal_cli_writes_five_catalogues(chain_field):
    paths, d = chain_field
    out = str(d / "mcal.fits")
    status, stdout = chain.run_tool(metacal_cli.main, [paths["image"], paths["shapes"],
                                                       paths["psf"], "-o", out, "-q"])
    assert status == 0 and stdout == ""
    with fitsio.FITS(out) as f:
        names = [h.get_extname() for h in f][1:]
        head = f["NOSHEAR"].read_header()
        rows = [f[n].get_nrows() for n in names]
    assert names == ["NOSHEAR", "SHEAR_1P", "SHEAR_1M", "SHEAR_2P", "SHEAR_2M"]
    assert len(set(rows)) == 1   # --mode stamp: one row per SHAPES object, all five
    for key in ("MCALDG", "MCALSIG", "RHTARGET", "RHCUT", "IMNAXIS1", "G1STEP", "FIXNOISE"):
        assert key in head
    assert head["MCALMODE"] == "stamp" and 1.0 < head["MCALSIG"] < 3.0

    shear_out = str(d / "shear_mcal.fits")
    status, stdout = chain.run_tool(shear_cli.main, [out, paths["psf"], "-o", shear_out, "-q",
                                                     "--calibration", "metacal"])
    assert status == 0
    summary = json.loads(stdout)
    for key in ("g1", "g2", "g1err", "g2err", "r11", "r22", "rg11", "ngal", "cuts"):
        assert key in summary
    assert summary["calibration"] == "metacal" and summary["ngal"] > 40
    # loose: a small field; the harness (make bias) measures m and c
    assert abs(summary["g1"] - 0.03) < 4 * summary["g1err"] + 0.01
    assert abs(summary["g2"] + 0.02) < 4 * summary["g2err"] + 0.01
    t = fitsio.read(shear_out)
    assert len(t) == summary["ngal"] and {"r11", "weight", "g1"} <= set(t.dtype.names)


def test_the_stars_are_subtracted_before_the_galaxies_are_sheared(chain_field):
    """--subtract-stars (default): the galaxies are measured on the image without
    PSFMODEL's stars; the stars themselves, and so RHTARGET, as without it."""
    paths, d = chain_field
    outs = {}
    for flag in ("--subtract-stars", "--no-subtract-stars"):
        outs[flag] = str(d / f"mcal{flag}.fits")
        st, _ = chain.run_tool(metacal_cli.main, [paths["image"], paths["shapes"], paths["psf"],
                                                  "-o", outs[flag], "-q", flag])
        assert st == 0
    a, ha = fitsio.read(outs["--subtract-stars"], ext="NOSHEAR", header=True)
    b, hb = fitsio.read(outs["--no-subtract-stars"], ext="NOSHEAR", header=True)
    np.testing.assert_array_equal(a["id"], b["id"])
    stars = np.isin(a["id"], fitsio.read(paths["psf"], ext="PIXSTARS")["id"])
    assert stars.sum() >= 20
    for col in ("e1", "e2", "rh", "flux"):   # (to rounding: batched in other groups)
        np.testing.assert_allclose(a[col][stars], b[col][stars], rtol=1e-12, atol=1e-15)
    assert ha["RHTARGET"] == pytest.approx(hb["RHTARGET"], rel=1e-12)
    gal = ~stars & (a["flags"] == 0) & (b["flags"] == 0)
    assert np.any(a["e1"][gal] != b["e1"][gal])
    # the change is the stars' light: small for most galaxies
    assert np.median(np.abs(a["flux"][gal] / b["flux"][gal] - 1)) < 0.01


def test_positions_fixed_puts_the_sheared_catalogues_on_the_unsheared_frame(chain_field):
    """--positions sheared: the catalogues' x, y move with the field sheared about its
    centre, by dg r (~3 px at the corners of 640^2); --positions fixed maps them back:
    each object where it lies on the unsheared image (to its own O(dg) offset), the
    other columns unchanged."""
    paths, d = chain_field
    out = {}
    for pos in ("sheared", "fixed"):
        out[pos] = str(d / f"mcal_{pos}.fits")
        status, _ = chain.run_tool(metacal_cli.main, [paths["image"], paths["shapes"],
                                                      paths["psf"], "-o", out[pos], "-q",
                                                      "--positions", pos, "--seed", "2"])
        assert status == 0
    for ext in ("SHEAR_1P", "SHEAR_2M"):
        a, b = fitsio.read(out["sheared"], ext=ext), fitsio.read(out["fixed"], ext=ext)
        ref = fitsio.read(out["fixed"], ext="NOSHEAR")
        ok = (a["flags"] == 0) & (ref["flags"] == 0)
        moved = np.hypot(a["x"] - ref["x"], a["y"] - ref["y"])[ok]
        kept = np.hypot(b["x"] - ref["x"], b["y"] - ref["y"])[ok]
        assert moved.max() > 2.0 and np.median(kept) < 0.05
        np.testing.assert_array_equal(a["e1"], b["e1"])
        np.testing.assert_array_equal(a["flags"], b["flags"])
        assert fitsio.read_header(out["fixed"], ext=ext)["MCALPOS"] == "fixed"


def test_metacal_cli_errors(chain_field, tmp_path, capsys):
    paths, _ = chain_field
    # a PSF model without the pixel model
    stripped = str(tmp_path / "psf_nopix.fits")
    with fitsio.FITS(paths["psf"]) as f, fitsio.FITS(stripped, "rw", clobber=True) as g:
        g.write(None, header=f[0].read_header())
        for h in f[1:]:
            if h.get_extname() not in ("PSFPIX", "PIXSTARS"):
                g.write(h.read(), extname=h.get_extname(), header=h.read_header())
    out = str(tmp_path / "m.fits")
    status, _ = chain.run_tool(metacal_cli.main, [paths["image"], paths["shapes"], stripped,
                                                  "-o", out, "-q"])
    err = capsys.readouterr().err
    assert status == 2 and "PSFPIX" in err and not os.path.exists(out)
    # ksb-shear --calibration metacal on a plain SHAPES table
    status, _ = chain.run_tool(shear_cli.main, [paths["shapes"], paths["psf"], "-o", out, "-q",
                                                "--calibration", "metacal"])
    err = capsys.readouterr().err
    assert status == 2 and "ksb-metacal" in err and len(err.strip().splitlines()) == 1
    status, _ = chain.run_tool(metacal_cli.main, [paths["image"], paths["shapes"], paths["psf"],
                                                  "-o", out, "-q", "--dg", "0"])
    assert status == 2


@pytest.mark.slow
def test_metadetect_recovers_the_shear_of_a_noise_free_pair(tmp_path):
    """ksb-metacal --mode image (metadetect) through the whole chain: a +-g
    pair of noise-free isolated fields, the same galaxies, each field
    detected again on its five sheared images; m from the pair (measured
    +0.0020, +0.0009 here; +0.002, +0.005 with two pairs of 1024^2)."""
    g = (0.02, -0.02)
    est = {}
    for sign in (+1, -1):
        d = tmp_path / ("p" if sign > 0 else "m")
        d.mkdir()
        spec = gf.FieldSpec(n=768, npairs=110, nstars=60, g1=sign * g[0], g2=sign * g[1],
                            noise=0.05, seed=5, cell=40)
        p = chain.run_chain(str(d), spec)["paths"]
        mcal = str(d / "mdet.fits")
        status, _ = chain.run_tool(metacal_cli.main, [p["image"], p["shapes"], p["psf"], "-o",
                                                      mcal, "-q", "--seed", "1",
                                                      "--mode", "image"])
        assert status == 0
        status, out = chain.run_tool(shear_cli.main, [mcal, p["psf"], "-o",
                                                      str(d / "shear.fits"), "-q",
                                                      "--calibration", "metacal"])
        assert status == 0
        s = json.loads(out)
        assert s["ngal"] > 150
        est[sign] = np.array([s["g1"], s["g2"]])
    m = (est[+1] - est[-1]) / (2.0 * np.array(g)) - 1.0
    c = 0.5 * (est[+1] + est[-1])
    print(f"metadetect noise-free m = {m}, c = {c}")
    assert np.all(np.abs(m) < 0.01), m
    assert np.all(np.abs(c) < 1e-3), c            # measured 2e-4, 1e-4
