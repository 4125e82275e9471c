"""Hostile input, class 7 of issue 12 (faults of the chain), at the level of one tool.

Temporary names are unique per process and say which process wrote them
(``.NAME.HOST-PID-XXXXXXXX.tmp``, :mod:`ksb.outputs`); a run removes the
stale ones of dead processes in its output directory and leaves those of
live processes and of other hosts alone; every product is written
atomically, ksb-shear's JSON too (``--json``: no fixed temporary name in
the Makefile); a tool killed with SIGKILL in the middle of its write leaves
only its temporary file, which the rerun removes, and the rerun's product
is the uninterrupted run's.  The Make chain under kill -9 and two makes at
once: test_hostile_chain.py.
"""

import json
import multiprocessing
import os
import re
import signal
import subprocess
import sys
import time

import fitsio
import numpy as np
import pytest

from ksb import outputs
from ksb.fits import read_table, write_table
from ksb.testing.hostile import COMMANDS, TOOLS, Case, play, run

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def dead_pid():
    """The pid of a process that has exited (and been reaped)."""
    p = subprocess.Popen([sys.executable, "-c", "pass"])
    p.wait()
    return p.pid


def temp_name(target, host=None, pid=None, rand="abcd1234"):
    host = host or outputs._host()
    pid = os.getpid() if pid is None else pid
    return f".{target}.{host}-{pid}-{rand}.tmp"


def touch(*names):
    def setup(d):
        for n in names:
            with open(os.path.join(d, n), "w") as fh:
                fh.write("half a file")
    return setup


def gone(*names, kept=()):
    def check(d, out, err):
        for n in names:
            assert not os.path.exists(os.path.join(d, n)), f"{n} was not removed"
        for n in kept:
            assert os.path.exists(os.path.join(d, n)), f"{n} was removed"
    return check


DEAD = dead_pid()
STALE = temp_name("peaks.fits", pid=DEAD)
STALE_OTHER = temp_name("shapes.fits", pid=DEAD, rand="zz99yy88")
LIVE = temp_name("peaks.fits", pid=os.getppid())
FOREIGN = temp_name("peaks.fits", host="00000000" if outputs._host() != "00000000"
                    else "11111111", pid=DEAD)

CASES = [
    Case("fault-stale-temp-removed", "a temporary file of a killed run (dead pid, this "
         "host) is removed by the next run writing into the directory", "findpeaks",
         ["image.fits", "-o", "peaks2.fits"], status=0, setup=touch(STALE, STALE_OTHER),
         check=gone(STALE, STALE_OTHER)),
    Case("fault-live-temp-kept", "the temporary file of a live process (a run at the same "
         "time) is left alone", "findpeaks", ["image.fits", "-o", "peaks2.fits"], status=0,
         setup=touch(LIVE), check=gone(kept=(LIVE,))),
    Case("fault-foreign-temp-kept", "another host's temporary file (a shared file system) "
         "is left alone", "findpeaks", ["image.fits", "-o", "peaks2.fits"], status=0,
         setup=touch(FOREIGN), check=gone(kept=(FOREIGN,))),
    Case("fault-user-tmp-kept", "files that only look like ours stay: name.tmp, .name.tmp",
         "findpeaks", ["image.fits", "-o", "peaks2.fits"], status=0,
         setup=touch("notes.tmp", ".notes.tmp", ".peaks2.fits.tmp"),
         check=gone(kept=("notes.tmp", ".notes.tmp", ".peaks2.fits.tmp"))),
    Case("fault-stale-temp-refused-run-keeps-dir", "a refused run writes nothing, not even "
         "the cleaning of other files", "findpeaks", ["image.fits", "-o", "adir"], "adir",
         "is a directory", setup=touch(STALE)),
    Case("fault-json-with-fits", "ksb-shear --json writes the JSON line with the FITS",
         "shear", ["shapes.fits", "psf.fits", "-o", "sh.fits", "--json", "sh.json"],
         status=0, check=lambda d, out, err: _same_json(d, out)),
    Case("fault-json-not-on-failure", "a failing ksb-shear writes neither FITS nor JSON",
         "shear", ["shapes.fits", "psf_pshpsm_nan.fits", "-o", "sh.fits", "--json",
                   "sh.json"], "psf_pshpsm_nan.fits", "pshpsm"),
    Case("fault-regions-with-peaks", "ksb-findpeaks --regions and PEAKS land together",
         "findpeaks", ["image.fits", "-o", "p2.fits", "--regions", "p2.reg"], status=0,
         check=lambda d, o, e: (os.path.getsize("p2.reg") > 0 and read_table("p2.fits"))),
]


NESTED = temp_name(temp_name("out.fits", pid=DEAD), pid=DEAD, rand="nest1234")
for tool in TOOLS:
    argv = COMMANDS[tool]
    CASES += [
        Case(f"fault-stale-cleaned-by-{tool}", f"ksb-{tool} removes the stale temporary "
             "files of killed runs in its output directory (any output's, a nested one "
             "too)", tool, argv, status=0, setup=touch(STALE, STALE_OTHER, NESTED),
             check=gone(STALE, STALE_OTHER, NESTED)),
        Case(f"fault-live-kept-by-{tool}", f"ksb-{tool} leaves a live process's temporary "
             "file and another host's", tool, argv, status=0, setup=touch(LIVE, FOREIGN),
             check=gone(kept=(LIVE, FOREIGN))),
    ]
CASES += [
    Case("fault-stale-cleaned-in-other-output-dir", "ksb-skymaker --truth into another "
         "directory cleans the stale temporary files there too", "skymaker",
         COMMANDS["skymaker"] + ["--truth", "adir/truth.fits"], status=0,
         setup=touch(os.path.join("adir", STALE)),
         check=gone(os.path.join("adir", STALE))),
    Case("fault-stale-cleaned-by-skytable", "skytable cleans its directory too", "skytable",
         ["grid", "-o", "grid/table.md", "--psfs", "1", "--shears", "2", "--reals", "1 2"],
         status=0, setup=lambda d: (_skytable_grid(os.path.join(d, "grid")),
                                    touch(os.path.join("grid", STALE))(d)),
         check=gone(os.path.join("grid", STALE))),
]


def _skytable_grid(grid):
    sys.path.insert(0, os.path.dirname(__file__))
    try:
        from test_skytable import MEAS, make_field
    finally:
        sys.path.pop(0)
    for i in ("1", "2"):
        make_field(grid, 1, 2, i, (0.03, 0.05), MEAS, seed=int(i))


def _same_json(d, out):
    with open(os.path.join(d, "sh.json")) as fh:
        text = fh.read()
    assert text == out and json.loads(text)["ngal"] > 0
    assert os.path.exists(os.path.join(d, "sh.fits"))


@pytest.mark.parametrize("case", CASES, ids=[c.id for c in CASES])
def test_hostile_faults(case, case_dir):
    play(case, case_dir)


def test_temporary_names_say_host_and_pid_and_fit_the_file_system(tmp_path):
    """fault-temp-names: unique per process, and short enough for any output name the
    file system takes."""
    prefix = outputs.temp_prefix(str(tmp_path / "image.fits"))
    assert re.fullmatch(rf"\.image\.fits\.[0-9a-f]{{8}}-{os.getpid()}-", prefix)
    name_max = os.pathconf(tmp_path, "PC_NAME_MAX")
    long = str(tmp_path / ("z" * (name_max - 5) + ".fits"))
    with outputs.atomic_output(long) as tmp:
        assert len(os.path.basename(tmp)) <= name_max
        with open(tmp, "w") as fh:
            fh.write("x")
    assert os.path.exists(long) and not [f for f in os.listdir(tmp_path) if f.endswith(".tmp")]


@pytest.mark.parametrize("exc", [RuntimeError, KeyboardInterrupt], ids=["error", "ctrl-c"])
def test_a_failed_write_leaves_nothing(tmp_path, exc):
    """fault-atomic-failure: an exception or Ctrl-C inside the write: the old file kept,
    no temporary file."""
    out = tmp_path / "t.fits"
    write_table(str(out), np.zeros(3, dtype=[("x", "f8")]))
    before = out.read_bytes()
    with pytest.raises(exc), outputs.atomic_output(str(out)) as tmp:
        with open(tmp, "w") as fh:
            fh.write("half")
        raise exc()
    assert out.read_bytes() == before and os.listdir(tmp_path) == ["t.fits"]


def _writer(path, n, seed):
    rng = np.random.default_rng(seed)
    for _ in range(n):
        t = np.zeros(2000, dtype=[("x", "f8")])
        t["x"] = rng.normal(size=2000)
        write_table(path, t)


def test_two_processes_writing_one_output_at_once(tmp_path):
    """fault-concurrent-writers: two processes writing the same output 20 times each, at
    once: no error, the file is always a whole table, no temporary file left."""
    path = str(tmp_path / "same.fits")
    ctx = multiprocessing.get_context("fork")
    procs = [ctx.Process(target=_writer, args=(path, 20, s)) for s in (1, 2)]
    for p in procs:
        p.start()
    for p in procs:
        p.join(120)
        assert p.exitcode == 0
    t, _ = read_table(path)
    assert len(t) == 2000
    assert os.listdir(tmp_path) == ["same.fits"]


@pytest.mark.skipif(not os.path.isdir("/proc/self"), reason="needs /proc (Linux)")
def test_a_zombies_temporaries_are_stale(tmp_path):
    """fault-zombie: a writer killed with its parent stays a zombie until it is
    reaped (late, in a container whose first process reaps late); it writes
    nothing more, so the next run removes its temporary file."""
    pid = os.fork()
    if pid == 0:
        os._exit(0)
    try:
        os.waitid(os.P_PID, pid, os.WEXITED | os.WNOWAIT)  # exited, and left unreaped
        os.kill(pid, 0)             # the kernel still has it
        assert not outputs._alive(pid)
        stale = tmp_path / f".peaks.fits.{outputs._host()}-{pid}-abcdefgh.tmp"
        stale.write_bytes(b"half a file")
        assert outputs.clean_stale(str(tmp_path)) == [stale.name]
    finally:
        os.waitpid(pid, 0)
    assert outputs._alive(os.getppid()) and not outputs._zombie(os.getpid())


def test_the_failure_record_is_written_atomically(tmp_path, monkeypatch, capsys):
    """fault-failure-record: KSB_FAILURE_FILE is written through a temporary name; one
    that cannot be written (no such directory) costs the run nothing."""
    from ksb.cli import stuff
    record = tmp_path / "failed.json"
    monkeypatch.setenv("KSB_FAILURE_FILE", str(record))
    assert stuff.main(["-o", str(tmp_path / "c.fits"), "--g1", "2"]) == 2
    assert json.loads(record.read_text())["status"] == 2
    assert sorted(os.listdir(tmp_path)) == ["failed.json"]
    monkeypatch.setenv("KSB_FAILURE_FILE", str(tmp_path / "nodir" / "failed.json"))
    capsys.readouterr()
    assert stuff.main(["-o", str(tmp_path / "c.fits"), "--g1", "2"]) == 2
    assert len(capsys.readouterr().err.splitlines()) == 1


def test_the_makefile_has_no_fixed_temporary_name():
    """fault-makefile-temp: no recipe writes NAME.tmp (two makes would share it): the
    JSON summary comes from ksb-shear --json."""
    with open(os.path.join(ROOT, "Makefile")) as fh:
        text = fh.read()
    recipes = [line for line in text.splitlines() if line.startswith("\t")]
    assert not [r for r in recipes if ".tmp" in r], "a fixed temporary name in a recipe"
    assert any("--json $@" in r for r in recipes)
    assert ".DELETE_ON_ERROR:" in text


def test_skytable_writes_nothing_when_interrupted(tmp_path, monkeypatch):
    """fault-skytable-atomic: interrupted while drawing the figures, skytable leaves no
    table.md (make's target) and no temporary file."""
    grid = str(tmp_path / "grid")
    _skytable_grid(grid)
    from ksb.experiments import skytable as st

    def interrupted(*a, **k):
        raise KeyboardInterrupt
    monkeypatch.setattr(st, "figures", interrupted)
    status, _, _ = run("skytable", [grid, "-o", os.path.join(grid, "table.md"), "--psfs", "1",
                                    "--shears", "2", "--reals", "1 2", "-q"])
    assert status == 130
    left = [f for f in os.listdir(grid) if f.endswith(".tmp") or f == "table.md"]
    assert not left, left


TWICE = [("findpeaks", ["image.fits", "-o", "same.fits"]),
         ("measure", ["image.fits", "peaks.fits", "-o", "same.fits"]),
         ("shear", ["shapes.fits", "psf.fits", "-o", "same.fits", "--json", "same.json"])]


@pytest.mark.parametrize("tool,argv", TWICE, ids=[f"fault-two-at-once-{t}" for t, _ in TWICE])
def test_one_tool_twice_at_once(tool, argv, case_dir):
    """fault-two-at-once-TOOL: the same command twice at the same time, writing the same
    outputs (two makes of one grid do this): both succeed, the output is one of them
    whole, no temporary file is left."""
    code = f"import sys; from ksb.cli.{tool} import main; sys.exit(main(sys.argv[1:]))"
    procs = [subprocess.Popen([sys.executable, "-c", code, *argv, "-q"], cwd=case_dir,
                              stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
             for _ in range(2)]
    errs = [p.communicate(timeout=300)[1] for p in procs]
    assert [p.returncode for p in procs] == [0, 0], errs
    assert len(read_table(os.path.join(case_dir, "same.fits"))[0]) > 0
    assert not [f for f in os.listdir(case_dir) if f.endswith(".tmp")]


def _size(path):
    try:
        return os.path.getsize(path)
    except FileNotFoundError:
        return 0


def _tool(*argv):
    code = "import sys; from ksb.cli.skymaker import main; sys.exit(main(sys.argv[1:]))"
    return [sys.executable, "-c", code, *argv]


def test_kill_9_during_a_write_then_rerun(hostile_fixture, tmp_path):
    """fault-kill-9-write: ksb-skymaker killed (SIGKILL) while it writes its 36 MB image:
    only its temporary file is left, no image; the rerun removes it and writes the image
    the uninterrupted run writes."""
    cat = os.path.join(hostile_fixture, "cat.fits")
    args = ["--nx", "3000", "--ny", "3000", "--psf-model", "gaussian", "--stars-density", "0",
            "--aureole-radius", "0", "--seed", "4", "-q"]
    ref = tmp_path / "ref"
    ref.mkdir()
    subprocess.run(_tool(cat, "-o", str(ref / "im.fits"), *args), check=True, timeout=300)
    run_dir = tmp_path / "run"
    run_dir.mkdir()
    for attempt in range(5):
        p = subprocess.Popen(_tool(cat, "-o", str(run_dir / "im.fits"), *args))
        caught = None
        while p.poll() is None:
            # a temporary with bytes in it: the image being written (the empty one
            # that first reserves the name is removed again at once)
            temps = [f for f in os.listdir(run_dir) if f.endswith(".tmp")
                     and _size(run_dir / f) > 0]
            if temps:
                os.kill(p.pid, signal.SIGKILL)
                caught = temps
                break
            time.sleep(0.001)
        p.wait()
        if caught and not (run_dir / "im.fits").exists():
            break
        caught = None                    # finished before it was caught: again
        for f in os.listdir(run_dir):
            os.remove(run_dir / f)
    assert caught, "never caught the tool in its write"
    assert not (run_dir / "im.fits").exists()
    left = [f for f in os.listdir(run_dir) if f.endswith(".tmp")]
    assert left and all(f"-{p.pid}-" in f for f in left), left   # the killed run's own
    subprocess.run(_tool(cat, "-o", str(run_dir / "im.fits"), *args), check=True, timeout=300)
    assert sorted(os.listdir(run_dir)) == ["im.fits"], "the stale temporary file stayed"
    np.testing.assert_array_equal(fitsio.read(str(run_dir / "im.fits")),
                                  fitsio.read(str(ref / "im.fits")))
