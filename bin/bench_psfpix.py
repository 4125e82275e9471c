#!/usr/bin/env python
"""make bench-psfpix: ksb-psffit's pixel PSF model against PSFEx, both against the true PSF.

The benchmark is ksb.bench.psfpix; --help for its options.
"""
import sys

from ksb.bench import one_core

one_core()  # before numpy is imported
from ksb.bench.psfpix import main  # noqa: E402

sys.exit(main())
