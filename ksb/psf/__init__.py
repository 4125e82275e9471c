"""The PSF of KSB: star selection, the q* and P*sh/P*sm model, its fit and file.

Erben et al. (2001), steps 5 and 6 of sect. 5:

* :mod:`ksb.psf.stars`: the stellar locus in the r_h - magnitude diagram and
  the stars inside it (saturated ones rejected);
* :mod:`ksb.psf.model`: :class:`PSFModel` -- q*(x, y) polynomials and
  <tr P*sh / tr P*sm>(rg) -- with the sign conventions of the correction;
* :mod:`ksb.psf.fit`: :func:`build`, ksb-psffit's kernel: the clipped q*
  fit and the stars remeasured at the filter scales;
* :mod:`ksb.psf.file`: the PSF model file (:func:`read`, :func:`write`).
"""

from .file import read, write
from .fit import FitConfig, build
from .model import (
    Normalisation,
    PSFModel,
    PshPsmTable,
    anisotropy_correction,
    q_star,
    trace_ratio,
)
from .stars import Locus, StarCandidates, StarSelectConfig, locus_stars

__all__ = [
    "FitConfig",
    "Locus",
    "Normalisation",
    "PSFModel",
    "PshPsmTable",
    "StarCandidates",
    "StarSelectConfig",
    "anisotropy_correction",
    "build",
    "locus_stars",
    "q_star",
    "read",
    "trace_ratio",
    "write",
]
