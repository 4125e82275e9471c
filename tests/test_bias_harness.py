"""make bias's arithmetic: m, c and alpha from its +-g and +-e_psf pairs.

The chain is replaced by a field whose estimates are known: g_meas =
(1 + m) g + c + alpha e_psf + n, with n the same for the two fields of a
pair (the same galaxies and noise, as the harness renders them) and
different between pairs, so that the pairs' m, c and alpha are exact.
"""

import json

import numpy as np
import pytest

from ksb.bench import bias

TRUE = {"tensor": (0.05, -0.03, 0.002, -0.001, 0.1),
        "metacal": (0.001, 0.002, 0.0003, 0.0004, -0.02)}  # m1, m2, c1, c2, alpha


@pytest.fixture
def fields(monkeypatch):
    """The fields run: a list of (workdir, seed) per call of the fake chain."""
    monkeypatch.setattr(bias, "psf_family", lambda name, n, e_psf=(0.0, 0.0): ("psf", e_psf))
    calls = []

    def run_field(workdir, spec, args):
        calls.append((workdir, spec.seed))
        e = np.array(spec.psf[1])
        n = np.random.default_rng(spec.seed).normal(0, 0.01, 2)  # a pair's own noise
        out = {}
        for est, (m1, m2, c1, c2, alpha) in TRUE.items():
            g = (1 + np.array([m1, m2])) * [spec.g1, spec.g2] + [c1, c2] + alpha * e + n
            k1, k2 = bias.ESTIMATORS[est]
            out[est] = {k1: g[0], k2: g[1], "ngal": 100}
        return out
    monkeypatch.setattr(bias, "run_field", run_field)
    return calls


def run(tmp_path, *extra, name="bias.json"):
    out = tmp_path / name
    rc = bias.main(["--psf", "round", "--estimators", "tensor", "metacal", "--workdir",
                    str(tmp_path / "work"), "--json", str(out), *extra])
    return rc, (json.loads(out.read_text())["results"]["round"] if rc == 0 else None)


def test_m_c_and_alpha_from_the_pairs(fields, tmp_path, capsys):
    rc, res = run(tmp_path, "--pairs", "3", "--alpha", "0.05", "--alpha-pairs", "2")
    assert rc == 0
    for est, (m1, m2, c1, c2, alpha) in TRUE.items():
        r = res[est]
        assert [r["m1"], r["m2"]] == pytest.approx([m1, m2], abs=1e-12)
        # c: the pairs' noise does not cancel in (g+ + g-) / 2
        assert [r["c1"], r["c2"]] == pytest.approx([c1, c2], abs=0.02)
        assert [r["alpha1"], r["alpha2"]] == pytest.approx([alpha, alpha], abs=1e-12)
        assert r["pairs"] == 3 and r["alpha_pairs"] == 2
    text = capsys.readouterr().out
    assert "pairs x 3, +-e_psf = 0.05 pairs x 2," in text and "round    tensor" in text and "+0.100+-" in text


def test_alpha_pairs_alone(fields, tmp_path, capsys):
    """--pairs 0: no +-g pairs, only the PSF leakage."""
    assert run(tmp_path, "--pairs", "0", "--alpha", "0.1", "--alpha-pairs", "2")[0] == 0
    line = [r for r in capsys.readouterr().out.splitlines() if r.startswith("round    metacal ")]
    assert line and "-0.020+-" in line[0] and "+nan" in line[0]  # alpha, and m not measured


def test_shards_combine_to_the_whole_run(fields, tmp_path):
    """Pairs 0-1 and 2-3 run apart (two tasks of a job array) and combined give
    the run of pairs 0-3, bit for bit; a rerun runs no field again."""
    pairs = ["--alpha", "0.05", "--alpha-pairs"]
    _, whole = run(tmp_path / "a", "--pairs", "4", *pairs, "4")
    n_whole = len(fields)
    assert run(tmp_path, "--pairs", "2", *pairs, "2")[0] == 0
    assert run(tmp_path, "--pairs", "2", "--first-pair", "2", *pairs, "2")[0] == 0
    assert len(fields) == 2 * n_whole
    # the same pairs, seed for seed
    assert sorted(s for w, s in fields[n_whole:]) == sorted(s for w, s in fields[:n_whole])
    rc, combined = run(tmp_path, "--combine", "--alpha", "0.05", name="c.json")
    assert rc == 0 and len(fields) == 2 * n_whole
    assert combined == whole
    assert run(tmp_path, "--pairs", "4", *pairs, "4")[1] == whole
    assert len(fields) == 2 * n_whole  # every pair's record reused


def test_pairs_of_other_settings_are_refused(fields, tmp_path, capsys):
    assert run(tmp_path, "--pairs", "1")[0] == 0
    capsys.readouterr()
    assert run(tmp_path, "--pairs", "1", "--noise", "2")[0] == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("bias: error: ") and "(noise)" in err[0]
    assert "use another --workdir" in err[0]


def test_the_real_chain_records_its_pairs(tmp_path, capsys, monkeypatch):
    """One small +-g pair through the whole chain (GalSim fields, ksb-findpeaks ..
    ksb-shear, ksb-metacal): its record holds both fields' estimates, and a
    second run takes them from it without rendering anything."""
    argv = ["--psf", "round", "--n", "512", "--npairs", "40", "--nstars", "40", "--nsat", "0",
            "--layout", "grid", "--cell", "32", "--pairs", "1", "--estimators", "tensor",
            "metacal", "--workdir", str(tmp_path / "work")]
    assert bias.main(argv) == 0
    first = capsys.readouterr().out
    rec = json.loads((tmp_path / "work" / "pairs" / "round_g0.json").read_text())
    for est in ("tensor", "metacal"):
        (gp1, gp2, n1), (gm1, gm2, n2) = rec["+"][est], rec["-"][est]
        assert n1 > 50 and n2 > 50
        assert gp1 > gm1 and gp2 > gm2  # +g reads higher than -g: the shear is seen
    def no_field(*args):
        raise AssertionError("a recorded pair was run again")
    monkeypatch.setattr(bias, "run_field", no_field)
    assert bias.main(argv) == 0
    assert capsys.readouterr().out.splitlines()[:-1] == first.splitlines()[:-1]  # but "total"


def test_jitter_isolates_the_grid_and_keeps_the_galaxies():
    """--jitter 0.5: every object within half a pixel of its cell's centre, so
    no neighbour is closer than a cell less a pixel (the default jitter lets
    them come within 12 px); the galaxies themselves are the same."""
    from scipy.spatial import cKDTree

    from ksb.testing import galsim_shear_fields as gf

    base = dict(n=320, npairs=20, nstars=10, cell=26, seed=5, noise=4.0)
    _, _, near = gf.render(gf.FieldSpec(**base))
    _, _, iso = gf.render(gf.FieldSpec(**base, jitter=0.5))
    for name in ("mag", "flux", "hlr", "pair", "is_star"):
        np.testing.assert_array_equal(near[name], iso[name])
    xy = np.column_stack([iso["x"], iso["y"]])
    assert np.all(np.abs((xy - 0.5) % 26 - 13) <= 0.5)
    d_iso = cKDTree(xy).query(xy, k=2)[0][:, 1]
    d_near = cKDTree(np.column_stack([near["x"], near["y"]])).query(
        np.column_stack([near["x"], near["y"]]), k=2)[0][:, 1]
    assert d_iso.min() >= 25.0 and d_near.min() < 20.0


def test_a_bright_stars_stamp_ends_below_a_tenth_of_the_noise():
    """GalSim's own stamp of a bright star ends in a step of 3e-6 of its flux
    (0.3 ADU for a 17.5 mag star), a square ring that a field of 0.05 ADU
    noise shows at 6 sigma; the harness widens the stamp until the step is
    below a tenth of the noise: the star equals one drawn on the whole image."""
    import galsim

    from ksb.testing import galsim_shear_fields as gf

    n, flux, edge = 192, 1e5, 0.005
    psf = gf.kolmogorov()
    whole = psf.withFlux(flux).drawImage(galsim.ImageF(n, n, scale=0.2),
                                         center=galsim.PositionD(96.3, 95.8)).array
    out = {}
    for key, limit in (("galsim", None), ("harness", edge)):
        full = galsim.ImageF(n, n, scale=0.2)
        gf._draw(full, psf.withFlux(flux), 96.3, 95.8, limit)
        out[key] = np.abs(full.array - whole).max()
    assert out["galsim"] > 20 * edge          # the step GalSim leaves
    assert out["harness"] < edge


def test_fixnoise_is_drawn_from_the_pairs_seed(tmp_path, monkeypatch):
    """ksb-metacal's noise image (fixnoise) is the pair's: the same in its +g and
    -g fields, where it cancels in m, and another in every pair (one common to
    all pairs left c1 = +4e-4 on noise-free fields, from that one noise)."""
    import argparse

    from ksb.cli import metacal as metacal_cli

    seeds = []

    def fake_tool(main, argv):
        if main is metacal_cli.main:
            seeds.append(int(argv[argv.index("--seed") + 1]))
            return 0, ""
        return 0, json.dumps({"g1": 0.0, "g2": 0.0, "ngal": 1})

    monkeypatch.setattr(bias.chain, "run_chain",
                        lambda d, spec, **kw: {"paths": {"image": "i", "shapes": "s",
                                                         "psf": "p"}})
    monkeypatch.setattr(bias.chain, "run_tool", fake_tool)
    args = argparse.Namespace(truth_peaks=False, shear_args="", metacal_args="", calib_args="",
                              estimators=["metacal"], keep=True, g=[0.02, 0.02], alpha=0.0,
                              seed=1, workdir=str(tmp_path))
    for k in (0, 1):
        for sign in (+1, -1):
            spec = bias.gf.FieldSpec(seed=args.seed + 1000 * k, g1=0.02 * sign)
            bias.run_field(str(tmp_path / f"{k}{sign}"), spec, args)
    assert seeds[0] == seeds[1] and seeds[2] == seeds[3] and seeds[0] != seeds[2]
