#!/usr/bin/env python
"""usage: gridprogress.py GRID TOTAL: fields done, on stderr (after each field of make grid)."""
import sys

from ksb.experiments.grid import report_progress

report_progress(sys.argv[1], int(sys.argv[2]))
