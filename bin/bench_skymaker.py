#!/usr/bin/env python
"""make bench-skymaker: ksb-skymaker speed, the GalSim peer, the paper's table 2.

The benchmark is ksb.bench.skymaker; --help for its options.
"""
import sys

from ksb.bench.skymaker import main

sys.exit(main())
