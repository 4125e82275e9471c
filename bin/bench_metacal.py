#!/usr/bin/env python
"""make bench-metacal: ksb-metacal galaxies per second on one core, against a GalSim peer.

The benchmark is ksb.bench.metacal; --help for its options.
"""
import sys

from ksb.bench import one_core

one_core()  # before numpy is imported
from ksb.bench.metacal import main  # noqa: E402

sys.exit(main())
