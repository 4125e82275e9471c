#!/usr/bin/env python
"""make slurm-bias: the shear-bias harness as a Slurm job array (ksb.cli.slurmbias; --help)."""
import sys

from ksb.cli.slurmbias import main

sys.exit(main())
