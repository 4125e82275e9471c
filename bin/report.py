#!/usr/bin/env python
"""make demo: input vs recovered shear of one field (ksb.cli.report; --help)."""
import sys

from ksb.cli.report import main

sys.exit(main())
