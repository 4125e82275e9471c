#!/usr/bin/env python
"""make bench-findpeaks: ksb-findpeaks against sep: speed and completeness.

The benchmark is ksb.bench.findpeaks; --help for its options.
"""
import sys

from ksb.bench import one_core

one_core()  # before numpy is imported
from ksb.bench.findpeaks import main  # noqa: E402

sys.exit(main())
