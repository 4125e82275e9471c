"""ksb-findpeaks' deblending (--deblend merge) and the benchmark's reselect()."""

import dataclasses

import numpy as np
import pytest

from ksb.detect import FindConfig, detect, reselect
from ksb.errors import KsbValueError
from ksb.testing.galsim_fields import draw, match, psf


def pair_field(sep, flux_ratio, seed, n=128, sigma=10.0):
    """Two exponential galaxies ``sep`` px apart under the Moffat PSF, sky 1000."""
    import galsim

    rng = np.random.default_rng(seed)
    img = np.zeros((n, n))
    c = n / 2 + rng.uniform(-0.5, 0.5, 2)
    xa, ya = c[0] - sep / 2, c[1]
    xb, yb = c[0] + sep / 2, c[1]
    for x, y, flux in ((xa, ya, 20000.0), (xb, yb, 20000.0 * flux_ratio)):
        gal = galsim.Convolve(galsim.Exponential(half_light_radius=1.5, flux=flux), psf())
        draw(img, gal, x, y)
    img += 1000.0 + rng.normal(0.0, sigma, img.shape)
    return img, np.array([xa + 1, xb + 1]), np.array([ya + 1, yb + 1])


@pytest.mark.parametrize("sep, ratio", [(5.0, 1.0), (6.0, 0.5), (7.0, 0.3)])
def test_a_merged_pair_is_two_objects(sep, ratio):
    found = {"merge": 0, "none": 0}
    for seed in range(4):
        img, tx, ty = pair_field(sep, ratio, seed)
        for mode in found:
            p = detect(img, FindConfig(deblend=mode)).peaks
            _, hit = match(p["x"], p["y"], tx, ty, 1.5)
            found[mode] += int(hit.sum())
    assert found["merge"] == 8  # both galaxies, every time
    assert found["none"] < found["merge"]  # IMCAT's rule loses one or puts it between


def test_an_isolated_galaxy_is_one_object():
    for seed in range(4):
        img, tx, ty = pair_field(0.0, 0.0, seed)
        p = detect(img, FindConfig()).peaks
        near = np.hypot(p["x"] - tx[0], p["y"] - ty[0]) < 8
        assert near.sum() == 1


def test_pure_noise_gains_no_false_detections():
    rng = np.random.default_rng(3)
    img = rng.normal(0.0, 5.0, (512, 512))
    counts = {mode: len(detect(img, FindConfig(deblend=mode, nu_min=3.5)).peaks)
              for mode in ("merge", "none")}
    assert counts["merge"] <= counts["none"] + 1


def test_reselect_is_detect_with_that_config():
    img, _, _ = pair_field(6.0, 0.5, 1, n=160)
    low = FindConfig(nu_min=3.0, nu_floor=2.0)
    det = detect(img, low, keep=True)
    for nu_min, mode in ((3.0, "merge"), (4.5, "none"), (6.0, "merge")):
        cfg = dataclasses.replace(low, nu_min=nu_min, deblend=mode)
        direct = detect(img, cfg).peaks
        again = reselect(det, cfg)
        assert direct.dtype == again.dtype
        for name in direct.dtype.names:
            np.testing.assert_array_equal(direct[name], again[name])
    with pytest.raises(KsbValueError):
        reselect(detect(img, low), low)
