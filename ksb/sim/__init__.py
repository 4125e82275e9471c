"""Image simulation: galaxy catalogues (ksb-stuff) and images (ksb-skymaker).

The science lives in importable modules of this subpackage; the command-line
front ends are in :mod:`ksb.cli`.
"""
