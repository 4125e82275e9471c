"""ksb.psf.stars and ksb.psf.build on GalSim-rendered fields: the stellar locus."""

import dataclasses

import numpy as np
import pytest

from ksb import flags as F
from ksb.errors import InputError
from ksb.measure import MeasureConfig, measure
from ksb.psf import FitConfig, StarSelectConfig, build
from ksb.psf.stars import faint_end, find_locus, locus_stars, saturated
from ksb.selection import SelectionConfig, select
from ksb.testing import galsim_shear_fields as gf

SAT = 60000.0


def _measured(spec):
    image, header, truth = gf.render(spec)
    pk = gf.peaks_from_truth(image, truth, spec.sky)
    mcfg = MeasureConfig(saturate=header.get("SATURATE"), magzp=spec.magzp)
    shapes = measure(image.astype(float), pk["x"], pk["y"], pk["rg"], mcfg)
    shapes["id"] = pk["id"]
    is_star = truth["is_star"][np.searchsorted(truth["id"], pk["id"])]
    return image.astype(float), header, truth, shapes, is_star, mcfg


def _build(image, shapes, mcfg, saturate=None, **star_kw):
    return build(shapes, image, SelectionConfig(), StarSelectConfig(saturate=saturate, **star_kw),
                 FitConfig(), mcfg)


def _truly_saturated(image, shapes):
    ix = np.rint(shapes["x"] - 1).astype(int)
    iy = np.rint(shapes["y"] - 1).astype(int)
    peak = np.array([image[j - 2:j + 3, i - 2:i + 3].max() for i, j in zip(ix, iy)])
    return peak >= SAT


@pytest.fixture(scope="module")
def plain():
    spec = gf.FieldSpec(n=640, npairs=90, nstars=45, psf=gf.kolmogorov(g1=0.03, g2=0.02),
                        seed=21)
    return _measured(spec)


def test_locus_found_without_bounds(plain):
    image, _header, _truth, shapes, is_star, mcfg = plain
    _model, stars, locus, info = _build(image, shapes, mcfg)
    rh_star = np.median(shapes["rh"][is_star])
    assert locus.rh_min < rh_star < locus.rh_max
    assert locus.how["rh"] == "auto" and locus.how["mag_faint"] == "auto"
    ids_star = set(shapes["id"][is_star])
    usable = stars[(stars["flags"] & (F.SEL_BORDER | F.SEL_DPOS | F.SEL_NEIGHBOUR
                                      | F.STAR_SATURATED)) == 0]
    purity = np.mean([i in ids_star for i in usable["id"]])
    assert purity >= 0.95
    used = stars[stars["used"] == 1]
    assert all(i in ids_star for i in used["id"])
    # most clean stars brighter than the faint end are candidates
    bright = is_star & (shapes["mag"] <= locus.mag_faint) & (shapes["flags"] == 0)
    assert np.isin(shapes["id"][bright], stars["id"]).mean() >= 0.85
    # no saturation in this field
    assert np.isnan(locus.mag_sat) and info["nsat"] == 0


def test_locus_stars_completes_a_copy_of_the_locus(plain):
    """The bright end and the saturation are set on a new Locus; the one
    find_locus returned is left as it was (and cannot be changed)."""
    image, _header, _truth, shapes, _is_star, mcfg = plain
    cfg, selcfg = StarSelectConfig(), SelectionConfig()
    sel = select(shapes, image.shape, selcfg)
    first = find_locus(shapes["rh"], shapes["mag"], sel.keep, cfg)
    cands = locus_stars(shapes, image, sel, selcfg.reject_flags, cfg)
    assert "saturation" not in first.how and cands.locus.how["saturation"] == "none"
    assert cands.locus.rh_min == first.rh_min and cands.locus.mag_faint == first.mag_faint
    with pytest.raises(dataclasses.FrozenInstanceError):
        first.mag_sat = 20.0
    _model, stars, locus, _info = _build(image, shapes, mcfg)
    assert (locus.mag_bright, locus.how) == (cands.locus.mag_bright, cands.locus.how)
    np.testing.assert_array_equal(stars["id"], shapes["id"][cands.index])


def test_bounds_given_are_used(plain):
    image, _header, _truth, shapes, is_star, mcfg = plain
    rh_star = np.median(shapes["rh"][is_star])
    _model, stars, locus, _info = _build(image, shapes, mcfg, rh_min=0.9 * rh_star,
                                       rh_max=1.1 * rh_star, mag_bright=18.0, mag_faint=20.5)
    assert locus.how == {"rh": "option", "mag_faint": "option", "mag_bright": "option",
                         "saturation": "none"}
    assert (stars["mag"] >= 18.0).all() and (stars["mag"] <= 20.5).all()
    assert (stars["rh"] >= 0.9 * rh_star).all() and (stars["rh"] <= 1.1 * rh_star).all()


def test_polynomial_of_the_field_corrects_the_stars(plain):
    image, _header, _truth, shapes, _is_star, mcfg = plain
    model, stars, _locus, _info = _build(image, shapes, mcfg)
    used = stars["used"] == 1
    e = np.column_stack([stars["e1"], stars["e2"]])[used]
    ecor = np.column_stack([stars["e1cor"], stars["e2cor"]])[used]
    err = ecor.std(axis=0, ddof=1) / np.sqrt(used.sum())
    assert np.abs(e.mean(axis=0)).min() > 0.02            # a real anisotropy ...
    assert (np.abs(ecor.mean(axis=0)) < 3 * err + 1e-4).all()  # ... removed
    assert model.pshpsm.nstar.min() >= 5


@pytest.mark.parametrize("header_saturate", [True, False])
def test_saturated_stars_are_rejected(header_saturate):
    spec = gf.FieldSpec(n=640, npairs=80, nstars=40, nsat_stars=8, saturate=SAT,
                        header_saturate=header_saturate, psf=gf.kolmogorov(g1=0.03), seed=22)
    image, header, _truth, shapes, is_star, mcfg = _measured(spec)
    sat_true = _truly_saturated(image, shapes) & is_star
    assert sat_true.sum() >= 4
    _model, stars, locus, _info = _build(image, shapes, mcfg, saturate=header.get("SATURATE"))
    used_ids = stars["id"][stars["used"] == 1]
    assert not np.isin(shapes["id"][sat_true], used_ids).any()
    assert np.isfinite(locus.mag_sat)
    assert locus.mag_sat >= shapes["mag"][sat_true].max() - 0.5
    # the locus itself is still found at the unsaturated stars' r_h
    rh_star = np.median(shapes["rh"][is_star & ~sat_true])
    assert locus.rh_min < rh_star < locus.rh_max
    if header_saturate:
        assert locus.how["saturation"] == "header"
    else:
        # only the image can tell: the clipped stars of the band are flagged
        in_box = np.isin(stars["id"], shapes["id"][sat_true])
        assert in_box.any()
        assert ((stars["flags"][in_box] & F.STAR_SATURATED) != 0).all()
        assert locus.how["saturation"] in ("plateau", "locus")
        assert 0.5 * SAT < locus.sat_level <= SAT


def _synthetic_stars(seed=0):
    rng = np.random.default_rng(seed)
    mag = np.sort(rng.uniform(15, 21, 60))
    flux = 10 ** (-0.4 * (mag - 30))
    peak_true = 0.06 * flux * (1 + rng.normal(0, 0.02, 60))
    sat_level = 0.06 * 10 ** (-0.4 * (16.0 - 30))
    return rng, mag, flux, peak_true, sat_level


def test_saturation_plateau_without_a_level():
    _rng, mag, flux, peak_true, sat_level = _synthetic_stars()
    peak_raw = np.minimum(peak_true + 100, sat_level)   # clipped at one level
    sat, _mag_sat, level, how = saturated(peak_raw, peak_raw - 100, flux, mag,
                                         StarSelectConfig())
    assert sat[peak_raw >= sat_level].all()
    assert how == "plateau" and level == pytest.approx(sat_level)
    assert not sat[mag > 16.1].any()


def test_flattening_detects_saturation_from_peak_over_flux():
    rng, mag, flux, peak_true, sat_level = _synthetic_stars(1)
    # saturated pixels scatter by 2 % (flat field): no plateau, but the peak stops growing
    clip = sat_level * (1 + rng.normal(0, 0.02, 60))
    peak_raw = np.minimum(peak_true + 100, clip)
    sat, _mag_sat, level, how = saturated(peak_raw, peak_raw - 100, flux, mag,
                                         StarSelectConfig())
    assert how == "locus"
    assert sat[peak_true > 1.2 * sat_level].all()    # clearly flattened stars
    assert not sat[mag > 16.3].any()                 # unsaturated ones stay
    assert 0.9 * sat_level < level < 1.1 * sat_level
    # with the level given, every star reaching it goes
    sat_h, _, _level_h, how_h = saturated(peak_raw, peak_raw - 100, flux, mag,
                                         StarSelectConfig(saturate=0.97 * sat_level))
    assert how_h == "header" and sat_h[peak_raw >= 0.97 * sat_level].all()


def test_faint_end_where_galaxies_fill_the_side_bands():
    rng = np.random.default_rng(1)
    c, half = np.log10(2.0), 0.02
    mag_s = rng.uniform(17, 23, 200)
    lr_s = c + rng.normal(0, half / 3, 200)
    # galaxies near the locus only fainter than 21.5
    mag_g = rng.uniform(21.5, 24, 400)
    lr_g = c + rng.uniform(-3 * half, 3 * half, 400)
    lr = np.r_[lr_s, lr_g]
    mag = np.r_[mag_s, mag_g]
    m_faint = faint_end(lr, mag, c, half, StarSelectConfig())
    assert 21.0 < m_faint < 22.3


def test_too_few_objects_is_an_input_error():
    with pytest.raises(InputError, match="too few"):
        find_locus(np.array([2.0, 2.1]), np.array([18.0, 19.0]), np.ones(2, bool),
                   StarSelectConfig(), "s.fits")


def test_locus_among_many_bright_galaxies():
    """40 stars on a narrow locus and 2500 galaxies, as on a 2048^2 paper field
    with a broad PSF (PSF_6): the locus is the stars', not the galaxies' peak."""
    rng = np.random.default_rng(3)
    n_star, n_gal = 40, 2500
    rh = np.r_[3.05 * np.exp(rng.normal(0, 0.006, n_star)),
               4.0 * np.exp(rng.normal(0, 0.3, n_gal))]   # the locus on the galaxies' flank
    mag = np.r_[rng.uniform(17, 22, n_star), 20 + rng.exponential(1.5, n_gal)]
    locus = find_locus(rh, mag, np.ones(len(rh), bool), StarSelectConfig())
    inside = (rh >= locus.rh_min) & (rh <= locus.rh_max) & (mag <= locus.mag_faint) & (
        mag >= locus.mag_bright)
    assert locus.rh_min < 3.05 < locus.rh_max < 3.4
    bright = mag[:n_star] < 20.0                  # brighter than the galaxies' onset
    assert inside[:n_star][bright].mean() > 0.9   # those stars are selected
    assert inside[n_star:].sum() < 0.25 * inside[:n_star].sum()  # few galaxies among them
