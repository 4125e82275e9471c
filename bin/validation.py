#!/usr/bin/env python
"""make validation: the validation page from a grid (ksb.cli.validation; --help)."""
import sys

from ksb.cli.validation import main

sys.exit(main())
