"""The simulator's errors: library raises are KsbValueError (also ValueError)
naming the parameter, and the CLIs turn them into one line and exit 2.

One case per raise site of ksb/sim/ (issue 10, item 2), and the options of
ksb-stuff and ksb-skymaker declared once, on the config dataclasses (item 1).
"""

import dataclasses
import types

import numpy as np
import pytest

from ksb.cli import skymaker as cli_skymaker
from ksb.cli import stuff as cli_stuff
from ksb.errors import ConfigError, KsbValueError
from ksb.sim.cosmology import Cosmology
from ksb.sim.kcorrection import KTable
from ksb.sim.noise import add_noise
from ksb.sim.optics import TERMS, Pupil
from ksb.sim.psf import Aberrations, PSFConfig, PSFModel
from ksb.sim.render import Renderer, Sources
from ksb.sim.shear import shear_matrix
from ksb.sim.skylist import format_skymaker_list
from ksb.sim.skymaker import SkyConfig
from ksb.sim.stuff import StuffConfig, make_catalogue

GAUSS_PSF = PSFModel(PSFConfig(model="gaussian"), 0.2, (10, 10))


def _cosmology():
    Cosmology(zmax=1.0, nz=101).comoving_distance(2.0)


def _ktable():
    # a K-band reference (A_K / A_V ~ 0.1): 5 mag of extinction there is more
    # than the A_V grid reaches
    ref = types.SimpleNamespace(wave=np.linspace(2000.0, 2400.0, 41), weights=np.ones(41))
    KTable(lambda w: np.ones_like(w), None, ref, [0.0], [0.0, 5.0], igm=False)


def _noise():
    add_noise(np.zeros((2, 2)), 1.0, 1.0, 0.0, np.random.default_rng(1), model="white")


def _psf_stamp():
    GAUSS_PSF.image(64)


def _render():
    none = Sources(x=np.zeros(0), y=np.zeros(0), flux=np.zeros(0), kind=np.zeros(0, np.int8))
    Renderer(GAUSS_PSF, 1.0).render(none, np.zeros((8, 8))[:, ::2])


def _skylist():
    format_skymaker_list(np.array([(300, 1.0, 1.0, 20.0)], dtype=[
        ("code", "i4"), ("x", "f8"), ("y", "f8"), ("mag", "f8")]))


LIBRARY = [
    (_cosmology, KsbValueError, "z: outside the tabulated range"),
    (_ktable, KsbValueError, "dm: more internal extinction"),
    (_noise, KsbValueError, "model: unknown noise model 'white'"),
    (_psf_stamp, KsbValueError, "n: a PSF stamp size must be odd"),
    (_render, KsbValueError, "out: the output array must be 2-D with contiguous rows"),
    (lambda: shear_matrix(0.8, 0.7), KsbValueError, "g1, g2: |g| = 1.06 must be below 1"),
    (lambda: make_catalogue(StuffConfig(nx=10, ny=10), None, g1=1.0), KsbValueError,
     "g1, g2: |g| = 1 must be below 1"),
    (_skylist, KsbValueError, "code: cannot write object code 300"),
    (lambda: StuffConfig(bt=(1.0, 0.5)), ConfigError, "bt: 2 entries for 6 galaxy types"),
    (lambda: StuffConfig(lf_alpha=(-1.0,)), ConfigError, "lf.alpha: 1 entry for 6"),
    (lambda: StuffConfig(mag_limits=(28.0, 16.0)), ConfigError,
     "mag_limits: must be two increasing magnitudes"),
    (lambda: StuffConfig(lf_mag_limits=(-13.0, -27.0)), ConfigError,
     "lf.mag_limits: must be two increasing magnitudes"),
    (lambda: SkyConfig(star_bright=25.0), ConfigError,
     "stars.faint: must be fainter than stars.bright"),
    (lambda: Aberrations(defocus=(0.1, 0.2)), ConfigError, "defocus: needs 1 or 3 values"),
]


@pytest.mark.parametrize("call, kind, message", LIBRARY)
def test_library_errors_are_value_errors_naming_the_parameter(call, kind, message):
    with pytest.raises(ValueError) as info:
        call()
    assert isinstance(info.value, kind)
    assert str(info.value).startswith(message)


CLI = [
    (cli_stuff, ["--g1", "0.8", "--g2", "0.7"], "g1, g2: |g| = 1.06 must be below 1"),
    (cli_stuff, ["--bt", "1,0.5"], "bt: 2 entries for 6 galaxy types (hubble_t)"),
    # the configs' own checks run before the work and name the flag
    (cli_stuff, ["--sed-bulge", "E,E"], "--sed-bulge: 2 entries for 6"),
    (cli_stuff, ["--mag-limits", "28,16"], "--mag-limits: must be two increasing"),
    (cli_stuff, ["--mag-limits", "16,20,28"], "mag_limits: needs 2 values, not 3"),
    (cli_stuff, ["--lf-mag-limits", "-13,-27"], "--lf-mag-limits: must be two increasing"),
    (cli_skymaker, ["--stars-faint", "14"], "--stars-faint: must be fainter than stars.bright"),
    (cli_skymaker, ["--psf-defocus", "0.1,0.2"], "psf.defocus: needs 1 or 3 values"),
    (cli_skymaker, ["--psf-arms", "-1"], "psf.arms: -1 is below the minimum 0"),
]


@pytest.mark.parametrize("tool, args, message", CLI)
def test_cli_one_line_exit_2_no_output(tmp_path, capsys, tool, args, message):
    out = tmp_path / "out.fits"
    inputs = []
    if tool is cli_skymaker:
        cat = tmp_path / "one.list"
        cat.write_text("100 5 5 20\n")
        inputs = [str(cat)]
    assert tool.main(inputs + ["-o", str(out), "-q"] + args) == 2
    err = capsys.readouterr().err
    assert err.startswith(f"{tool.TOOL.name}: error: ") and message in err
    assert len(err.strip().splitlines()) == 1
    assert not out.exists()


def test_skymaker_options_are_declared_once_on_the_configs():
    """SkyConfig (with PSFConfig, Pupil and Aberrations nested) holds every
    option of ksb-skymaker except the run's own outputs and seed."""
    names = [o.name for o in cli_skymaker.TOOL.options]
    sky = [o.name for o in SkyConfig.options()]
    assert names == sky + ["truth", "psf_out", "seed"]
    assert [f"psf.{f.name}" for f in dataclasses.fields(Pupil)] == [
        "psf.m1", "psf.m2", "psf.arms", "psf.arm_width", "psf.arm_angle"]
    assert [f.name for f in dataclasses.fields(Aberrations)] == list(TERMS)
    assert {"stars.density", "aureole.radius", "psf.seeing", "psf.quad_22"} <= set(sky)
    width = {o.name: o for o in SkyConfig.options()}["psf.arm_width"]
    assert (width.unit, width.default) == ("mm", 20.0)


def test_aberrations_give_the_optics_the_nonzero_terms():
    ab = Aberrations(defocus=(0.3,), ast_0=(0.0, 0.5, 0.0), coma_x=(0.0, 0.0, 0.0))
    assert ab.terms() == {"defocus": (0.3,), "ast_0": (0.0, 0.5, 0.0)}
    cfg = PSFConfig(d80=ab)
    assert cfg.aberrations == ab.terms() and cfg.varies
    assert PSFConfig().aberrations == {} and not PSFConfig().varies
