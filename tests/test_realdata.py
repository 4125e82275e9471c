"""Real survey data in, standard catalogues out (issue 13).

A 2-CCD multi-extension camera file with a TAN WCS per CCD (CCD2 rotated by
30 degrees) and weight maps, built from ksb-skymaker output, through the
chain on ``file.fits[2]``: RA/Dec of the stars against the truth, the
sky-frame shear against the input turned by the WCS, provenance from the
catalogue to the shear; SExtractor FITS_1.0 and FITS_LDAC catalogues as
ksb-measure's input; every product read by astropy without a warning and
passed by fitsverify.
"""

import json
import os
import shutil
import subprocess
import warnings

import fitsio
import numpy as np
import pytest
from astropy.io import fits
from astropy.table import Table

from ksb import provenance
from ksb.cli import findpeaks as findpeaks_cli
from ksb.cli import measure as measure_cli
from ksb.cli import psffit as psffit_cli
from ksb.cli import shear as shear_cli
from ksb.cli import skymaker as skymaker_cli
from ksb.cli import stuff as stuff_cli
from ksb.testing.chain import run_tool

N = 640
G = (0.06, 0.03)          # the catalogues' reduced shear, pixel frame
POINTING = {1: (150.0, 2.0, 0.0), 2: (150.0 + N * 0.206 / 3600 / np.cos(np.radians(2.0)),
                                      2.0, 30.0)}   # (ra, dec, rotation): CCD2 east of CCD1
STARS = "120000"          # stars per deg^2: enough for a PSF fit on 640^2 pixels
BAD_COLUMNS = slice(300, 304)  # a dead column pair in CCD2: weight 0, junk values


def _ok(status, what):
    assert status == 0, f"{what} failed"


@pytest.fixture(scope="module")
def camera(tmp_path_factory):
    """ksb-skymaker CCDs -> mef.fits (HDU 1 CCD1, HDU 2 CCD2) and weight.fits."""
    d = tmp_path_factory.mktemp("camera")
    ccds = {}
    for k, (ra, dec, rot) in POINTING.items():
        cat, img, truth = (str(d / f"{name}{k}.fits") for name in ("cat", "image", "truth"))
        _ok(run_tool(stuff_cli.main, ["-c", "stuff", "-o", cat, "-q", "--seed", str(k),
                                      "--nx", str(N), "--ny", str(N), "--g1", str(G[0]),
                                      "--g2", str(G[1])])[0], "ksb-stuff")
        _ok(run_tool(skymaker_cli.main, [
            cat, "-o", img, "-q", "-c", "psf1", "--nx", str(N), "--ny", str(N),
            "--seed", str(10 + k), "--truth", truth, "--stars-density", STARS,
            "--wcs-ra", str(float(ra)), "--wcs-dec", str(dec), "--wcs-rotation", str(rot)])[0],
            "ksb-skymaker")
        ccds[k] = (fits.getdata(img), fits.getheader(img), fitsio.read(truth))
    mef, wht = str(d / "mef.fits"), str(d / "weight.fits")
    primary = fits.PrimaryHDU()
    primary.header["MAGZP"] = ccds[1][1]["MAGZP"]   # shared keys in the primary (INHERIT)
    primary.header["TELESCOP"] = "ksb-skymaker"
    hdus, whdus = [primary], [fits.PrimaryHDU()]
    for k, (data, head, _) in ccds.items():
        head = head.copy()
        for key in ("SIMPLE", "EXTEND", "MAGZP", "CHECKSUM", "DATASUM"):
            head.remove(key, ignore_missing=True)
        head["INHERIT"] = True
        weight = np.full(data.shape, 1.0 / head["SIGSKY"] ** 2, dtype=np.float32)
        if k == 2:
            # hot junk (below SATURATE) that only the weight map knows is bad
            rng = np.random.default_rng(5)
            data = data.copy()
            data[:, BAD_COLUMNS] += rng.uniform(0, 2e4, data[:, BAD_COLUMNS].shape)
            weight[:, BAD_COLUMNS] = 0.0
        hdus.append(fits.ImageHDU(data, head, name=f"CCD{k}"))
        whdus.append(fits.ImageHDU(weight, name=f"CCD{k}"))
    fits.HDUList(hdus).writeto(mef)
    fits.HDUList(whdus).writeto(wht)
    return {"dir": d, "mef": mef, "weight": wht, "ccds": ccds}


@pytest.fixture(scope="module")
def chain2(camera):
    """The chain on mef.fits[2] with its weight map: peaks, shapes, psf, shear."""
    d = camera["dir"]
    out = {k: str(d / f"{k}2.fits") for k in ("peaks", "shapes", "psf", "shear")}
    image, weight = camera["mef"] + "[2]", camera["weight"] + "[2]"
    _ok(run_tool(findpeaks_cli.main, [image, "-o", out["peaks"], "-q", "-c", "chain",
                                      "--weight", weight])[0], "ksb-findpeaks")
    _ok(run_tool(measure_cli.main, [image, out["peaks"], "-o", out["shapes"], "-q", "-c",
                                    "chain", "--weight", weight])[0], "ksb-measure")
    _ok(run_tool(psffit_cli.main, [out["shapes"], image, "-o", out["psf"], "-q", "-c",
                                   "chain"])[0], "ksb-psffit")
    status, stdout = run_tool(shear_cli.main, [out["shapes"], out["psf"], "-o", out["shear"],
                                               "-q", "-c", "chain", "--seed", "1"])
    _ok(status, "ksb-shear")
    out["summary"] = json.loads(stdout)
    return out


def _gnomonic_inverse(x, y, head):
    """RA, Dec (deg) of 1-based pixels through a TAN WCS: the test's own formulae
    (Calabretta & Greisen 2002, sect. 5.1.3), not astropy's."""
    cd = np.array([[head["CD1_1"], head["CD1_2"]], [head["CD2_1"], head["CD2_2"]]])
    xi, eta = np.radians(cd @ np.vstack([x - head["CRPIX1"], y - head["CRPIX2"]]))
    a0, d0 = np.radians(head["CRVAL1"]), np.radians(head["CRVAL2"])
    den = np.cos(d0) - eta * np.sin(d0)
    ra = a0 + np.arctan2(xi, den)
    dec = np.arctan2(np.sin(d0) + eta * np.cos(d0), np.hypot(xi, den))
    return np.degrees(ra) % 360, np.degrees(dec)


def _separation_arcsec(ra1, dec1, ra2, dec2):
    """Angular distance (haversine: precise at milli-arcsec separations)."""
    r1, d1, r2, d2 = (np.radians(v) for v in (ra1, dec1, ra2, dec2))
    h = np.sin((d2 - d1) / 2) ** 2 + np.cos(d1) * np.cos(d2) * np.sin((r2 - r1) / 2) ** 2
    return np.degrees(2 * np.arcsin(np.sqrt(h))) * 3600


def _bright_stars(shapes, truth, snr_min=80, isolation=10.0):
    """Measured clean bright isolated stars and their true positions.

    A star is isolated when no other object of the truth table brighter than
    5 mag below it lies within ``isolation`` pixels (a blend moves the
    centroid, not the WCS).
    """
    from scipy.spatial import cKDTree

    tree = cKDTree(np.c_[truth["x"], truth["y"]])
    pairs = tree.query_pairs(isolation, output_type="ndarray")
    crowded = np.zeros(len(truth), bool)
    for a, b in (pairs.T, pairs[:, ::-1].T):
        crowded[a[truth["mag"][b] < truth["mag"][a] + 5]] = True
    ok = np.flatnonzero(truth["is_star"] & ~crowded)
    dist, idx = cKDTree(np.c_[truth["x"][ok], truth["y"][ok]]).query(
        np.c_[shapes["x"], shapes["y"]])
    sel = (dist < 1.0) & (shapes["flags"] == 0) & (shapes["snr"] > snr_min)
    return shapes[sel], truth[ok[idx[sel]]]


def test_chain_on_the_second_extension_gives_ra_dec_of_the_stars(camera, chain2):
    shapes, hdr = fitsio.read(chain2["shapes"], ext="SHAPES", header=True)
    _, head, truth = camera["ccds"][2]
    assert {"ra", "dec"} <= set(shapes.dtype.names)
    assert hdr["CTYPE1"] == "RA---TAN" and hdr["CD1_1"] == head["CD1_1"]  # WCS carried
    measured, true = _bright_stars(shapes, truth)
    assert len(measured) >= 8
    ra, dec = _gnomonic_inverse(true["x"], true["y"], head)
    sep = _separation_arcsec(measured["ra"], measured["dec"], ra, dec)
    print(f"CCD2 (rotated 30 deg): {len(sep)} stars, RA/Dec offsets max {sep.max():.4f}\" "
          f"median {np.median(sep):.4f}\"")
    assert sep.max() < 0.05
    # the PSF model's stars too (ksb-psffit remeasured them with SHAPES' recorded weight map)
    stars, shead = fitsio.read(chain2["psf"], ext="STARS", header=True)
    assert np.isfinite(stars["ra"]).all() and shead["CTYPE2"] == "DEC--TAN"
    hist = [r["value"] for r in shead.records() if r["name"] == "HISTORY"]
    assert any(h.startswith("ksb-psffit remeasure: weight = ") and "weight.fits[2]" in h
               for h in provenance.unwrap(hist))
    # the truth table of ksb-skymaker has them too
    tra, tdec = _gnomonic_inverse(truth["x"], truth["y"], head)
    assert _separation_arcsec(truth["ra"], truth["dec"], tra, tdec).max() < 1e-4


def test_weight_map_masks_the_dead_columns(camera, chain2, tmp_path):
    peaks = fitsio.read(chain2["peaks"])
    shapes = fitsio.read(chain2["shapes"])
    centre = 0.5 * (BAD_COLUMNS.start + BAD_COLUMNS.stop + 1)   # 1-based x of the gap
    # without the weight map the junk columns are a line of detections
    bare = str(tmp_path / "bare.fits")
    _ok(run_tool(findpeaks_cli.main, [camera["mef"] + "[2]", "-o", bare, "-q", "-c",
                                      "chain"])[0], "ksb-findpeaks")
    junk = np.abs(fitsio.read(bare)["x"] - centre) < 3
    near = np.abs(peaks["x"] - centre) < 3
    band = len(peaks) * 6 / N   # objects expected in any 6-pixel-wide band
    print(f"detections within 3 px of the dead columns: {junk.sum()} without the weight "
          f"map, {near.sum()} with it ({band:.1f} in a band elsewhere)")
    assert junk.sum() > 20 and near.sum() <= band + 3 * np.sqrt(band)
    from ksb import flags as F
    touching = (np.abs(shapes["x"] - 302.5) < 3 * shapes["rg"]) & np.isfinite(shapes["x"])
    assert ((shapes["flags"][touching] & F.MASKED) != 0).all()
    # snr from the weight map: its per-object sigma equals the map's where it is uniform
    far = (np.abs(shapes["x"] - 302.5) > 40) & (shapes["flags"] == 0)
    sig = 1 / np.sqrt(fitsio.read_header(chain2["peaks"], 1)["SIGSKY"] ** -2)
    np.testing.assert_allclose(shapes["sigsky"][far], sig, rtol=1e-6)


def _local_alpha(w, x, y):
    """The sky frame's rotation from the pixel frame at (x, y), from where north
    points (astropy): west is 90 deg clockwise of north on the sky as seen."""
    ra, dec = w.all_pix2world(x, y, 1)
    xn, yn = w.all_world2pix(ra, dec + 1e-4, 1)
    return np.pi / 2 - np.arctan2(yn - y, xn - x)


def test_sky_frame_shear_is_the_input_turned_by_the_wcs(camera, chain2):
    from astropy.wcs import WCS

    table, hdr = fitsio.read(chain2["shear"], ext="SHEAR", header=True)
    head = camera["ccds"][2][1]
    # where north points in the pixel frame, found independently with astropy
    w = WCS(head)
    cx, cy = (N + 1) / 2, (N + 1) / 2
    ra0, dec0 = w.all_pix2world([cx], [cy], 1)
    xn, yn = w.all_world2pix(ra0, dec0 + 1e-3, 1)
    north = np.arctan2(yn[0] - cy, xn[0] - cx)          # angle from +x, CCW
    # sky frame: west = north - 90 deg; a pixel angle phi is phi - (north - 90) from west
    alpha = -(north - np.pi / 2)
    assert np.degrees(alpha) == pytest.approx(-30.0, abs=1e-6)
    assert hdr["SKYROT"] == pytest.approx(np.degrees(alpha), abs=1e-4) and not hdr["SKYFLIP"]
    # per galaxy with the local rotation (north turns across the field by
    # d(RA) sin(Dec): ~2e-5 rad here)
    local = _local_alpha(w, table["x"], table["y"])
    g = table["g1"] + 1j * table["g2"]
    g_sky = table["g1_sky"] + 1j * table["g2_sky"]
    np.testing.assert_allclose(g_sky, g * np.exp(2j * local), rtol=1e-6, atol=1e-7)
    # the field means: the pixel-frame means turned (the weights are the same) ...
    turned = (hdr["G1"] + 1j * hdr["G2"]) * np.exp(2j * alpha)
    assert abs(hdr["G1SKY"] + 1j * hdr["G2SKY"] - turned) < 1e-4
    assert abs(hdr["G1SSKY"] + 1j * hdr["G2SSKY"]
               - (hdr["G1S"] + 1j * hdr["G2S"]) * np.exp(2j * alpha)) < 1e-4
    assert np.hypot(hdr["G1SKYERR"], hdr["G2SKYERR"]) == pytest.approx(
        np.hypot(hdr["G1ERR"], hdr["G2ERR"]), rel=0.3)
    # ... and the input shear turned by the WCS, within the errors (59 galaxies: loose)
    want = (G[0] + 1j * G[1]) * np.exp(2j * alpha)
    err = np.hypot(hdr["G1SKYERR"], hdr["G2SKYERR"])
    print(f"sky frame: G = ({hdr['G1SKY']:+.4f}, {hdr['G2SKY']:+.4f}) +- "
          f"({hdr['G1SKYERR']:.4f}, {hdr['G2SKYERR']:.4f}); input turned: "
          f"({want.real:+.4f}, {want.imag:+.4f}); {hdr['NGAL']} galaxies")
    assert abs(hdr["G1SKY"] + 1j * hdr["G2SKY"] - want) < 3 * err + 0.01
    # the pixel-frame JSON summary is what it always was
    assert chain2["summary"]["g1"] == pytest.approx(hdr["G1"])


def test_first_extension_by_name_unrotated(camera, tmp_path):
    """CCD1 by EXTNAME, --hdu for the weight map: north up, sky frame = pixel frame."""
    peaks, shapes = str(tmp_path / "p.fits"), str(tmp_path / "s.fits")
    image = camera["mef"] + "[ccd1]"
    _ok(run_tool(findpeaks_cli.main, [image, "-o", peaks, "-q", "--weight", camera["weight"],
                                      "--hdu", "CCD1"])[0], "ksb-findpeaks")
    _ok(run_tool(measure_cli.main, [image, peaks, "-o", shapes, "-q", "--weight",
                                    camera["weight"], "--hdu", "1"])[0], "ksb-measure")
    table, hdr = fitsio.read(shapes, header=True)
    _, head, truth = camera["ccds"][1]
    assert hdr["MAGZP"] == head["MAGZP"]       # from the primary header (INHERIT = T)
    measured, true = _bright_stars(table, truth)
    ra, dec = _gnomonic_inverse(true["x"], true["y"], head)
    assert _separation_arcsec(measured["ra"], measured["dec"], ra, dec).max() < 0.05
    from astropy.wcs import WCS

    from ksb import wcs as skywcs
    sky = skywcs.from_header({k: head[k] for k in head if k})
    ok = np.isfinite(table["x"])
    alpha, flip = skywcs.sky_rotation(sky, table["x"][ok], table["y"][ok])
    np.testing.assert_allclose(alpha, _local_alpha(WCS(head), table["x"][ok],
                                                   table["y"][ok]), atol=1e-7)
    assert np.abs(alpha).max() < 3e-5 and not flip.any()   # north up, east left


def test_provenance_runs_from_the_catalogue_to_the_shear(chain2):
    hist = fitsio.read_header(chain2["shear"], 1)
    lines = [r["value"] for r in hist.records() if r["name"] == "HISTORY"]
    steps = [b[0].split()[0] for b in provenance.blocks(lines)]
    assert steps == ["ksb-stuff", "ksb-skymaker", "ksb-findpeaks", "ksb-measure", "ksb-psffit",
                     "ksb-shear"]
    assert hist["KSBVERS"] == provenance.version()


def _products(camera, chain2):
    d = camera["dir"]
    tables = [str(d / f"{n}{k}.fits") for n in ("cat", "truth") for k in (1, 2)]
    tables += [chain2[k] for k in ("peaks", "shapes", "psf", "shear")]
    images = [str(d / f"image{k}.fits") for k in (1, 2)]
    return tables, images


def _long_strings_declared(path):
    """CONTINUE cards only with LONGSTRN in the same header, and never after PIXCONV."""
    with open(path, "rb") as fh:
        raw = fh.read()
    cards = [raw[i:i + 80] for i in range(0, len(raw), 80)]
    header = []
    for card in cards:
        header.append(card)
        if card.startswith(b"END     "):
            names = [c[:8] for c in header]
            if b"CONTINUE" in names:
                assert b"LONGSTRN" in names, path
            for i, name in enumerate(names[:-1]):
                if name == b"PIXCONV ":
                    assert names[i + 1] != b"CONTINUE", path
            header = []


def test_astropy_reads_every_product_without_a_warning(camera, chain2):
    from astropy.wcs import WCS

    tables, images = _products(camera, chain2)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        for path in tables:
            with fits.open(path) as hdul:
                exts = [i for i, h in enumerate(hdul) if isinstance(h, fits.BinTableHDU)]
                assert all(hdul[i].name for i in exts), f"{path}: table HDU without EXTNAME"
                assert hdul.info(output=False)
            for i in exts:
                t = Table.read(path, hdu=i)
                assert len(t.colnames) > 0
            with fits.open(path, checksum=True) as hdul:
                for h in hdul:
                    assert "CHECKSUM" in h.header and "DATASUM" in h.header
            _long_strings_declared(path)
        for path in images:
            with fits.open(path, checksum=True) as hdul:
                assert WCS(hdul[0].header).has_celestial
            _long_strings_declared(path)
    shapes = Table.read(chain2["shapes"])
    assert str(shapes["flux"].unit) == "adu" and str(shapes["ra"].unit) == "deg"


@pytest.mark.skipif(shutil.which("fitsverify") is None,
                    reason="fitsverify not installed (Debian/Ubuntu: apt-get install "
                           "fitsverify)")
def test_fitsverify_passes_every_product(camera, chain2):
    tables, images = _products(camera, chain2)
    for path in tables + images + [camera["mef"]]:
        out = subprocess.run(["fitsverify", "-q", path], capture_output=True, text=True,
                             check=False)
        assert "verification OK" in out.stdout, out.stdout + out.stderr


# -- SExtractor catalogues as PEAKS ------------------------------------------------------

def _sextractor_columns(peaks, rg_column):
    """SExtractor's names, formats and units for our peaks (FLUX_RADIUS from rg)."""
    return [fits.Column("NUMBER", "J", disp="I10", array=peaks["id"]),
            fits.Column("X_IMAGE", "D", unit="pixel", disp="F11.4", array=peaks["x"]),
            fits.Column("Y_IMAGE", "D", unit="pixel", disp="F11.4", array=peaks["y"]),
            fits.Column("FLUX_RADIUS", rg_column[0], unit="pixel", disp="F10.3",
                        array=rg_column[1]),
            fits.Column("FLUX_AUTO", "E", unit="count", disp="G12.7", array=peaks["flux"]),
            fits.Column("FLAGS", "I", disp="I3", array=np.zeros(len(peaks), np.int16)),
            fits.Column("VIGNET", "9E", dim="(3, 3)", unit="count",
                        array=np.zeros((len(peaks), 3, 3), np.float32))]


def _write_fits_1_0(path, cols):
    fits.HDUList([fits.PrimaryHDU(), fits.BinTableHDU.from_columns(cols)]).writeto(path)


def _write_ldac(path, cols, image_header):
    cards = np.array([[f"{c.image:80s}" for c in image_header.cards]], dtype="S80")
    ncard = cards.shape[1]
    imhead = fits.BinTableHDU.from_columns(
        [fits.Column("Field Header Card", f"{80 * ncard}A", dim=f"(80, {ncard})",
                     array=cards)], name="LDAC_IMHEAD")
    objects = fits.BinTableHDU.from_columns(cols, name="LDAC_OBJECTS")
    fits.HDUList([fits.PrimaryHDU(), imhead, objects]).writeto(path)


def test_sextractor_catalogues_measure_as_our_peaks(camera, chain2, tmp_path):
    image = camera["mef"] + "[2]"
    peaks = fitsio.read(chain2["peaks"])[:150]
    ours = str(tmp_path / "ours.fits")
    fitsio.write(ours, peaks)
    args = ["-q", "--weight", camera["weight"] + "[2]"]
    _ok(run_tool(measure_cli.main, [image, ours, "-o", str(tmp_path / "ref.fits"), *args])[0],
        "ksb-measure")
    ref = fitsio.read(str(tmp_path / "ref.fits"))
    head = fits.getheader(camera["mef"], 2)
    exact = _sextractor_columns(peaks, ("D", peaks["rg"]))
    rh = (peaks["rg"] / 1.107 * np.sqrt(np.log(2))).astype(np.float32)  # SExtractor's 1E
    preset = _sextractor_columns(peaks, ("E", rh))
    cases = []
    for name, cols, mapping in (("f10", exact, "x=X_IMAGE,y=Y_IMAGE,rg=FLUX_RADIUS,id=NUMBER"),
                                ("ldac", exact, "id=NUMBER,x=x_image,y=y_image,rg=flux_radius"),
                                ("ldac_preset", preset, "sextractor")):
        cat = str(tmp_path / f"{name}.cat")
        (_write_ldac(cat, cols, head) if name.startswith("ldac") else
         _write_fits_1_0(cat, cols))
        out = str(tmp_path / f"{name}.fits")
        _ok(run_tool(measure_cli.main, [image, cat, "-o", out, "--columns", mapping,
                                        *args])[0], f"ksb-measure {name}")
        cases.append((name, fitsio.read(out)))
    for name, got in cases:
        assert "x_image" in got.dtype.names and "vignet" in got.dtype.names  # carried
        np.testing.assert_array_equal(got["id"], ref["id"])
        # our peaks' detection flags are ORed into ref's; SExtractor's FLAGS are not ours
        np.testing.assert_array_equal(got["flags"] | peaks["flags"], ref["flags"])
        for col in ("x", "y", "e1", "e2", "psh11", "psm22", "snr", "rh"):
            if name == "ldac_preset":
                np.testing.assert_allclose(got[col], ref[col], rtol=1e-5, atol=1e-8,
                                           err_msg=f"{name}: {col}")
            else:
                np.testing.assert_array_equal(got[col], ref[col], err_msg=f"{name}: {col}")


def test_sextractor_catalogue_without_columns_says_how(camera, chain2, tmp_path, capsys):
    peaks = fitsio.read(chain2["peaks"])[:5]
    cat = str(tmp_path / "se.cat")
    _write_fits_1_0(cat, _sextractor_columns(peaks, ("E", peaks["rg"].astype(np.float32))))
    status = measure_cli.main([camera["mef"] + "[2]", cat, "-o", str(tmp_path / "o.fits")])
    err = capsys.readouterr().err
    assert status == 2 and "--columns sextractor" in err and len(err.splitlines()) == 1
    assert not os.path.exists(tmp_path / "o.fits")
