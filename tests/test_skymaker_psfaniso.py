"""The eight PSFs of the paper (configs/psf/psfN.yaml) against their table 2.

Each config is loaded as ksb-skymaker loads it; noise-free stars are
simulated with it and measured with ksb-measure's kernel at their rg (the
Mexican-hat scale of ksb-findpeaks, :mod:`ksb.experiments.psfcheck`); the mean raw
(chi_1, chi_2) must match the paper's table within 0.02 per component.
"""

import os

import pytest

from ksb.cli.skymaker import sky_config as load
from ksb.experiments.psfcheck import star_anisotropy
from ksb.paper import PSF_ANISOTROPY

HERE = os.path.dirname(os.path.abspath(__file__))
CONFIGS = os.path.join(HERE, "..", "configs")

#: Erben et al. (2001), table 2
TABLE = PSF_ANISOTROPY


@pytest.mark.parametrize("k", sorted(TABLE))
def test_paper_psf_anisotropy(k):
    cfg = load(os.path.join(CONFIGS, "psf", f"psf{k}.yaml"))
    res = star_anisotropy(cfg, nside=2)
    e1, e2 = TABLE[k]
    assert (res["flags"] == 0).all()
    assert res["e1"] == pytest.approx(e1, abs=0.02)
    assert res["e2"] == pytest.approx(e2, abs=0.02)
    # not zero by accident: the anisotropic ones are anisotropic
    if k in (5, 6, 7):
        assert abs(res["e1"]) + abs(res["e2"]) > 0.05


def test_other_configs_load():
    d = load(os.path.join(CONFIGS, "skymaker.yaml"))
    assert (d.nx, d.pixscale, d.magzp, d.gain, d.sky_mag) == (2048, 0.206, 32.6, 36.0, 19.9)
    assert (d.psf.seeing, d.psf.pupil.m1, d.psf.pupil.m2, d.psf.pupil.arms) == (0.7, 3.5, 1.0, 4)
    g = load(os.path.join(CONFIGS, "gaussian.yaml"))
    assert g.psf.model == "gaussian" and g.galaxy_model == "gaussian"
    assert g.psf.gauss_a == 2.012 and g.noise_sigma == 13.0 and g.margin == 0
