"""The grid and the bias harness on a Slurm cluster: job arrays over the Makefile's rules.

``make slurm-grid`` (:mod:`ksb.cli.slurmgrid`) does not schedule anything
itself; it submits, with ``sbatch``, in one go (:func:`grid_stages`,
:func:`submit_stages`; ``make slurm-bias``, :mod:`ksb.cli.slurmbias`, submits
the bias harness's shards and its table job alike):

1. an array of catalogue tasks, one per catalogue the fields to run need
   and that is missing (a catalogue is shared by every PSF: made once, by
   one task, before any field uses it);
2. after it (``--dependency=afterany``), an array of field tasks: task i
   runs ``make grid FIELD=<field i> NO_CATALOGUES=1 NO_INSTALL=1`` -- the
   per-field rules of ``make grid``, never making a catalogue nor
   installing the venv -- with ``THREADS`` the task's CPUs;
3. after every field task (``afterany``: whether it finished, failed or was
   cancelled), the table job: ``make GRID/table.md``, from the fields that
   finished, saying which were left out and why.

A field that fails records why (``failed.json``, :mod:`.grid`) and is
skipped; one that was cancelled or killed has no ``shear.json``.  Submitting
again runs exactly the fields that did not finish (:func:`plan`).

An array holds at most ``MaxArraySize`` tasks (``scontrol show config``):
a longer list is cut into several arrays (:func:`chunks`).  With a
throttle (``--array=...%K``: at most K tasks of an array at once) the
arrays run one after the other, so that the throttle holds for the grid.

Each submission has its directory ``GRID/slurm/<n>/``: the lists of
catalogues and fields (one make target line each: the array index is the
line), the task script, ``jobs.txt`` (role, job id, tasks) and ``logs/``,
one log per task (``field_<job>_<index>.log``).
"""

import os
import re
import shlex
import shutil
import subprocess
import zlib
from dataclasses import dataclass, field

from ..errors import InputError
from .grid import catalogue_path, grid_status

#: MaxArraySize when the cluster does not say (Slurm's default)
DEFAULT_MAX_ARRAY = 1001

TASK_SCRIPT = """#!/bin/bash
# A task of make slurm-grid: line OFFSET + SLURM_ARRAY_TASK_ID + 1 of LIST, the
# make targets of one catalogue, one field or the table, made by the
# repository's Makefile with the venv as it is (NO_INSTALL=1).
# usage (by sbatch): task.sh LIST OFFSET [VARIABLE=VALUE ...]
set -u
list=$1; offset=$2; shift 2
line=$((offset + ${{SLURM_ARRAY_TASK_ID:-0}} + 1))
item=$(sed -n "${{line}}p" "$list")
cpus=${{SLURM_CPUS_PER_TASK:-1}}
echo "$(date +%Y-%m-%dT%H:%M:%S) task ${{SLURM_JOB_ID:-?}}: $item" \\
    "(line $line of $list) on $(hostname), $cpus CPUs" >&2
exec make --no-print-directory -C {repo} NO_INSTALL=1 THREADS="$cpus" LOG= "$@" $item
"""


def chunks(n, max_array):
    """[(offset, count)] cutting ``n`` tasks into arrays of at most ``max_array``."""
    if max_array < 1:
        raise InputError(f"must be at least 1, not {max_array}", "MaxArraySize")
    return [(o, min(max_array, n - o)) for o in range(0, n, max_array)]


def job_name(grid):
    """The name of a grid's jobs: ``ksb-<dir>-<hash>`` (the hash of its absolute path),
    so that a new submission can see the grid's jobs still queued."""
    full = os.path.abspath(grid)
    return f"ksb-{os.path.basename(full.rstrip('/'))}-{zlib.crc32(full.encode()):08x}"


@dataclass
class Plan:
    """What a submission runs (:func:`plan`).

    Attributes
    ----------
    catalogues : list of (K, I)
        The catalogues to make first.
    fields : list of ksb.experiments.grid.FieldStatus
        The fields to run.
    nfields : int
        The fields of the grid.
    """

    catalogues: list
    fields: list
    nfields: int

    @property
    def failed(self):
        return [s for s in self.fields if s.state == "failed"]


def plan(grid, psfs, shears, reals, everything=False):
    """The catalogues and fields to submit: every field that has not finished
    (missing or failed; all of them with ``everything``), and the missing
    catalogues they need (every one they need with ``everything``: make
    leaves an up-to-date one alone)."""
    status = grid_status(grid, psfs, shears, reals)
    fields = status if everything else [s for s in status if s.state != "finished"]
    cats = []
    for s in fields:
        if (s.k, s.i) not in cats and (everything or not os.path.exists(
                catalogue_path(grid, s.k, s.i))):
            cats.append((s.k, s.i))
    return Plan(cats, fields, len(status))


@dataclass
class Submission:
    """One submission: its directory and the sbatch calls made (:func:`submit`)."""

    directory: str
    jobs: list = field(default_factory=list)      # (role, job id, tasks)
    commands: list = field(default_factory=list)  # the sbatch argv, in order


def max_array_size(run=subprocess.run):
    """The cluster's MaxArraySize (``scontrol show config``), or the default."""
    try:
        out = run(["scontrol", "show", "config"], capture_output=True, text=True,
                  check=True).stdout
    except (OSError, subprocess.CalledProcessError):
        return DEFAULT_MAX_ARRAY
    m = re.search(r"^MaxArraySize\s*=\s*(\d+)", out, re.M)
    return int(m.group(1)) if m else DEFAULT_MAX_ARRAY


def queued(grid, run=subprocess.run):
    """The job ids of the grid's jobs still queued or running (``squeue``)."""
    try:
        out = run(["squeue", "-h", "--name", job_name(grid), "-o", "%A"],
                  capture_output=True, text=True, check=True).stdout
    except (OSError, subprocess.CalledProcessError):
        return []
    return sorted(set(out.split()))


def _next_directory(grid):
    top = os.path.join(grid, "slurm")
    os.makedirs(top, exist_ok=True)
    used = [int(d) for d in os.listdir(top) if d.isdigit()]
    n = max(used, default=0) + 1
    d = os.path.join(top, str(n))
    os.makedirs(os.path.join(d, "logs"))
    return d


def _write_lines(path, lines):
    with open(path, "w") as fh:
        fh.write("".join(f"{line}\n" for line in lines))


@dataclass
class Stage:
    """One step of a submission: an array of tasks, or one job.

    Attributes
    ----------
    role : str
        Its name in jobs.txt and the logs (catalogue, field, table, ...).
    lines : list of str
        The make targets of its tasks, one line each (the array index is the line).
    extra_vars : list of str
        ``VARIABLE=VALUE`` for its tasks' make, after the submission's own.
    array : bool
        An array of tasks (cut at MaxArraySize, throttled), or one job.
    """

    role: str
    lines: list
    extra_vars: list = field(default_factory=list)
    array: bool = True


def grid_stages(grid, the_plan):
    """The grid's stages (:func:`submit_stages`): the catalogue array, the field
    array (``make grid FIELD=...``, never a catalogue), the table job."""
    return [Stage("catalogue", [catalogue_path(grid, k, i) for k, i in the_plan.catalogues]),
            Stage("field", [f"grid FIELD={s.name}" for s in the_plan.fields],
                  ["NO_CATALOGUES=1"]),
            Stage("table", [os.path.join(grid, "table.md")], array=False)]


def submit_stages(top, stages, make_vars, repo, cpus=1, throttle=0, max_array=None,
                  sbatch_args=(), dry_run=False, run=subprocess.run, what="ksb"):
    """Submit the stages, each after every job of the one before; return the :class:`Submission`.

    Each stage's lines go to ``TOP/slurm/<n>/<role>s.txt`` (``<role>.txt``
    for a single job), every task runs the task script on its line, and
    an empty array stage submits nothing.

    Parameters
    ----------
    top : str
        The directory the jobs work in (the grid, the bias harness's work
        directory): the submission's directory is made there, and the
        jobs' name comes from it (:func:`job_name`).
    stages : list of Stage
    make_vars : list of str
        ``VARIABLE=VALUE`` for every task's make.
    repo : str
        The repository (its Makefile, configs/ and venv).
    cpus : int
        CPUs per task (``--cpus-per-task``; the task's tools use that many
        threads).
    throttle : int
        At most this many tasks at once (``%K``); 0 for no limit.
    max_array : int, optional
        Tasks per array; default the cluster's MaxArraySize.
    sbatch_args : sequence of str
        Further options for every sbatch call (``--partition``, ``--time``,
        ``--account`` ...).
    dry_run : bool
        Write the directory and return the sbatch calls without making them.
    run : callable
        ``subprocess.run`` (tests pass their own).
    what : str
        The command, for the error without sbatch.
    """
    if not dry_run and shutil.which("sbatch") is None:
        raise InputError(f"not found: {what} runs where Slurm's sbatch is (a login node)",
                         "sbatch")
    if max_array is None:
        max_array = max_array_size(run)
    repo = os.path.abspath(repo)
    d = os.path.abspath(_next_directory(top))
    sub = Submission(d)
    script = os.path.join(d, "task.sh")
    with open(script, "w") as fh:
        fh.write(TASK_SCRIPT.format(repo=shlex.quote(repo)))
    os.chmod(script, 0o755)
    base = ["sbatch", "--parsable", f"--job-name={job_name(top)}", f"--chdir={repo}",
            *sbatch_args]
    counter = iter(range(1, 10 ** 9))

    def sbatch(role, options, list_path, offset, count, extra_vars):
        argv = [*base, *options, script, list_path, str(offset), *make_vars, *extra_vars]
        sub.commands.append(argv)
        if dry_run:
            job = f"dry{next(counter)}"
        else:
            try:
                res = run(argv, capture_output=True, text=True, check=True)
            except subprocess.CalledProcessError as exc:
                msg = " ".join((exc.stderr or exc.stdout or "").split())
                raise InputError(f"sbatch failed: {msg}", role) from None
            job = res.stdout.strip().split(";")[0]
        sub.jobs.append((role, job, count))
        return job

    def arrays(role, list_path, n, after, extra_vars):
        jobs = []
        for offset, count in chunks(n, max_array):
            deps = list(after) + (jobs[-1:] if throttle else [])
            opts = [f"--array=0-{count - 1}" + (f"%{throttle}" if throttle else ""),
                    f"--cpus-per-task={cpus}",
                    f"--output={os.path.join(d, 'logs', role + '_%A_%a.log')}"]
            if deps:
                opts.append("--dependency=afterany:" + ":".join(deps))
            jobs.append(sbatch(role, opts, list_path, offset, count, extra_vars))
        return jobs

    after = []
    for st in stages:
        list_path = os.path.join(d, f"{st.role}s.txt" if st.array else f"{st.role}.txt")
        _write_lines(list_path, st.lines)
        if st.array:
            after = arrays(st.role, list_path, len(st.lines), after, st.extra_vars) or after
            continue
        opts = ["--cpus-per-task=1", f"--output={os.path.join(d, 'logs', st.role + '_%j.log')}"]
        if after:
            opts.append("--dependency=afterany:" + ":".join(after))
        after = [sbatch(st.role, opts, list_path, 0, 1, st.extra_vars)]
    _write_lines(os.path.join(d, "jobs.txt"), [f"{r} {j} {n}" for r, j, n in sub.jobs])
    return sub
