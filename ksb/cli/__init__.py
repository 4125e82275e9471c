"""Command-line front ends: one module per tool, all built on :mod:`.common`.

Each module is thin: parse options (``ksb.config``), read FITS
(``ksb.fits``), call the numerical function, write FITS with provenance.
Only this package imports click.
"""
