#!/usr/bin/env python
"""make bench-measure: ksb-measure against GalSim's hsm KSB: galaxies per second.

The benchmark is ksb.bench.measure; --help for its options.
"""
import sys

from ksb.bench import one_core

one_core()  # before numpy is imported
from ksb.bench.measure import main  # noqa: E402

sys.exit(main())
