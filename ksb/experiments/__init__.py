"""The paper's experiments (Erben et al. 2001), as importable functions.

Each module is one experiment; the ``bin/`` scripts and ``make`` targets
are thin drivers over them.  Numerical modules do no file I/O; the
``*_report`` modules write the tables and figures.
"""
