#!/usr/bin/env python
"""make bench-shear: m and c of ksb-shear on 2048^2 GalSim fields, four PSFs.

The benchmark is ksb.bench.shear; --help for its options.
"""
import sys

from ksb.bench.shear import main

sys.exit(main())
