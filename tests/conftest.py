"""Test set-up: a fresh table cache for the run; the hostile-input fixture.

The shared test objects (GalSim fields, Gaussian mixtures, the chain
driver, the hostile files) are the importable :mod:`ksb.testing`.
"""

import os
import shutil
import tempfile

import pytest

# the on-disk table cache (ksb.cache) of a test run is its own, and starts empty
os.environ["KSB_CACHE"] = tempfile.mkdtemp(prefix="ksb-test-cache-")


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
