"""What the tools that submit to Slurm share (slurmgrid, slurmbias): their
options for the jobs, the refusal while earlier jobs run, their output."""

import os
import shlex

from ..config import Option
from ..errors import InputError
from ..experiments import slurm
from ..fits import atomic_output

#: the jobs' options, after each tool's own
JOB_OPTIONS = (
    Option("repo", str, "", "", "the repository whose Makefile, configs and venv the tasks "
           "use [default: the current directory]"),
    Option("cpus", int, 1, "", "CPUs per task (--cpus-per-task); the task's tools use as many "
           "threads", ge=1, le=4096),
    Option("throttle", int, 0, "", "at most this many tasks at once (--array=...%K); 0: no "
           "limit", ge=0, le=10**6),
    Option("max_array", int, 0, "", "tasks per array; 0: the cluster's MaxArraySize", ge=0,
           le=10**7),
    Option("sbatch_args", str, "", "", "further options for every sbatch call (shell words: "
           "--partition=... --time=... --account=...)"),
)

DRY_RUN = Option("dry_run", bool, False, "", "write the submission's directory and print the "
                 "sbatch calls, submitting nothing")


def shell_words(text, name):
    """shlex.split, or InputError naming the option."""
    try:
        return shlex.split(text)
    except ValueError as exc:
        raise InputError(f"not shell words: {exc}", name) from None


def refuse_if_busy(top, what):
    """InputError while jobs of ``top`` (:func:`ksb.experiments.slurm.job_name`) are queued."""
    busy = slurm.queued(top)
    if busy:
        raise InputError(f"jobs {', '.join(busy)} of this {what} are still queued or "
                         "running: wait for them, or scancel them, then submit again", top)


def submit(r, top, stages, make_vars, what):
    """Submit ``stages`` with the tool's job options
    (:func:`ksb.experiments.slurm.submit_stages`)."""
    c = r.config
    return slurm.submit_stages(top, stages, make_vars, c["repo"] or os.getcwd(), cpus=c["cpus"],
                               throttle=c["throttle"], max_array=c["max_array"] or None,
                               sbatch_args=shell_words(c["sbatch_args"], "--sbatch-args"),
                               dry_run=c["dry_run"], what=what)


def report(r, sub):
    """One line per job on stdout (or the output file): ROLE JOBID TASKS, then
    the sbatch calls of a dry run."""
    lines = [f"{role} {job} {n}" for role, job, n in sub.jobs]
    if r.config["dry_run"]:
        lines += [shlex.join(argv) for argv in sub.commands]
    text = "\n".join(lines) + "\n"
    if r.output:
        with atomic_output(r.output) as tmp, open(tmp, "w") as fh:
            fh.write(text)
    else:
        print(text, end="")
