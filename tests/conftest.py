"""Test set-up: a fresh table cache for the run; the hostile-input fixture; a
one-node Slurm for the tests of make slurm-grid and make slurm-bias.

The shared test objects (GalSim fields, Gaussian mixtures, the chain
driver, the hostile files) are the importable :mod:`ksb.testing`.
"""

import atexit
import os
import shutil
import subprocess
import tempfile

import pytest

# the on-disk table cache (ksb.cache) of a test run is its own, and starts empty
# and is removed when the run ends (each worker process has its own)
os.environ["KSB_CACHE"] = tempfile.mkdtemp(prefix="ksb-test-cache-")
atexit.register(shutil.rmtree, os.environ["KSB_CACHE"], ignore_errors=True)


@pytest.fixture(scope="session")
def hostile_fixture(tmp_path_factory):
    """The small valid chain and its hostile variants (ksb.testing.hostile), made once."""
    from ksb.testing import hostile
    return hostile.build(str(tmp_path_factory.mktemp("hostile") / "fixture"))


@pytest.fixture
def case_dir(hostile_fixture, tmp_path, monkeypatch):
    """A fresh copy of the hostile fixture for one case, the current directory."""
    d = tmp_path / "case"
    shutil.copytree(hostile_fixture, d, symlinks=True)
    monkeypatch.chdir(d)
    return str(d)


#: the small grid of the Make-chain tests: 640^2 fields, PSF_1, two shears, one image
CHAIN_ARGS = ["NPIX=640", "PSFS=1", "SHEARS=1 3", "N=1"]
ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


@pytest.fixture(scope="session")
def chain_reference(tmp_path_factory):
    """make table on the small grid in one go: (its directory, make's output).  The
    Make-chain tests (test_make_chain.py, test_hostile_chain.py) compare with it."""
    ref = tmp_path_factory.mktemp("grid") / "ref"
    cmd = ["make", "--no-print-directory", "-C", ROOT, "table", f"GRID={ref}", *CHAIN_ARGS]
    p = subprocess.run(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                       timeout=900, check=False)
    assert p.returncode == 0, p.stdout[-3000:]
    return ref, p.stdout


#: the local cluster's MaxArraySize: small, so that a few tasks make several arrays
SLURM_MAX_ARRAY = 3


@pytest.fixture(scope="session")
def cluster(tmp_path_factory):
    """A one-node Slurm (Debian's slurm-wlm and munge, :mod:`ksb.testing.slurm`),
    installed with apt-get when missing and this is root (as in CI); skipped
    with the reason otherwise, or with KSB_SLURM_TEST=0."""
    from ksb.testing import slurm as local_slurm

    if os.environ.get("KSB_SLURM_TEST") == "0":
        pytest.skip("KSB_SLURM_TEST=0")
    if os.geteuid() != 0:
        pytest.skip("a local Slurm needs root (slurmd runs as root): not root")
    why = local_slurm.ensure_installed(log=lambda m: print(f"slurm test: {m}"))
    if why:
        pytest.skip(why)
    c = local_slurm.LocalSlurm(tmp_path_factory.mktemp("slurm"), max_array=SLURM_MAX_ARRAY)
    try:
        c.start()
    except (RuntimeError, OSError, subprocess.SubprocessError) as exc:
        pytest.skip(f"Slurm did not start here: {' '.join(str(exc).split())[:500]}")
    yield c
    c.stop()
