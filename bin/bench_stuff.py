#!/usr/bin/env python
"""make bench-stuff: ksb-stuff counts and sizes against Stuff and the paper, speed.

The benchmark is ksb.bench.stuff; --help for its options.
"""
import sys

from ksb.bench.stuff import main

sys.exit(main())
