"""Test set-up: the GalSim field helpers in this directory are importable."""

import os
import sys

sys.path.insert(0, os.path.dirname(__file__))
