"""Test set-up: the GalSim field helpers in this directory are importable; a fresh
table cache for the run."""

import os
import sys
import tempfile

sys.path.insert(0, os.path.dirname(__file__))

# the on-disk table cache (ksb.cache) of a test run is its own, and starts empty
os.environ["KSB_CACHE"] = tempfile.mkdtemp(prefix="ksb-test-cache-")
