"""ksb: weak-lensing shear with the KSB method, as set out by Erben et al. (2001).

The chain, one console script per step (see README.md)::

    ksb-stuff -> ksb-skymaker -> ksb-findpeaks -> ksb-measure -> ksb-psffit -> ksb-shear

Every numerical step is an importable function on arrays; the ``ksb.cli``
modules are thin wrappers that read FITS, call it, and write FITS.
"""

__version__ = "0.1.0"
