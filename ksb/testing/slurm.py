"""A one-node Slurm cluster on this machine, for the tests of make slurm-grid.

Debian's ``slurm-wlm`` and ``munge``: munged, slurmctld and slurmd, started
by :meth:`LocalSlurm.start` with a configuration written into a directory
of their own (key, sockets, state, spool, logs, free TCP ports), so that
nothing of the system's is used or changed, and stopped by
:meth:`LocalSlurm.stop`.  Clients (sbatch, squeue, ...) find the cluster
through ``SLURM_CONF`` (:meth:`LocalSlurm.env`).  The node has this
process's CPUs; jobs are pinned to theirs (``task/affinity``), so a task's
``os.sched_getaffinity`` is its allocation.

slurmd runs as root.  :func:`ensure_installed` installs the packages with
apt-get when they are missing and this is root (as in CI).

By hand (the wall-time comparison of the README)::

    python -m ksb.testing.slurm start DIR   # prints: export SLURM_CONF=...
    python -m ksb.testing.slurm stop DIR
"""

import os
import shutil
import signal
import socket
import subprocess
import sys
import time

DAEMONS = ("munged", "slurmctld", "slurmd", "sbatch", "squeue", "scontrol", "scancel", "sinfo")
PACKAGES = ("slurm-wlm", "munge")

CONF = """\
ClusterName=ksbtest
SlurmctldHost={host}(127.0.0.1)
SlurmctldPort={ctld_port}
SlurmdPort={d_port}
SlurmUser=root
SlurmdUser=root
AuthType=auth/munge
AuthInfo=socket={d}/munge/socket
CredType=cred/munge
StateSaveLocation={d}/state
SlurmdSpoolDir={d}/spool
SlurmctldPidFile={d}/slurmctld.pid
SlurmdPidFile={d}/slurmd.pid
SlurmctldLogFile={d}/log/slurmctld.log
SlurmdLogFile={d}/log/slurmd.log
ProctrackType=proctrack/linuxproc
TaskPlugin=task/affinity
SelectType=select/cons_tres
SelectTypeParameters=CR_CPU
SchedulerType=sched/backfill
SchedulerParameters=sched_interval=2
JobCompType=jobcomp/none
AccountingStorageType=accounting_storage/none
MpiDefault=none
ReturnToService=2
KillWait=5
MaxArraySize={max_array}
NodeName={host} NodeAddr=127.0.0.1 CPUs={cpus} State=UNKNOWN
PartitionName=debug Nodes={host} Default=YES MaxTime=INFINITE State=UP
"""


def missing():
    """The Slurm and munge programs not on PATH (or in /usr/sbin)."""
    path = os.environ.get("PATH", "") + os.pathsep + "/usr/sbin:/sbin"
    return [p for p in DAEMONS if shutil.which(p, path=path) is None]


def ensure_installed(log=print):
    """"" when Slurm and munge are here (installed now with apt-get if this is
    root and they were not), else why they cannot be."""
    if not missing():
        return ""
    if os.geteuid() != 0 or shutil.which("apt-get") is None:
        return f"Slurm is not installed ({', '.join(missing())} missing) and this is not " \
               "root with apt-get to install it"
    env = dict(os.environ, DEBIAN_FRONTEND="noninteractive")
    cmd = ["apt-get", "install", "-y", "-q", "--no-install-recommends", *PACKAGES]
    log(f"installing {' '.join(PACKAGES)} with apt-get")
    for step in ([], [["apt-get", "update", "-q"]]):  # the package lists may be stale
        for extra in step:
            subprocess.run(extra, env=env, capture_output=True, timeout=600)
        res = subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=900)
        if res.returncode == 0 and not missing():
            return ""
    tail = " ".join((res.stderr or res.stdout).split()[-30:])
    return f"apt-get install {' '.join(PACKAGES)} failed: {tail}"


def _free_port():
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _sbin(name):
    return shutil.which(name, path=os.environ.get("PATH", "") + ":/usr/sbin:/sbin")


class LocalSlurm:
    """A one-node cluster whose files are all in ``directory``.

    Parameters
    ----------
    directory : str
        Made if missing.
    cpus : int, optional
        The node's CPUs; default this process's.
    max_array : int
        MaxArraySize.
    """

    def __init__(self, directory, cpus=None, max_array=1001):
        self.d = os.path.abspath(directory)
        self.cpus = cpus or len(os.sched_getaffinity(0))
        self.max_array = max_array
        self.conf = os.path.join(self.d, "slurm.conf")

    def env(self):
        """The environment for Slurm's clients (and make slurm-grid)."""
        return dict(os.environ, SLURM_CONF=self.conf)

    def _run(self, *argv, check=True, timeout=60):
        return subprocess.run(argv, env=self.env(), capture_output=True, text=True,
                              check=check, timeout=timeout)

    def start(self, timeout=60):
        """Write the configuration, start munged, slurmctld and slurmd; wait
        until the node is idle.  Raises RuntimeError (with the daemons' log
        lines) when it does not come up."""
        for sub in ("munge", "state", "spool", "log"):
            os.makedirs(os.path.join(self.d, sub), mode=0o700, exist_ok=True)
        key = os.path.join(self.d, "munge", "key")
        with open(key, "wb") as fh:
            fh.write(os.urandom(128))
        os.chmod(key, 0o600)
        m = os.path.join(self.d, "munge")
        self._run(_sbin("munged"), "--force", f"--socket={m}/socket", f"--key-file={key}",
                  f"--pid-file={m}/pid", f"--seed-file={m}/seed",
                  f"--log-file={self.d}/log/munged.log")
        with open(self.conf, "w") as fh:
            fh.write(CONF.format(host=socket.gethostname().split(".")[0], d=self.d,
                                 ctld_port=_free_port(), d_port=_free_port(),
                                 cpus=self.cpus, max_array=self.max_array))
        self._run(_sbin("slurmctld"), "-i", "-f", self.conf)
        self._run(_sbin("slurmd"), "-f", self.conf)
        t0 = time.time()
        while time.time() - t0 < timeout:
            out = self._run("sinfo", "-h", "-o", "%T", check=False).stdout.split()
            if out and all(s.startswith("idle") for s in out):
                return self
            time.sleep(0.5)
        self.stop()
        raise RuntimeError(f"the Slurm node did not come up in {timeout} s: {self.logs()}")

    def logs(self, lines=10):
        """The last lines of the daemons' logs, for a failure message."""
        out = []
        for name in ("munged", "slurmctld", "slurmd"):
            try:
                with open(os.path.join(self.d, "log", f"{name}.log")) as fh:
                    out.append(f"{name}: " + " | ".join(fh.read().splitlines()[-lines:]))
            except OSError:
                out.append(f"{name}: no log")
        return "\n".join(out)

    def _pid(self, name):
        try:
            with open(os.path.join(self.d, name)) as fh:
                return int(fh.read().strip())
        except (OSError, ValueError):
            return None

    def stop(self, timeout=30):
        """Stop slurmd, slurmctld and munged (by their pid files) and wait for them."""
        self._run("scontrol", "shutdown", check=False)
        pids = [p for p in (self._pid("slurmd.pid"), self._pid("slurmctld.pid"),
                            self._pid(os.path.join("munge", "pid"))) if p]
        t0 = time.time()
        for pid in pids:
            while _alive(pid) and time.time() - t0 < timeout:
                if pid == pids[-1]:  # munged last, when Slurm no longer needs it
                    _signal(pid, signal.SIGTERM)
                time.sleep(0.2)
            if _alive(pid):
                _signal(pid, signal.SIGKILL)

    def __enter__(self):
        return self.start()

    def __exit__(self, *exc):
        self.stop()
        return False


def _alive(pid):
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    # a zombie child of ours counts as gone
    try:
        with open(f"/proc/{pid}/stat") as fh:
            return fh.read().split(")")[-1].split()[0] != "Z"
    except OSError:
        return True


def _signal(pid, sig):
    try:
        os.kill(pid, sig)
    except ProcessLookupError:
        pass


def main(argv=None):
    """``python -m ksb.testing.slurm start|stop DIR``."""
    argv = sys.argv[1:] if argv is None else argv
    if len(argv) != 2 or argv[0] not in ("start", "stop"):
        print("usage: python -m ksb.testing.slurm start|stop DIR", file=sys.stderr)
        return 2
    cluster = LocalSlurm(argv[1])
    if argv[0] == "start":
        why = ensure_installed(log=lambda m: print(m, file=sys.stderr))
        if why:
            print(f"slurm: {why}", file=sys.stderr)
            return 2
        cluster.start()
        print(f"export SLURM_CONF={cluster.conf}")
    else:
        cluster.stop()
    return 0


if __name__ == "__main__":
    sys.exit(main())
