"""Test set-up: a fresh table cache for the run.

The shared test objects (GalSim fields, Gaussian mixtures, the chain
driver) are the importable :mod:`ksb.testing`.
"""

import os
import tempfile

# the on-disk table cache (ksb.cache) of a test run is its own, and starts empty
os.environ["KSB_CACHE"] = tempfile.mkdtemp(prefix="ksb-test-cache-")
