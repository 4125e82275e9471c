#!/usr/bin/env python
"""make table: the paper's table 4 from a grid (ksb.cli.skytable; --help)."""
import sys

from ksb.cli.skytable import main

sys.exit(main())
