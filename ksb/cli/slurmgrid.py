"""slurmgrid GRID: the SkyMaker grid as Slurm job arrays (make slurm-grid)."""

import os
import shlex

from ..config import Option
from ..errors import InputError
from ..experiments import slurm
from ..fits import atomic_output
from .common import Tool

OPTIONS = (
    Option("psfs", str, "1 2 3 4 5 6 7 8", "", "the PSFs P of the grid (psf<P>/), separated "
           "by spaces"),
    Option("shears", str, "1 2 3 4 5 6 7", "", "the shears K (s<K>/)"),
    Option("reals", str, "1 2 3 4 5 6 7 8 9 10", "", "the images I of each cell (<I>/; <I>r "
           "for a ring twin)"),
    Option("make_vars", str, "", "", "the grid's make variables, given to every task's make "
           "(shell words: GRID=... NPIX=... PSFS='1 2' ...)"),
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
    Option("all", bool, False, "", "run every field, not only those that have not finished "
           "(make redoes only what is out of date)"),
    Option("dry_run", bool, False, "", "write the submission's directory and print the sbatch "
           "calls, submitting nothing"),
)

DESCRIPTION = (
    "Submits an array of catalogue tasks (each catalogue the fields need, made once), then "
    "an array of field tasks (task i: make grid FIELD=<line i of fields.txt>, the chain of "
    "one field with the repository's Makefile; the venv is never installed by a task) and "
    "the table job (make GRID/table.md, from the fields that finished), each after the "
    "one before (--dependency=afterany).  A field that fails records why and is left out of "
    "the table, which says so; running slurmgrid again submits only the fields that have "
    "not finished (failed, cancelled, never run).  Lists, the task script, job ids and one "
    "log per task go to GRID/slurm/<n>/.  Prints one line per job on stdout: ROLE JOBID "
    "TASKS (ROLE catalogue, field or table)."
)


def run(r):
    c = r.config
    grid = r.inputs["GRID"]
    if not os.path.isdir(grid):
        raise InputError("not a directory (the grid's directory: make slurm-grid makes it)",
                         grid)
    names = {k: c[k].split() for k in ("psfs", "shears", "reals")}
    for k, v in names.items():
        if not v:
            raise InputError("empty list", f"--{k}")
    try:
        make_vars, sbatch_args = shlex.split(c["make_vars"]), shlex.split(c["sbatch_args"])
    except ValueError as exc:
        raise InputError(f"not shell words: {exc}", "--make-vars/--sbatch-args") from None
    if not c["dry_run"]:
        busy = slurm.queued(grid)
        if busy:
            raise InputError(f"jobs {', '.join(busy)} of this grid are still queued or "
                             "running: wait for them, or scancel them, then submit again", grid)
    todo = slurm.plan(grid, names["psfs"], names["shears"], names["reals"], c["all"])
    sub = slurm.submit(grid, todo, make_vars, c["repo"] or os.getcwd(), cpus=c["cpus"],
                       throttle=c["throttle"], max_array=c["max_array"] or None,
                       sbatch_args=sbatch_args, dry_run=c["dry_run"])
    lines = [f"{role} {job} {n}" for role, job, n in sub.jobs]
    if c["dry_run"]:
        lines += [shlex.join(argv) for argv in sub.commands]
    text = "\n".join(lines) + "\n"
    if r.output:
        with atomic_output(r.output) as tmp, open(tmp, "w") as fh:
            fh.write(text)
    else:
        print(text, end="")
    failed = len(todo.failed)
    r.log(f"{len(todo.fields)} of {todo.nfields} fields to run ({failed} failed before, "
          f"{len(todo.fields) - failed} not finished), {len(todo.catalogues)} catalogues first; "
          f"then the table; {'nothing submitted (dry run): ' if c['dry_run'] else ''}"
          f"logs in {os.path.join(sub.directory, 'logs')}")


TOOL = Tool(
    "slurmgrid", "slurmgrid",
    "Run the SkyMaker grid (make grid, make table) on a Slurm cluster: job arrays over the "
    "Makefile's per-field rules, failures isolated, reruns of what did not finish.",
    [("GRID", "directory of the grid (make's GRID)")],
    OPTIONS, run, DESCRIPTION, stdout=True)


def main(argv=None):
    """Entry point (bin/slurmgrid.py); returns the exit status."""
    return TOOL.main(argv)
