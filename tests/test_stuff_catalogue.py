"""The Stuff population (ksb.sim.stuff): reproducibility, ring rotation, shear, cuts."""

import galsim
import numpy as np
import pytest

from ksb import schema
from ksb.sim.shear import ellipticity, shear_matrix
from ksb.sim.stuff import Model, StuffConfig, make_catalogue

CFG = StuffConfig(nx=400, ny=300, mag_limits=(16.0, 27.0))


@pytest.fixture(scope="module")
def model():
    return Model(CFG)


def cat(model, seed=5, **kw):
    return make_catalogue(CFG, np.random.default_rng(seed), model=model, **kw)


def test_columns_ranges_and_reproducibility(model):
    a, b, c = cat(model), cat(model), cat(model, seed=6)
    assert a.dtype == schema.dtype("catalogue")
    assert 100 < len(a) and len(a) != len(c)
    for name in a.dtype.names:
        np.testing.assert_array_equal(a[name], b[name], err_msg=name)
    np.testing.assert_array_equal(a["id"], np.arange(1, len(a) + 1))
    assert np.all((a["mag"] >= 16.0) & (a["mag"] <= 27.0))
    m = CFG.margin
    assert np.all((a["x"] > 0.5 - m * CFG.nx) & (a["x"] < CFG.nx + 0.5 + m * CFG.nx))
    assert np.all((a["y"] > 0.5 - m * CFG.ny) & (a["y"] < CFG.ny + 0.5 + m * CFG.ny))
    assert set(np.unique(a["type"])) <= set(range(6))
    np.testing.assert_array_equal(a["hubble_t"], np.asarray(CFG.hubble_t)[a["type"]])
    assert np.all((a["bt"] >= 0) & (a["bt"] <= 1))
    np.testing.assert_array_equal(a["bt"][a["type"] == 0], 1.0)
    np.testing.assert_array_equal(a["bt"][a["type"] == 5], 0.0)
    has_disk = a["type"] != 0
    assert np.all(a["disk_h0"][has_disk] > 0) and np.all(a["bulge_re0"][a["type"] < 5] > 0)
    for q in ("bulge_q0", "disk_q0", "bulge_q", "disk_q"):
        assert np.all((a[q] > 0) & (a[q] <= 1)), q
    assert np.all(a["disk_q0"] >= CFG.disk_thickness - 1e-12)
    h = 5 * np.log10(CFG.h0 / 100)
    assert np.all((a["absmag"] >= CFG.lf_mag_limits[0] + h) &
                  (a["absmag"] <= CFG.lf_mag_limits[1] + h))
    assert 0 < a["z"].min() and a["z"].max() < 8  # IGM: no I-band galaxies beyond z ~ 7


def test_rotate_90_flips_every_intrinsic_ellipticity_and_nothing_else(model):
    a, r = cat(model), cat(model, rotate=90.0)
    for comp in ("bulge", "disk"):
        e0 = ellipticity(a[f"{comp}_q0"], a[f"{comp}_pa0"])
        e90 = ellipticity(r[f"{comp}_q0"], r[f"{comp}_pa0"])
        np.testing.assert_allclose(e90, -e0, atol=1e-12)
    np.testing.assert_array_equal(r["disk_pa"], r["disk_pa0"])  # g = 0: rendered = intrinsic
    same = [n for n in a.dtype.names if not n.endswith(("_pa0", "_pa"))]
    for name in same:
        np.testing.assert_array_equal(a[name], r[name], err_msg=name)


def test_shear_changes_only_the_rendered_shapes(model):
    g1, g2 = 0.06, -0.03
    a, s = cat(model), cat(model, g1=g1, g2=g2)
    for name in a.dtype.names:
        if name in ("bulge_re", "bulge_q", "bulge_pa", "disk_h", "disk_q", "disk_pa"):
            continue
        np.testing.assert_array_equal(a[name], s[name], err_msg=name)  # intrinsic, mag, x...
    for comp, size in (("bulge", "re"), ("disk", "h")):
        e0 = ellipticity(s[f"{comp}_q0"], s[f"{comp}_pa0"])
        g = complex(g1, g2)
        np.testing.assert_allclose(ellipticity(s[f"{comp}_q"], s[f"{comp}_pa"]),
                                   (e0 + g) / (1 + np.conj(g) * e0), atol=1e-12)
        # the shear keeps the area pi a^2 q of every ellipse
        np.testing.assert_allclose(s[f"{comp}_{size}"] ** 2 * s[f"{comp}_q"],
                                   s[f"{comp}_{size}0"] ** 2 * s[f"{comp}_q0"], rtol=1e-12)


def _galsim_galaxy(row, suffix, mag_zp=30.0):
    """Bulge + disk as GalSim profile from catalogue columns (sizes are semi-major)."""
    flux = 10 ** (-0.4 * (row["mag"] - mag_zp))
    comps = []
    if row["bt"] > 0:
        q = row["bulge_q" + suffix]
        hlr = row["bulge_re" + suffix] * np.sqrt(q)
        comps.append(galsim.DeVaucouleurs(half_light_radius=hlr, trunc=12 * hlr,
                                          flux=flux * row["bt"])
                     .shear(q=q, beta=row["bulge_pa" + suffix] * galsim.degrees))
    if row["bt"] < 1:
        q = row["disk_q" + suffix]
        comps.append(galsim.Exponential(scale_radius=row["disk_h" + suffix] * np.sqrt(q),
                                        flux=flux * (1 - row["bt"]))
                     .shear(q=q, beta=row["disk_pa" + suffix] * galsim.degrees))
    return galsim.Add(comps) if len(comps) > 1 else comps[0]


def _moments(prof, scale, n):
    img = prof.drawImage(nx=n, ny=n, scale=scale, method="no_pixel").array.astype(float)
    y, x = (np.mgrid[:n, :n] - (n - 1) / 2.0) * scale
    f = img.sum()
    return np.array([[(img * x * x).sum(), (img * x * y).sum()],
                     [(img * x * y).sum(), (img * y * y).sum()]]) / f


def test_galsim_moments_of_catalogue_galaxies_transform_by_the_shear(model):
    # unweighted second moments of the whole bulge + disk galaxy: M' = S M S^T exactly
    g1, g2 = 0.1, 0.05
    s = cat(model, g1=g1, g2=g2)
    S = shear_matrix(g1, g2)
    rows = [r for t in (1, 2, 4) for r in s[s["type"] == t][:1]]
    assert len(rows) == 3
    for row in rows:
        size = max(row["disk_h0"], row["bulge_re0"])
        scale, n = size / 12.0, 720
        m0 = _moments(_galsim_galaxy(row, "0"), scale, n)
        m1 = _moments(_galsim_galaxy(row, ""), scale, n)
        np.testing.assert_allclose(m1, S @ m0 @ S.T, rtol=2e-3, atol=2e-3 * np.abs(m1).max())


def test_magnitude_limit_loses_no_galaxy(model):
    # the faintest absolute magnitude drawn per slice must keep every galaxy that can
    # pass the limit: check it at each galaxy's own redshift
    a = cat(model)
    bright = a[a["mag"] <= 24.0]
    cfg24 = CFG.with_(mag_limits=(16.0, 24.0))
    m24 = Model.__new__(Model)
    m24.__dict__.update(model.__dict__)
    m24.cfg = cfg24
    for t in np.unique(bright["type"]):
        b = bright[bright["type"] == t]
        lim = m24.faintest_absmag(int(t), b["z"], b["z"])
        assert np.all(b["absmag"] <= lim + 1e-9)


def test_inclination_options():
    from scipy import stats
    # isotropic: cos i uniform.  Internal extinction makes the magnitude cut select on
    # inclination, so switch it off to see the draw itself
    cfg = CFG.with_(disk_extinct=(0.0,) * 6)
    a = make_catalogue(cfg, np.random.default_rng(5), model=Model(cfg))
    assert stats.kstest(np.cos(np.radians(a["incl"])), "uniform").pvalue > 1e-3
    cfg = CFG.with_(inclination="uniform_angle", disk_thickness=0.0, disk_extinct=(0.0,) * 6)
    m = Model(cfg)
    u = make_catalogue(cfg, np.random.default_rng(5), model=m)
    assert u["incl"].max() <= 85.0
    assert stats.kstest(u["incl"] / 85.0, "uniform").pvalue > 1e-3
    np.testing.assert_allclose(u["disk_q0"], np.cos(np.radians(u["incl"])), rtol=1e-12)


def test_config_validation():
    with pytest.raises(ValueError, match="entries for 6"):
        StuffConfig(bt=(1.0, 0.5))
    with pytest.raises(ValueError, match="mag_limits"):
        StuffConfig(mag_limits=(28.0, 16.0))


def test_cached_tables_give_the_same_catalogue(tmp_path, monkeypatch):
    """A cold and a warm table cache (ksb.cache) make identical catalogues."""
    monkeypatch.setenv("KSB_CACHE", str(tmp_path))
    cfg = StuffConfig(nx=256, ny=256)
    cold = make_catalogue(cfg, np.random.default_rng(5))
    assert list(tmp_path.glob("ktables-*.npz")) and list(tmp_path.glob("cosmology-*.npz"))
    warm = make_catalogue(cfg, np.random.default_rng(5))
    assert cold.dtype == warm.dtype
    for name in cold.dtype.names:
        np.testing.assert_array_equal(cold[name], warm[name])
