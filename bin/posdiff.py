#!/usr/bin/env python
"""make posdiff: the paper's fig. 10 from a grid (ksb.cli.posdiff; --help)."""
import sys

from ksb.cli.posdiff import main

sys.exit(main())
