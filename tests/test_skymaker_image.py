"""ksb.sim.noise, stars, aureole and skymaker.simulate: the image as a whole."""

from dataclasses import replace

import numpy as np
import pytest

from ksb.sim.aureole import apply_aureole, aureole_kernel
from ksb.sim.noise import add_noise, noise_sigma, sky_level
from ksb.sim.psf import PSFConfig
from ksb.sim.skymaker import SkyConfig, simulate
from ksb.sim.stars import star_field

SMALL = SkyConfig(nx=160, ny=140, aureole_radius=30, star_density=0.0,
                  psf=PSFConfig(optics_size=128))


def catalogue(n=30, seed=1, nx=160, ny=140):
    rng = np.random.default_rng(seed)
    names = ("x", "y", "mag", "bt", "bulge_re", "bulge_q", "bulge_pa", "disk_h", "disk_q",
             "disk_pa")
    t = np.zeros(n, dtype=[("id", "i8")] + [(c, "f8") for c in names])
    t["id"] = np.arange(101, 101 + n)
    t["x"], t["y"] = rng.uniform(1, nx, n), rng.uniform(1, ny, n)
    t["mag"] = rng.uniform(19, 26, n)
    t["bt"] = rng.uniform(0, 1, n)
    t["bulge_re"], t["disk_h"] = rng.uniform(0.1, 0.6, n), rng.uniform(0.1, 0.8, n)
    t["bulge_q"], t["disk_q"] = rng.uniform(0.4, 1, n), rng.uniform(0.2, 1, n)
    t["bulge_pa"], t["disk_pa"] = rng.uniform(-90, 90, n), rng.uniform(-90, 90, n)
    return t


def test_sky_level_and_the_papers_noise():
    sky = sky_level(19.9, 32.6, 0.206)
    assert sky == pytest.approx(10 ** (0.4 * 12.7) * 0.206 ** 2)
    # the paper's sigma_sky = 13 (sect. 4) is this image's sky noise
    assert noise_sigma(sky, 36.0, 17.3) == pytest.approx(11.9, abs=0.1)


def test_noise_mean_variance_slope_is_one_over_gain():
    gain, ron = 4.0, 6.0
    rng = np.random.default_rng(7)
    levels = np.array([0.0, 50.0, 200.0, 800.0, 3000.0])
    img = np.repeat(levels[:, None], 20000, axis=1)
    add_noise(img, 10.0, gain, ron, rng)
    mean, var = img.mean(axis=1), img.var(axis=1)
    slope, _ = np.polyfit(mean, var, 1, w=1 / var)
    assert slope == pytest.approx(1 / gain, rel=0.02)
    # with no object light: sky / gain + (ron / gain)^2
    assert var[0] == pytest.approx(10.0 / gain + (ron / gain) ** 2, rel=0.03)
    np.testing.assert_allclose(mean, levels + 10.0, atol=0.1)
    g = np.zeros((3, 20000))
    add_noise(g, 100.0, gain, ron, rng, model="gaussian", sigma=2.5)
    assert g.std() == pytest.approx(2.5, rel=0.01) and g.mean() == pytest.approx(100, abs=0.05)
    n0 = np.zeros(5)
    assert (add_noise(n0, 3.0, gain, ron, rng, model="none") == 3.0).all()


def test_star_counts():
    rng = np.random.default_rng(11)
    # one square degree, 42000 to I = 25 with slope 0.3: N(<m) = 42000 10^(0.3 (m-25))
    side = 3600 / 0.2
    x, y, mag = star_field(rng, (0, side, 0, side), 0.2, 42000, 0.3, 15, 25)
    expect = 42000 * (1 - 10 ** (0.3 * (15 - 25)))
    assert abs(len(mag) - expect) < 4 * np.sqrt(expect)
    assert mag.min() >= 15 and mag.max() <= 25
    n20 = (mag < 20).sum()
    assert n20 == pytest.approx(42000 * (10 ** -1.5 - 10 ** -3), rel=0.05)
    assert 0 <= x.min() and x.max() <= side and 0 <= y.min() and y.max() <= side


def test_aureole_kernel():
    k = aureole_kernel(200, 16.0)
    assert k.sum() == pytest.approx(1.0)
    c = 200
    # 16 mag/arcsec^2 at 1' from a 0-mag star: fraction per arcsec^2 = 10^-6.4,
    # i.e. per pixel of p arcsec, 10^-6.4 p^2 at r = 60 / p pixels (any p)
    p = 0.5
    r = int(60 / p)
    assert k[c, c + r] / p ** 2 == pytest.approx(10 ** (-0.4 * 16.0), rel=1e-12)
    assert k[c, c + 199] == 0 or k[c, c + 199] < k[c, c + 170]
    assert k[c, c] == pytest.approx(1 - 2 * np.pi * 3600 * 10 ** -6.4 * np.log(200), abs=0.01)
    img = np.zeros((601, 601))
    img[300, 300] = 1.0
    out = apply_aureole(img, k)
    assert out.sum() == pytest.approx(1.0)
    np.testing.assert_allclose(out[100:501, 100:501], k, atol=1e-15)


def test_same_seed_same_image_and_truth():
    cfg = replace(SMALL, star_density=5e5)
    cat = catalogue()
    a = simulate(cat, cfg, seed=4)
    b = simulate(cat, cfg, seed=4)
    c = simulate(cat, cfg, seed=5)
    assert np.array_equal(a.image, b.image)
    assert np.array_equal(a.truth, b.truth)
    assert not np.array_equal(a.image, c.image)
    assert a.image.dtype == np.float32 and a.image.shape == (140, 160)
    assert a.nstars > 0 and a.ngals == 30
    # the catalogue's ids, positions, fluxes come through; stars are numbered after
    gal = a.truth[~a.truth["is_star"]]
    np.testing.assert_array_equal(gal["id"], cat["id"])
    np.testing.assert_allclose(gal["x"], cat["x"])
    np.testing.assert_allclose(gal["flux"], 10 ** (0.4 * (32.6 - cat["mag"])))
    assert a.truth["id"][a.truth["is_star"]].min() >= 131


def test_noise_free_image_holds_the_flux():
    cfg = replace(SMALL, noise="none", add_sky=False, aureole_radius=60, nx=300, ny=300)
    cat = catalogue(8, nx=300, ny=300)
    cat["x"] = np.clip(cat["x"], 120, 180)   # far from the edges
    cat["y"] = np.clip(cat["y"], 120, 180)
    sim = simulate(cat, cfg, seed=1)
    assert sim.image.sum() == pytest.approx(sim.truth["flux"].sum(), rel=2e-3)
    # saturation clip
    sat = simulate(cat, replace(cfg, saturate=50.0), seed=1)
    assert sat.image.max() == pytest.approx(50.0)


def test_gaussian_mode_end_to_end():
    """configs/gaussian.yaml: Gaussian galaxy x Gaussian PSF = analytic
    Gaussian; Gaussian noise of sigma 13 on a sky-subtracted image."""
    import os

    from ksb.cli.skymaker import sky_config
    here = os.path.dirname(os.path.abspath(__file__))
    cfg = sky_config(os.path.join(here, "..", "configs", "gaussian.yaml"))
    cfg = replace(cfg, nx=201, ny=201, star_density=0.0)
    t = np.zeros(1, dtype=[(c, "f8") for c in ("x", "y", "mag", "bt", "bulge_re", "bulge_q",
                                               "bulge_pa", "disk_h", "disk_q", "disk_pa")])
    t[0] = (101.3, 100.8, 20.0, 0.2, 0.3, 0.9, 10.0, 0.8, 0.5, 30.0)
    clean = simulate(t, replace(cfg, noise="none"), seed=1).image.astype(float)
    a, b = 0.8 / 0.2, 0.4 / 0.2              # the disk dominates: a, b in pixels
    cov = q_cov(a, b, 30.0) + np.eye(2) * (2.012 ** 2 / 2 + 1 / 12)
    yy, xx = np.mgrid[:201, :201] + 1.0
    f = clean.sum()
    assert f == pytest.approx(10 ** (0.4 * (32.6 - 20.0)), rel=1e-6)
    cx, cy = (clean * xx).sum() / f, (clean * yy).sum() / f
    assert cx == pytest.approx(101.3, abs=1e-6) and cy == pytest.approx(100.8, abs=1e-6)
    qxx = (clean * (xx - cx) ** 2).sum() / f
    qxy = (clean * (xx - cx) * (yy - cy)).sum() / f
    assert qxx == pytest.approx(cov[0, 0], rel=1e-5) and qxy == pytest.approx(cov[0, 1],
                                                                            rel=1e-5)
    noisy = simulate(t, cfg, seed=1).image.astype(float)
    resid = (noisy - clean)[:60]
    assert resid.std() == pytest.approx(13.0, rel=0.02) and abs(resid.mean()) < 0.2


def q_cov(a, b, pa_deg):
    """Covariance of exp(-x'^2/a^2 - y'^2/b^2): diag(a^2, b^2) / 2, rotated."""
    c, s = np.cos(np.radians(pa_deg)), np.sin(np.radians(pa_deg))
    rot = np.array([[c, -s], [s, c]])
    return rot @ np.diag([a * a, b * b]) @ rot.T / 2


def test_config_from_option_values():
    cfg = SkyConfig.from_values({"psf.coma_x": [0.3], "psf.ast_0": [0.0, 0.5, 0.0],
                                 "psf.defocus": (0.0,), "psf.arm_width": 30.0,
                                 "stars.density": 10.0, "aureole.radius": 0, "pixscale": 0.2,
                                 "psf.seeing": 0.9, "truth": "not mine"})
    assert cfg.psf.aberrations == {"coma_x": (0.3,), "ast_0": (0.0, 0.5, 0.0)}
    assert cfg.psf.pupil.arm_width == 30.0          # mm, as on the command line
    assert cfg.star_density == 10.0 and cfg.margin == 0 and cfg.pixscale == 0.2
    assert cfg.psf.seeing == 0.9 and cfg.psf.varies
    assert SkyConfig.from_values(cfg.values()) == cfg
    from ksb.errors import ConfigError
    with pytest.raises(ConfigError, match="defocus: needs 1 or 3 values"):
        SkyConfig.from_values({"psf.defocus": [0.1, 0.2]})


def test_psf_fwhm_keyword():
    from ksb.sim.psf import PSFModel
    from ksb.sim.skymaker import psf_fwhm
    for a, b in ((3.0, 3.0), (3.0, 1.5)):
        img = PSFModel(PSFConfig(model="gaussian", gauss_a=a, gauss_b=b, pixel=False), 0.2,
                       (100, 100)).image(49)
        # exp(-x^2/a^2 - y^2/b^2): half maximum on the ellipse of semi-axes a, b sqrt(ln 2)
        assert psf_fwhm(img, 0.2) == pytest.approx(0.2 * 2 * np.sqrt(a * b * np.log(2)),
                                                   rel=0.01)
