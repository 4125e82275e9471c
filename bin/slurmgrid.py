#!/usr/bin/env python
"""make slurm-grid: the grid as Slurm job arrays (ksb.cli.slurmgrid; --help)."""
import sys

from ksb.cli.slurmgrid import main

sys.exit(main())
