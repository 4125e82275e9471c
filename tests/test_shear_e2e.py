"""End to end on GalSim fields: ksb-findpeaks -> ksb-measure -> ksb-psffit -> ksb-shear.

The fields (ksb.testing.galsim_shear_fields) have a Kolmogorov PSF (FWHM 0.7", 0.2"/px)
made anisotropic by a shear, sky not subtracted, Gaussian noise, stars on a
locus and galaxies (exponential discs) in 90-degree ring pairs.  Positions and
rg come from ksb-findpeaks (ksb.testing.chain: only the ids are matched to the
truth, to find ring partners).  The bounds were measured with truth positions
and adaptive-moment rg, and hold with ksb-findpeaks (one set of seeds: tensor
m = +0.01 / +0.08, scalar m = -0.08 / +0.02).

The bounds below were measured: over five sets of seeds of the m/c test,
the tensor estimator gave m = +0.06 +- 0.05 and the scalar one
m = -0.03 +- 0.04 (scatter of a single set: pairs broken by the cuts bring
back some shape noise), the scalar always 0.06-0.13 below the tensor (the
paper: the scalar underestimates by 10-15 %, the tensor is near 0 for an
isotropic PSF and overestimates along a PSF anisotropy); and an additive
residual c_1 = +0.010 +- 0.001 (tensor), +0.007 (scalar) for a PSF with
chi* = (0.063, -0.031): q* measured at the stars' own scale (the paper's
procedure) under-corrects galaxies measured with larger weights by ~15 %.
"""

import numpy as np
import pytest

from ksb.fits import read_table
from ksb.psf import file as psffile
from ksb.testing import chain
from ksb.testing import galsim_shear_fields as gf

SHEARS = [(0.05, -0.03), (-0.04, 0.045), (0.0, 0.0), (0.025, 0.05)]


def _run(tmp_path, name, peaks=chain.findpeaks_peaks, **kw):
    spec = gf.FieldSpec(**kw)
    return chain.run_chain(str(tmp_path / name), spec, peaks=peaks)


def _full_pairs(table):
    """Rows whose ring-pair partner is also in the table (galaxy ids 2p+1, 2p+2)."""
    pair = (table["id"] - 1) // 2
    _, inv, cnt = np.unique(pair, return_inverse=True, return_counts=True)
    return cnt[inv] == 2


@pytest.mark.parametrize("psf_g", [(0.08, -0.03), (-0.02, 0.07)])
def test_anisotropy_correction_end_to_end(tmp_path, psf_g):
    """g = 0 and a strongly anisotropic PSF: the stars' corrected ellipticity
    vanishes within its error, and the galaxies' mean chi^aniso is a small
    fraction of their raw mean (the wrong sign would double it)."""
    s = _run(tmp_path, "aniso", n=640, npairs=110, nstars=45, noise=1.0, seed=41,
             psf=gf.kolmogorov(g1=psf_g[0], g2=psf_g[1]))
    _, stars, head = psffile.read(s["paths"]["psf"])
    for k in (1, 2):
        assert abs(head[f"E{k}COR"]) < 3 * head[f"E{k}CORERR"] + 1e-4
        assert abs(head[f"E{k}STAR"]) > 0.02
    table, _ = read_table(s["paths"]["shear"])
    table = table[_full_pairs(table)]
    raw = np.array([table["e1"].mean(), table["e2"].mean()])
    aniso = np.array([table["e1_aniso"].mean(), table["e2_aniso"].mean()])
    print(f"\nPSF g {psf_g}: raw <chi> {raw.round(4)}, <chi^aniso> {aniso.round(4)}, "
          f"tensor g ({s['g1']:+.4f}, {s['g2']:+.4f}), scalar ({s['g1s']:+.4f}, "
          f"{s['g2s']:+.4f})")
    big = np.argmax(np.abs(raw))
    assert abs(raw[big]) > 0.03
    assert abs(aniso[big]) < 0.3 * abs(raw[big])
    assert np.abs(aniso).max() < 0.012
    assert max(abs(s["g1"]), abs(s["g2"]), abs(s["g1s"]), abs(s["g2s"])) < 0.025


def test_q_at_the_galaxy_scale_reduces_the_residual_anisotropy(tmp_path):
    """ksb-shear --q-scale rg (q* of the stars measured with the galaxy's
    weight, Hoekstra et al. 1998) removes most of the ~15 % residual that
    q* at the stars' own scale leaves."""
    s = _run(tmp_path, "qrg", n=640, npairs=110, nstars=45, noise=1.0, seed=44,
             psf=gf.kolmogorov(g1=0.08, g2=-0.03))
    p = s["paths"]
    out = str(tmp_path / "qrg" / "shear_rg.fits")
    st, _stdout = chain.run_tool(chain.shear_cli.main, [p["shapes"], p["psf"], "-o", out,
                                                       "-q", "--q-scale", "rg"])
    assert st == 0
    star_t, _ = read_table(p["shear"])
    rg_t, _ = read_table(out)
    full = _full_pairs(star_t)   # both members kept: intrinsic shapes cancel
    raw = star_t["e1"][full].mean()
    res_star = star_t["e1_aniso"][full].mean()
    res_rg = rg_t["e1_aniso"][full].mean()
    print(f"\n<chi_1> raw {raw:+.4f}, aniso with q*(star) {res_star:+.4f}, q*(rg) {res_rg:+.4f}")
    assert abs(res_rg) < 0.5 * abs(res_star)
    assert abs(res_rg) < 0.05 * abs(raw)


def _fit(results):
    out = {}
    for est, suffix in (("tensor", ""), ("scalar", "s")):
        for comp in (1, 2):
            gt = [sh[comp - 1] for sh in SHEARS]
            gm = [r[f"g{comp}{suffix}"] for r in results]
            m, c, _, _ = chain.fit_m_c(gt, gm)
            out[est, comp] = (m, c)
    return out


def test_shear_recovery_m_and_c(tmp_path):
    results = [_run(tmp_path, f"g{k}", n=768, npairs=150, nstars=50, noise=2.0, seed=k,
                    g1=g1, g2=g2, psf=gf.kolmogorov(g1=0.05, g2=-0.025))
               for k, (g1, g2) in enumerate(SHEARS)]
    fit = _fit(results)
    print()
    for (est, comp), (m, c) in fit.items():
        print(f"{est:6s} g{comp}: m = {m:+.4f}  c = {c:+.5f}")
    for comp in (1, 2):
        m_t, c_t = fit["tensor", comp]
        m_s, c_s = fit["scalar", comp]
        assert abs(m_t) < 0.2 and abs(m_s) < 0.15
        assert m_s < m_t - 0.02          # the scalar estimate is the lower one
        assert abs(c_t) < 0.02 and abs(c_s) < 0.015
    assert all(r["ngal"] > 200 for r in results)


def test_isotropic_psf_has_no_additive_bias(tmp_path):
    s = _run(tmp_path, "iso", n=640, npairs=110, nstars=40, noise=1.0, seed=43,
             psf=gf.kolmogorov())
    assert max(abs(s["g1"]), abs(s["g2"]), abs(s["g1s"]), abs(s["g2s"])) < 0.01


def test_real_data_like_field(tmp_path):
    """Sky not subtracted, no SATURATE in the header but saturated stars, a
    NaN stripe and a masked corner: the chain runs, no star with a bad
    pixel or saturation is used, and the shear comes out finite and close."""
    spec = gf.FieldSpec(n=640, npairs=110, nstars=45, nsat_stars=6, saturate=30000.0,
                        header_saturate=False, sky=1500.0, noise=2.0, g1=0.04, g2=-0.02,
                        psf=gf.kolmogorov(g1=0.03, g2=0.03), seed=45)

    def render(spec):
        image, header, truth = gf.render(spec)
        image[:, 300:303] = np.nan          # a bad column triplet
        image[600:, :40] = np.nan           # a masked corner
        return image, header, truth

    # positions from ksb-findpeaks: nothing here knows the truth
    s = chain.run_chain(str(tmp_path / "real"), spec, render=render, peaks=chain.findpeaks_peaks)
    _, stars, head = psffile.read(s["paths"]["psf"])
    used = stars[stars["used"] == 1]
    assert len(used) >= 10
    assert not ((used["x"] > 290) & (used["x"] < 313)).any()
    assert head["SATSRC"] in ("plateau", "locus") and np.isfinite(head["MAGSAT"])
    assert (used["mag"] > head["MAGSAT"]).all()
    assert s["ngal"] > 100 and s["cuts"]["flags"] > 0
    assert abs(s["g1"] - 0.04) < 0.03 and abs(s["g2"] + 0.02) < 0.03
