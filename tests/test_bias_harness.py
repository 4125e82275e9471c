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
def fake_chain(monkeypatch):
    monkeypatch.setattr(bias, "psf_family", lambda name, n, e_psf=(0.0, 0.0): ("psf", e_psf))

    def run_field(workdir, spec, args):
        e = np.array(spec.psf[1])
        n = np.random.default_rng(spec.seed).normal(0, 0.01, 2)  # a pair's own noise
        out = {}
        for est, (m1, m2, c1, c2, alpha) in TRUE.items():
            g = (1 + np.array([m1, m2])) * [spec.g1, spec.g2] + [c1, c2] + alpha * e + n
            k1, k2 = bias.ESTIMATORS[est]
            out[est] = {k1: g[0], k2: g[1], "ngal": 100}
        return out
    monkeypatch.setattr(bias, "run_field", run_field)


def args(*extra):
    return ["--psf", "round", "--estimators", "tensor", "metacal", "--workdir", "unused",
            *extra]


def test_m_c_and_alpha_from_the_pairs(fake_chain, tmp_path, capsys):
    out = tmp_path / "bias.json"
    assert bias.main(args("--pairs", "3", "--alpha", "0.05", "--alpha-pairs", "2",
                          "--json", str(out))) == 0
    res = json.loads(out.read_text())["results"]["round"]
    for est, (m1, m2, c1, c2, alpha) in TRUE.items():
        r = res[est]
        assert [r["m1"], r["m2"]] == pytest.approx([m1, m2], abs=1e-12)
        # c: the pairs' noise does not cancel in (g+ + g-) / 2
        assert [r["c1"], r["c2"]] == pytest.approx([c1, c2], abs=0.02)
        assert [r["alpha1"], r["alpha2"]] == pytest.approx([alpha, alpha], abs=1e-12)
        assert r["m1_err"] > 0 or m1 == m2  # errors from three pairs
    text = capsys.readouterr().out
    assert "round    tensor" in text and "+0.100+-" in text


def test_alpha_pairs_alone(fake_chain, capsys):
    """--pairs 0: no +-g pairs, only the PSF leakage."""
    assert bias.main(args("--pairs", "0", "--alpha", "0.1", "--alpha-pairs", "2")) == 0
    line = [r for r in capsys.readouterr().out.splitlines() if r.startswith("round    metacal ")]
    assert line and "-0.020+-" in line[0] and "+nan" in line[0]  # alpha, and m not measured
