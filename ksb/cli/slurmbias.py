"""slurmbias WORKDIR: make bias as a Slurm job array of shards (make slurm-bias)."""

import argparse
import os

from ..config import Option
from ..errors import InputError
from ..experiments import slurm
from .common import Tool
from .submit import DRY_RUN, JOB_OPTIONS, refuse_if_busy, report, shell_words, submit

OPTIONS = (
    Option("shards", int, 100, "", "tasks: shard j runs pairs j * shard .. (j + 1) * shard - 1 "
           "of every PSF family", ge=1, le=10**6),
    Option("shard", int, 10, "", "+-g pairs per task (--pairs of its make bias)", ge=1,
           le=10**6),
    Option("bias_args", str, "", "", "the harness's options for every task, as make bias's "
           "BIAS_ARGS (shell words; --pairs and --first-pair are the shard's)"),
    Option("make_vars", str, "", "", "further make variables for every task's make (shell "
           "words: VENV=...); BIAS_DIR (WORKDIR) and BIAS_ARGS are set"),
    *JOB_OPTIONS,
    Option("all", bool, False, "", "run every shard, not only those whose pairs are not all "
           "recorded (a task reuses its recorded pairs)"),
    DRY_RUN,
)

DESCRIPTION = (
    "Submits an array of shard tasks (task j: make bias BIAS_FIRST=j*shard "
    "BIAS_COUNT=shard BIAS_DIR=WORKDIR, i.e. bin/bias.py --workdir WORKDIR --first-pair "
    "j*shard --pairs shard with --bias-args, the venv never installed by a task), then "
    "the table job (make bias BIAS_COMBINE=1: the table and WORKDIR/bias.json from every "
    "pair recorded) after them (--dependency=afterany).  Each pair is recorded in "
    "WORKDIR/pairs/ when its two fields are done, so a cancelled or failed task loses only "
    "the pair it was running, and running slurmbias again submits only the shards whose "
    "pairs are not all recorded.  Lists, the task script, job ids and one log per task go to "
    "WORKDIR/slurm/<n>/; the table job's log holds the table.  Prints one line per job on "
    "stdout: ROLE JOBID TASKS (ROLE shard or table)."
)


class _Refused(Exception):
    pass


def _parse(words):
    """The harness's arguments from shell words; InputError if it refuses them."""
    from ..bench.bias import parser

    ap = parser()

    def error(message):
        raise _Refused(message)

    ap.error = error
    try:
        return ap.parse_args(words)
    except _Refused as exc:
        raise InputError(f"not the harness's options: {exc}", "--bias-args") from None


def plan(workdir, bias_args, shards, shard, everything=False):
    """The first pairs of the shards to run: those with a pair not recorded
    (all of them with ``everything``)."""
    from ..bench.bias import records

    if "--combine" in bias_args:
        raise InputError("--combine is the table job's, not a shard's", "--bias-args")
    args = vars(_parse([*bias_args, "--workdir", workdir]))
    todo = []
    for first in range(0, shards * shard, shard):
        mine = argparse.Namespace(**{**args, "first_pair": first, "pairs": shard})
        if everything or not all(os.path.exists(p) for p in records(mine)):
            todo.append(first)
    return todo


def run(r):
    c = r.config
    workdir = r.inputs["WORKDIR"]
    if not os.path.isdir(workdir):
        raise InputError("not a directory (the harness's work directory: make slurm-bias "
                         "makes it)", workdir)
    words = shell_words(c["bias_args"], "--bias-args")
    make_vars = shell_words(c["make_vars"], "--make-vars")
    if not c["dry_run"]:
        refuse_if_busy(workdir, "work directory")
    firsts = plan(workdir, words, c["shards"], c["shard"], c["all"])
    shard = c["shard"]
    stages = [slurm.Stage("shard", [f"bias BIAS_FIRST={k} BIAS_COUNT={shard}" for k in firsts]),
              slurm.Stage("table", ["bias BIAS_COMBINE=1"], array=False)]
    tasks_vars = [*make_vars, f"BIAS_DIR={os.path.abspath(workdir)}",
                  f"BIAS_ARGS={c['bias_args']}"]
    sub = submit(r, workdir, stages, tasks_vars, "make slurm-bias")
    report(r, sub)
    r.log(f"{len(firsts)} of {c['shards']} shards of {shard} pairs to run "
          f"({c['shards'] - len(firsts)} recorded), then the table; "
          f"{'nothing submitted (dry run): ' if c['dry_run'] else ''}"
          f"logs in {os.path.join(sub.directory, 'logs')}")


TOOL = Tool(
    "slurmbias", "slurmbias",
    "Run the shear-bias harness (make bias) on a Slurm cluster: a job array of shards of "
    "its pairs, then the table from every pair recorded; reruns of what did not finish.",
    [("WORKDIR", "the harness's work directory (make's BIAS_DIR, default WORK/bias)")],
    OPTIONS, run, DESCRIPTION, stdout=True)


def main(argv=None):
    """Entry point (bin/slurmbias.py); returns the exit status."""
    return TOOL.main(argv)
