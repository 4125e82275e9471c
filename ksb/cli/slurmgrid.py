"""slurmgrid GRID: the SkyMaker grid as Slurm job arrays (make slurm-grid)."""

import os

from ..config import Option
from ..errors import InputError
from ..experiments import slurm
from .common import Tool
from .submit import DRY_RUN, JOB_OPTIONS, refuse_if_busy, report, shell_words, submit

OPTIONS = (
    Option("psfs", str, "1 2 3 4 5 6 7 8", "", "the PSFs P of the grid (psf<P>/), separated "
           "by spaces"),
    Option("shears", str, "1 2 3 4 5 6 7", "", "the shears K (s<K>/)"),
    Option("reals", str, "1 2 3 4 5 6 7 8 9 10", "", "the images I of each cell (<I>/; <I>r "
           "for a ring twin)"),
    Option("make_vars", str, "", "", "the grid's make variables, given to every task's make "
           "(shell words: GRID=... NPIX=... PSFS='1 2' ...)"),
    *JOB_OPTIONS,
    Option("all", bool, False, "", "run every field, not only those that have not finished "
           "(make redoes only what is out of date)"),
    DRY_RUN,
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
    make_vars = shell_words(c["make_vars"], "--make-vars")
    if not c["dry_run"]:
        refuse_if_busy(grid, "grid")
    todo = slurm.plan(grid, names["psfs"], names["shears"], names["reals"], c["all"])
    sub = submit(r, grid, slurm.grid_stages(grid, todo), make_vars, "make slurm-grid")
    report(r, sub)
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
