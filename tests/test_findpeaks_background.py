"""Background mesh: smooth sky and robust noise from images with objects."""

import numpy as np
import pytest

from ksb import background as bkg
from ksb.sky import clipped_stats


def _sky(shape):
    ny, nx = shape
    yy, xx = np.mgrid[0:ny, 0:nx]
    return 500.0 + 0.02 * xx - 0.015 * yy + 8.0 * np.sin(xx / 300.0) * np.cos(yy / 250.0)


def test_smooth_sky_and_sigma_recovered():
    rng = np.random.default_rng(0)
    shape = (700, 900)
    sky = _sky(shape)
    img = sky + rng.normal(0, 10.0, shape)
    b = bkg.estimate(img)
    assert b.level.shape == shape
    assert b.sigma == pytest.approx(10.0, rel=0.02)
    resid = b.level - sky
    assert np.abs(resid).mean() < 0.05 * 10.0
    assert np.abs(resid[32:-32, 32:-32]).max() < 0.2 * 10.0
    assert np.abs(resid).max() < 0.3 * 10.0  # the half cell at the borders


def test_objects_do_not_bias_the_sky():
    """Sparse bright objects: the clipped mode sits on the sky, not the mean."""
    rng = np.random.default_rng(1)
    n = 512
    img = 100.0 + rng.normal(0, 5.0, (n, n))
    yy, xx = np.mgrid[0:n, 0:n]
    for x0, y0 in rng.uniform(10, n - 10, (150, 2)):
        img += 3000 * np.exp(-((xx - x0) ** 2 + (yy - y0) ** 2) / (2 * 2.0**2))
    b = bkg.estimate(img)
    assert np.median(b.level) == pytest.approx(100.0, abs=0.3)
    assert img.mean() > 100.0 + 3.0  # the plain mean would be far off
    assert b.sigma == pytest.approx(5.0, rel=0.05)


def test_nan_and_masked_regions_are_bridged():
    rng = np.random.default_rng(2)
    shape = (400, 400)
    sky = _sky(shape)
    img = sky + rng.normal(0, 4.0, shape)
    img[100:260, 120:300] = np.nan  # several whole cells
    mask = np.zeros(shape, bool)
    mask[:, :70] = True
    img[:, :70] = 1e6  # garbage under the mask
    b = bkg.estimate(img, mask=mask)
    assert np.isfinite(b.level).all()
    assert np.isnan(b.mesh_sigma).any()
    good = ~mask & np.isfinite(img)
    assert np.abs(b.level - sky)[good].max() < 0.5 * 4.0
    # inside the hole the filled cells continue their neighbours
    assert np.abs(b.level - sky)[~mask].max() < 1.5 * 4.0
    assert b.sigma == pytest.approx(4.0, rel=0.05)


def test_mesh_values_are_clipped_stats_of_the_cells():
    """The per-cell level before filtering is ksb.sky.clipped_stats of the
    cell's subsampled pixels (the reference implementation)."""
    rng = np.random.default_rng(3)
    img = rng.normal(50, 3, (128, 192))
    b = bkg.estimate(img, mesh=64, filter_size=1, step=2)
    cell = img[64:128:2, 64:128:2].astype(np.float32).ravel()
    level, sigma, _ = clipped_stats(cell[None, :])
    assert b.mesh_level[1, 1] == pytest.approx(level[0], rel=1e-6)
    assert b.mesh_sigma[1, 1] == pytest.approx(sigma[0], rel=1e-6)


def test_constant_shift_is_equivariant():
    rng = np.random.default_rng(4)
    img = _sky((300, 300)) + rng.normal(0, 3, (300, 300))
    a = bkg.estimate(img)
    b = bkg.estimate(img + 1234.5)
    assert np.allclose(b.level - a.level, 1234.5, atol=1e-3)
    assert b.sigma == pytest.approx(a.sigma, rel=1e-4)


@pytest.mark.parametrize("ncell", [1, 2, 3, 4, 7])
def test_spline_matrix_reproduces_lines(ncell):
    centres = 32.0 + 64.0 * np.arange(ncell)
    a = bkg.spline_matrix(centres, 64 * ncell)
    pix = np.arange(64 * ncell)
    assert np.allclose(a @ np.ones(ncell), 1.0)
    if ncell > 1:
        assert np.allclose(a @ (3.0 + 0.5 * centres), 3.0 + 0.5 * pix)
        assert np.allclose(a[centres.astype(int)], np.eye(ncell))  # interpolating


def test_small_and_constant_images():
    b = bkg.estimate(np.full((10, 13), 7.0))
    assert np.allclose(b.level, 7.0)
    assert b.sigma == 0.0
    b = bkg.estimate(np.random.default_rng(5).normal(0, 1, (9, 300)))
    assert b.level.shape == (9, 300)
    with pytest.raises(ValueError):
        bkg.estimate(np.full((20, 20), np.nan))
    with pytest.raises(ValueError):
        bkg.estimate(np.zeros(10))
