#!/usr/bin/env python
"""make bench-chain: per-field cost of every step of the grid, the chain's 3 s, the 560-field projection.

The benchmark is ksb.bench.chain; --help for its options.
"""
import sys

from ksb.bench import one_core

one_core()

from ksb.bench.chain import main

sys.exit(main())
