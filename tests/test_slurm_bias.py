"""make slurm-bias: the shear-bias harness as a Slurm job array of shards.

First without Slurm: which shards a submission runs (those with a pair not
recorded), the task lines, the make variables, the table job after the
shards, refused arguments (dry runs).  Then against a real one-node Slurm
(tests/conftest.py): three shards of one pair and the table job, whose
table equals the one make bias gives locally for the same three pairs; a
pair's record removed, the submission made again runs that shard alone.
"""

import json
import os
import shlex
import subprocess
import time

import pytest

from ksb.cli import slurmbias
from ksb.errors import InputError
from ksb.experiments import slurm

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))

#: a pair in a few seconds: small isolated fields, the paper's estimators
TINY = ("--psf round --estimators tensor scalar --n 384 --npairs 12 --nstars 20 --nsat 0 "
        "--layout grid --cell 40 --shear-args \"--snr-min 2\"")


def _record(workdir, name, kind, k):
    d = workdir / "pairs"
    d.mkdir(parents=True, exist_ok=True)
    (d / f"{name}_{kind}{k}.json").write_text("{}\n")


def test_plan_runs_the_shards_with_a_pair_not_recorded(tmp_path):
    words = shlex.split("--psf round optics")
    _record(tmp_path, "round", "g", 2)
    _record(tmp_path, "round", "g", 3)
    _record(tmp_path, "optics", "g", 2)
    # shard 1 (pairs 2, 3) lacks optics' pair 3
    assert slurmbias.plan(str(tmp_path), words, 3, 2) == [0, 2, 4]
    _record(tmp_path, "optics", "g", 3)
    assert slurmbias.plan(str(tmp_path), words, 3, 2) == [0, 4]
    assert slurmbias.plan(str(tmp_path), words, 3, 2, everything=True) == [0, 2, 4]
    # with --alpha a shard makes its alpha pairs too
    alpha = words + ["--alpha", "0.1", "--alpha-pairs", "1"]
    assert slurmbias.plan(str(tmp_path), alpha, 3, 2) == [0, 2, 4]
    _record(tmp_path, "round", "a", 2)
    _record(tmp_path, "optics", "a", 2)
    assert slurmbias.plan(str(tmp_path), alpha, 3, 2) == [0, 4]
    with pytest.raises(InputError, match="not the harness's options"):
        slurmbias.plan(str(tmp_path), ["--psf", "round", "--noise"], 1, 1)
    with pytest.raises(InputError, match="table job"):
        slurmbias.plan(str(tmp_path), ["--combine"], 1, 1)


def _opt(argv, name):
    return [a.split("=", 1)[1] for a in argv if a.startswith(f"--{name}=")]


def test_dry_run_shards_then_the_table(tmp_path, capsys):
    status = slurmbias.main([str(tmp_path), "--shards", "5", "--shard", "4", "--max-array",
                             "3", "--bias-args", TINY, "--make-vars", "VENV=/opt/venv",
                             "--sbatch-args", "--time=60", "--dry-run"])
    assert status == 0
    out = capsys.readouterr().out.splitlines()
    jobs = [line.split() for line in out if line.split()[0] in ("shard", "table")]
    assert [(r, n) for r, _, n in jobs] == [("shard", "3"), ("shard", "2"), ("table", "1")]
    cmds = [shlex.split(line) for line in out if line.startswith("sbatch")]
    ids = [j for _, j, _ in jobs]
    assert _opt(cmds[0], "array") == ["0-2"] and _opt(cmds[1], "array") == ["0-1"]
    assert _opt(cmds[2], "dependency") == [f"afterany:{ids[0]}:{ids[1]}"]
    sub = tmp_path / "slurm" / "1"
    assert (sub / "shards.txt").read_text().splitlines() == [
        f"bias BIAS_FIRST={4 * j} BIAS_COUNT=4" for j in range(5)]
    assert (sub / "table.txt").read_text() == "bias BIAS_COMBINE=1\n"
    for c in cmds:
        assert "--time=60" in c
        i = c.index(str(sub / "task.sh"))
        assert c[i + 3:] == ["VENV=/opt/venv", f"BIAS_DIR={tmp_path}", f"BIAS_ARGS={TINY}"]
    assert len({_opt(c, "job-name")[0] for c in cmds}) == 1


def test_refused_arguments_one_line_error(tmp_path, capsys):
    assert slurmbias.main([str(tmp_path), "--bias-args", "--pairs", "--dry-run"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "not the harness's options" in err[0]
    assert slurmbias.main([str(tmp_path / "none"), "--dry-run"]) == 2
    assert "no such file" in capsys.readouterr().err
    assert not (tmp_path / "slurm").exists()


# ---------------------------------------------------------------------------
# against a real Slurm


def _make(target, *variables, env=None, timeout=900):
    cmd = ["make", "--no-print-directory", "-C", ROOT, target, *variables]
    p = subprocess.run(cmd, capture_output=True, text=True, env=env, timeout=timeout)
    assert p.returncode == 0, (p.stdout + p.stderr)[-3000:]
    return p.stdout, p.stderr


def _wait_idle(cluster, workdir, timeout=600):
    t0 = time.time()
    while slurm.queued(str(workdir),
                       run=lambda *a, **k: subprocess.run(*a, env=cluster.env(), **k)):
        assert time.time() - t0 < timeout, "the harness's jobs did not finish"
        time.sleep(0.5)


def _results(workdir):
    return json.loads((workdir / "bias.json").read_text())["results"]


@pytest.mark.slow
def test_slurm_shards_combine_equal_the_local_run(cluster, tmp_path):
    local = tmp_path / "local"
    _make("bias", f"BIAS_DIR={local}", f"BIAS_ARGS={TINY} --pairs 3")

    work = tmp_path / "slurm"
    t0 = time.time()
    out, err = _make("slurm-bias", f"BIAS_DIR={work}", f"BIAS_ARGS={TINY}", "BIAS_SHARDS=3",
                     "BIAS_SHARD=1", env=cluster.env())
    jobs = [line.split() for line in out.splitlines() if line.split()[:1] in (["shard"],
                                                                              ["table"])]
    assert [(r, n) for r, _, n in jobs] == [("shard", "3"), ("table", "1")]
    _wait_idle(cluster, work)
    print(f"\nslurm test: 3 shards and the table: {time.time() - t0:.1f} s")
    assert sorted(os.listdir(work / "pairs")) == [f"round_g{k}.json" for k in range(3)]
    table = (work / "slurm" / "1" / "logs").glob("table_*.log")
    log = next(table).read_text()
    assert "shear bias" in log and "round    tensor" in log, log[-2000:]
    assert _results(work) == _results(local)

    # a pair lost: the submission made again runs its shard alone
    (work / "pairs" / "round_g1.json").unlink()
    out, _ = _make("slurm-bias", f"BIAS_DIR={work}", f"BIAS_ARGS={TINY}", "BIAS_SHARDS=3",
                   "BIAS_SHARD=1", env=cluster.env())
    jobs = [line.split() for line in out.splitlines() if line.split()[:1] in (["shard"],
                                                                              ["table"])]
    assert [(r, n) for r, _, n in jobs] == [("shard", "1"), ("table", "1")]
    assert (work / "slurm" / "2" / "shards.txt").read_text() == \
        "bias BIAS_FIRST=1 BIAS_COUNT=1\n"
    _wait_idle(cluster, work)
    assert (work / "pairs" / "round_g1.json").exists()
    assert _results(work) == _results(local)
