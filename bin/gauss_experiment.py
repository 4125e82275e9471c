#!/usr/bin/env python
"""make gauss: the Gaussian experiment of Erben et al. 2001, sect. 4 (ksb.cli.gauss; --help)."""
import sys

from ksb.cli.gauss import main

sys.exit(main())
