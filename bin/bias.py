#!/usr/bin/env python
"""make bias: m, c and PSF leakage alpha of the paper's estimators and the calibrated one.

The harness is ksb.bench.bias; --help for its options.
"""
import sys

from ksb.bench import one_core

one_core()  # before numpy is imported
from ksb.bench.bias import main  # noqa: E402

sys.exit(main())
