"""The tool frame's batch side: --threads, the timestamped start/end lines,
-v/-q, the failure record a grid reads, SIGTERM (ksb.cli.common, ksb.threads,
ksb.progress)."""

import io
import json
import os
import re
import signal
import subprocess
import sys
import textwrap
import time

import pytest

from ksb import progress, threads
from ksb.cli.stuff import main as stuff

SMALL = ["--nx", "300", "--ny", "200", "--mag-limits", "16,26"]
STAMP = r"\d{4}-\d\d-\d\dT\d\d:\d\d:\d\d"


def test_threads_default_is_the_affinity_not_the_node():
    assert threads.available() == len(os.sched_getaffinity(0))
    assert threads.workers() == threads.available()
    with threads.limit(3):
        assert threads.workers() == 3
        with threads.limit(1):
            assert threads.workers() == 1
        assert threads.workers() == 3
    assert threads.workers() == threads.available()
    assert threads.from_argv(["x.fits", "--threads", "4"]) == 4
    assert threads.from_argv(["--threads=2"]) == 2
    assert threads.from_argv(["--threads", "zero"]) is None
    assert threads.from_argv(["-q"]) is None


def test_blas_threads_set_before_numpy_is_imported():
    probe = ("import os, sys; import ksb.cli.measure; "
             "print(os.environ['OPENBLAS_NUM_THREADS'], os.environ['OMP_NUM_THREADS'])")
    env = {k: v for k, v in os.environ.items() if not k.endswith("_NUM_THREADS")}
    out = subprocess.run([sys.executable, "-c", probe, "--threads", "3"], env=env,
                         capture_output=True, text=True, check=True).stdout.split()
    assert out == ["3", "3"]  # --threads beats the environment
    out = subprocess.run([sys.executable, "-c", probe], env=dict(env, OMP_NUM_THREADS="5"),
                         capture_output=True, text=True, check=True).stdout.split()
    assert out == [str(threads.available()), "5"]  # otherwise the environment is kept


def test_off_a_terminal_start_and_end_lines(tmp_path, capsys):
    out = tmp_path / "cat.fits"
    assert stuff(SMALL + ["-o", str(out), "--threads", "1"]) == 0
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 2, err
    assert re.match(rf"{STAMP} ksb-stuff: start -> {re.escape(str(out))}, 1 thread$", err[0])
    m = re.match(rf"{STAMP} ksb-stuff: end (\d+\.\d) s: (\d+) galaxies", err[1])
    assert m, err[1]
    # -q: nothing; -v: the message as it comes, then the end line with the time only
    assert stuff(SMALL + ["-o", str(out), "-q"]) == 0
    assert capsys.readouterr().err == ""
    assert stuff(SMALL + ["-o", str(out), "-v"]) == 0
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 3 and "galaxies" in err[1] and re.search(r"end \d+\.\d s$", err[2])
    assert "BLAS via" in err[0]


def test_a_failure_is_recorded_for_the_grid(tmp_path, capsys, monkeypatch):
    record = tmp_path / "failed.json"
    monkeypatch.setenv("KSB_FAILURE_FILE", str(record))
    assert stuff(SMALL + ["-o", str(tmp_path / "c.fits")]) == 0
    assert not record.exists()
    capsys.readouterr()
    assert stuff(SMALL + ["-o", str(tmp_path / "c.fits"), "--g1", "0.8", "--g2", "0.7"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1  # off a terminal too, bad input is one line: no start line
    err = err[0]
    rec = json.loads(record.read_text())
    assert rec["step"] == "ksb-stuff" and rec["status"] == 2
    assert err == f"ksb-stuff: error: {rec['error']}" and "below 1" in rec["error"]


SLOW_TOOL = textwrap.dedent("""
    import sys, time
    from ksb.cli.common import Tool
    from ksb.fits import atomic_output

    def run(r):
        with atomic_output(r.output) as tmp:
            open(tmp, "w").write("half")
            print("writing", flush=True)
            time.sleep(60)

    sys.exit(Tool("slow", "slow", "sleeps", [], (), run).main(["-o", sys.argv[1]]))
""")


def test_sigterm_unwinds_leaving_no_temporary_file(tmp_path):
    out = tmp_path / "out.txt"
    p = subprocess.Popen([sys.executable, "-c", SLOW_TOOL, str(out)], stdout=subprocess.PIPE,
                         stderr=subprocess.PIPE, text=True)
    assert p.stdout.readline().strip() == "writing"
    assert [f for f in os.listdir(tmp_path) if f.endswith(".tmp")]
    p.send_signal(signal.SIGTERM)
    t0 = time.time()
    _, err = p.communicate(timeout=30)
    assert time.time() - t0 < 20
    assert p.returncode == 143 and "slow: error: terminated" in err
    assert re.match(rf"{STAMP} slow: start -> ", err)  # a cancelled task says what it did
    assert os.listdir(tmp_path) == []


@pytest.mark.parametrize("bad", ["0", "two"])
def test_threads_must_be_a_positive_integer(tmp_path, capsys, bad):
    assert stuff(SMALL + ["-o", str(tmp_path / "c.fits"), "--threads", bad]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("ksb-stuff: error: ") and "--threads" in err[0]


def test_progress_lines_off_a_terminal_only_with_verbose(monkeypatch):
    monkeypatch.setattr(progress, "BATCH_INTERVAL", 0.0)
    for verbose, expect in ((False, 0), (True, 3)):
        progress.set_verbose(verbose)
        stream = io.StringIO()  # not a terminal
        with progress.Progress(3, "measure", stream=stream) as bar:
            for _ in range(3):
                bar.update()
        lines = stream.getvalue().splitlines()
        assert len(lines) == expect, lines
        assert all(re.match(rf"{STAMP} measure: \d/3 ", line) for line in lines)
    progress.set_verbose(False)
