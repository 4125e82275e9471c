#!/usr/bin/env python
"""make bench-scaling: time and peak memory of ksb-skymaker, -findpeaks, -measure vs image size.

The benchmark is ksb.bench.scaling; --help for its options.
"""
import sys

from ksb.bench.scaling import main

sys.exit(main())
