"""Test set-up: a fresh table cache for the run; the hostile-input fixture.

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
