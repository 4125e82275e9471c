"""Command-line front ends: one module per tool, all built on :mod:`.common`.

Each module is thin: parse options (``ksb.config``), read FITS
(``ksb.fits``), call the numerical function, write FITS with provenance.
Only this package imports click.

Besides the six console scripts of the chain, the experiments' command
lines (run by ``bin/``): :mod:`.skytable`, :mod:`.report` and :mod:`.slurmgrid` on the same
:class:`~.common.Tool` frame, and :mod:`.gauss` (argparse: it writes a
directory of tables).
"""

from ..threads import preset_environment

# before the tool modules import numpy: its BLAS reads its thread count once
preset_environment()
