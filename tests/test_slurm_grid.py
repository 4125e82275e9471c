"""make slurm-grid: the grid as Slurm job arrays.

First without Slurm: which fields and catalogues a submission runs, the
arrays cut at MaxArraySize, the throttle, the dependencies (dry runs).

Then against a real Slurm (Debian's slurm-wlm and munge: a one-node cluster
started and stopped here, ksb.testing.slurm; installed with apt-get when
missing and this is root, as in CI; skipped with the reason otherwise, or
with KSB_SLURM_TEST=0): a grid of four 640^2 fields submitted as arrays
(MaxArraySize 3: two of them, for the catalogues and for the fields), one
task cancelled mid-way (scancel on its array index), the table job
writing the table from the fields that finished, the submission made again
running only the fields that had not finished, and the table equal, byte
for byte, to the one make table gives locally for the same grid.
"""

import json
import os
import shlex
import subprocess
import time

import fitsio
import pytest

from ksb.cli import slurmgrid
from ksb.experiments import slurm
from ksb.experiments.grid import catalogue_path, field_dir

from conftest import SLURM_MAX_ARRAY

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def _finish(grid, p, k, i):
    d = field_dir(grid, p, k, i)
    os.makedirs(d, exist_ok=True)
    with open(os.path.join(d, "shear.json"), "w") as fh:
        fh.write("{}\n")


def _fail(grid, p, k, i, step="ksb-psffit"):
    d = field_dir(grid, p, k, i)
    os.makedirs(d, exist_ok=True)
    with open(os.path.join(d, "failed.json"), "w") as fh:
        fh.write(json.dumps({"step": step, "status": 2,
                             "error": f"{d}/shapes.fits: too few stars"}) + "\n")


def _catalogue(grid, k, i):
    path = catalogue_path(grid, k, i)
    os.makedirs(os.path.dirname(path), exist_ok=True)
    open(path, "w").close()


def test_chunks_cut_at_max_array_size():
    assert slurm.chunks(0, 1001) == []
    assert slurm.chunks(5, 1001) == [(0, 5)]
    assert slurm.chunks(2500, 1001) == [(0, 1001), (1001, 1001), (2002, 498)]
    assert slurm.chunks(4, 2) == [(0, 2), (2, 2)]


def test_plan_runs_what_did_not_finish(tmp_path):
    grid = str(tmp_path)
    _finish(grid, 1, 2, 1)
    _catalogue(grid, 2, 1)
    _fail(grid, 1, 2, 2)        # failed: run again
    _catalogue(grid, 2, 2)
    _finish(grid, 5, 2, 2)      # a stale product does not hide a failure
    _fail(grid, 5, 2, 2)
    plan = slurm.plan(grid, ["1", "5"], ["2"], ["1", "2"])
    assert [s.name for s in plan.fields] == ["psf1/s2/2", "psf5/s2/1", "psf5/s2/2"]
    assert [s.state for s in plan.fields] == ["failed", "missing", "failed"]
    assert plan.catalogues == []          # both exist
    assert plan.nfields == 4 and len(plan.failed) == 2
    os.remove(catalogue_path(grid, 2, 1))
    assert slurm.plan(grid, ["1", "5"], ["2"], ["1", "2"]).catalogues == [("2", "1")]
    every = slurm.plan(grid, ["1", "5"], ["2"], ["1", "2"], everything=True)
    assert len(every.fields) == 4 and every.catalogues == [("2", "1"), ("2", "2")]


def _dry(tmp_path, capsys, *extra):
    grid = tmp_path / "grid"
    grid.mkdir(exist_ok=True)
    argv = [str(grid), "--psfs", "1 2", "--shears", "1 3", "--reals", "1 2 3", "--dry-run",
            "--repo", ROOT, "--make-vars", f"GRID={grid} NPIX=640 'SHEARS=1 3'", *extra]
    assert slurmgrid.main(argv) == 0
    out = capsys.readouterr().out.splitlines()
    jobs = [line.split() for line in out if not line.startswith("sbatch ")]
    cmds = [shlex.split(line) for line in out if line.startswith("sbatch ")]
    return grid, jobs, cmds


def _opt(cmd, name):
    return [a.split("=", 1)[1] for a in cmd if a.startswith(f"--{name}=")]


def test_dry_run_arrays_dependencies_throttle(tmp_path, capsys):
    grid, jobs, cmds = _dry(tmp_path, capsys, "--max-array", "5", "--throttle", "2",
                            "--cpus", "3", "--sbatch-args", "--partition=short --time=10")
    # 6 catalogues (shared by both PSFs), 12 fields, cut at 5 tasks an array
    assert [(r, int(n)) for r, _, n in jobs] == [
        ("catalogue", 5), ("catalogue", 1), ("field", 5), ("field", 5), ("field", 2),
        ("table", 1)]
    ids = [j for _, j, _ in jobs]
    assert _opt(cmds[0], "array") == ["0-4%2"] and _opt(cmds[4], "array") == ["0-1%2"]
    assert _opt(cmds[0], "dependency") == []
    # throttled: each array after the one before, so that at most 2 tasks run at once
    assert _opt(cmds[1], "dependency") == [f"afterany:{ids[0]}"]
    assert _opt(cmds[2], "dependency") == [f"afterany:{ids[0]}:{ids[1]}"]
    assert _opt(cmds[3], "dependency") == [f"afterany:{ids[0]}:{ids[1]}:{ids[2]}"]
    assert _opt(cmds[5], "dependency") == [f"afterany:{ids[2]}:{ids[3]}:{ids[4]}"]
    for c in cmds[:5]:
        assert _opt(c, "cpus-per-task") == ["3"]
        assert "--partition=short" in c and "--time=10" in c
        assert len(set(_opt(c, "job-name"))) == 1
    # the task script's arguments: list, offset, the grid's make variables
    sub = grid / "slurm" / "1"
    i = cmds[3].index(str(sub / "task.sh"))
    assert cmds[3][i + 1:i + 3] == [str(sub / "fields.txt"), "5"]
    assert cmds[3][i + 3:] == [f"GRID={grid}", "NPIX=640", "SHEARS=1 3", "NO_CATALOGUES=1"]
    fields = (sub / "fields.txt").read_text().splitlines()
    assert fields[0] == "grid FIELD=psf1/s1/1" and len(fields) == 12
    cats = (sub / "catalogues.txt").read_text().splitlines()
    assert cats[0] == catalogue_path(str(grid), "1", "1") and len(cats) == 6
    assert (sub / "jobs.txt").read_text().splitlines()[0] == f"catalogue {ids[0]} 5"
    assert os.access(sub / "task.sh", os.X_OK)
    # no throttle: the arrays of a kind run side by side
    _, jobs, cmds = _dry(tmp_path, capsys, "--max-array", "5")
    assert _opt(cmds[3], "dependency") == [f"afterany:{jobs[0][1]}:{jobs[1][1]}"]
    assert _opt(cmds[2], "array") == ["0-4"]


def test_without_sbatch_one_line_error(tmp_path, capsys, monkeypatch):
    monkeypatch.setenv("PATH", str(tmp_path))
    assert slurmgrid.main([str(tmp_path), "--psfs", "1", "--shears", "1", "--reals", "1"]) == 2
    err = capsys.readouterr().err.strip().splitlines()[-1]
    assert err.startswith("slurmgrid: error: sbatch: not found")


# ---------------------------------------------------------------------------
# against a real Slurm

ARGS = ["NPIX=640", "PSFS=1", "SHEARS=1 2 3 5", "N=1"]
CANCEL = "psf1/s3/1"
MAX_ARRAY = SLURM_MAX_ARRAY  # four fields make two arrays


def _make(target, grid, env=None, timeout=900):
    cmd = ["make", "--no-print-directory", "-C", ROOT, target, f"GRID={grid}", *ARGS]
    p = subprocess.run(cmd, capture_output=True, text=True, env=env, timeout=timeout)
    assert p.returncode == 0, (p.stdout + p.stderr)[-3000:]
    return p.stdout, p.stderr


def _jobs(stdout):
    return [line.split() for line in stdout.splitlines()
            if line.split()[:1] in (["catalogue"], ["field"], ["table"])]


def _wait_idle(cluster, grid, timeout=600):
    t0 = time.time()
    while slurm.queued(grid, run=lambda *a, **k: subprocess.run(*a, env=cluster.env(), **k)):
        assert time.time() - t0 < timeout, "the grid's jobs did not finish"
        time.sleep(0.5)


def _squeue_state(cluster, job):
    p = subprocess.run(["squeue", "-h", "-j", job, "-o", "%T"], capture_output=True,
                       text=True, env=cluster.env())
    return p.stdout.strip()


@pytest.mark.slow
def test_slurm_array_cancel_rerun_equals_local_make(cluster, tmp_path):
    local = tmp_path / "local"
    t0 = time.time()
    _make("table", local, timeout=900)
    print(f"\nslurm test: local make table, 4 fields: {time.time() - t0:.1f} s")

    grid = tmp_path / "slurm"
    t0 = time.time()
    out, err = _make("slurm-grid", grid, env=cluster.env())
    jobs = _jobs(out)
    print("slurm test: submitted", jobs, "|", err.strip().splitlines()[-1])
    assert [(r, n) for r, _, n in jobs] == [("catalogue", "3"), ("catalogue", "1"),
                                            ("field", "3"), ("field", "1"), ("table", "1")]
    sub = grid / "slurm" / "1"
    fields = (sub / "fields.txt").read_text().splitlines()
    line = fields.index(f"grid FIELD={CANCEL}")
    job, index = jobs[2 + line // MAX_ARRAY][1], line % MAX_ARRAY
    task = f"{job}_{index}"
    # cancel that field's task mid-way: running, its image made, its shear not yet
    victim = grid / CANCEL
    t1 = time.time()
    while not (victim / "image.fits").exists():
        assert time.time() - t1 < 300, "the task never started"
        time.sleep(0.05)
    assert _squeue_state(cluster, task) == "RUNNING"
    subprocess.run(["scancel", task], check=True, env=cluster.env())
    _wait_idle(cluster, grid)
    print(f"slurm test: first submission, one task cancelled: {time.time() - t0:.1f} s")
    log = (sub / "logs" / f"field_{job}_{index}.log").read_text()
    print("slurm test: the cancelled task's log:\n  " + "\n  ".join(log.splitlines()[-4:]))
    assert "CANCELLED" in log
    assert not (victim / "shear.json").exists(), "the task finished before it was cancelled"
    assert not (victim / "failed.json").exists()
    assert not list(grid.rglob("*.tmp")), "a half-written file was left behind"
    first = (grid / "table.md").read_text()
    assert "did not finish" in first and CANCEL in first
    print("slurm test: table job after the cancel: " + first.strip().splitlines()[-1])

    # submitted again: only the fields that did not finish, no catalogue
    unfinished = [f for f in fields if not (grid / f.split("=")[1] / "shear.json").exists()
                  or (grid / f.split("=")[1] / "failed.json").exists()]
    t0 = time.time()
    out, err = _make("slurm-grid", grid, env=cluster.env())
    jobs = _jobs(out)
    print("slurm test: submitted again", jobs, "|", err.strip().splitlines()[-1])
    assert [(r, n) for r, _, n in jobs] == [("field", str(len(unfinished))), ("table", "1")]
    assert (grid / "slurm" / "2" / "fields.txt").read_text().splitlines() == unfinished
    _wait_idle(cluster, grid)
    print(f"slurm test: second submission: {time.time() - t0:.1f} s")
    assert (victim / "shear.json").exists()

    for name in ("table.md", "table.csv", "cells.csv"):
        assert (grid / name).read_bytes() == (local / name).read_bytes(), name
    for f in fields:
        d = f.split("=")[1]
        if (local / d / "shear.fits").exists():
            a, b = fitsio.read(local / d / "shear.fits"), fitsio.read(grid / d / "shear.fits")
            assert a.dtype == b.dtype and a.tobytes() == b.tobytes(), d
    print("slurm test: table after the rerun equals local make's:\n"
          + (grid / "table.md").read_text())
