"""The PSF model of KSB: q*(x, y) and <tr P*sh / tr P*sm>(rg) (Erben et al. 2001).

Signs and normalisation.  With the moments of :mod:`ksb.moments` a small
anisotropic smearing kernel with p_a = int q phi2_a changes chi by
``+P^sm p``.  A star is a point smeared by the PSF: its isotropic part
leaves chi* = 0, so chi* = P*sm p and the *stellar anisotropy kernel* is

    q* = (P*sm)^-1 chi*                                  (eq. (5))

(units pix^2, because P^sm is in pix^-2).  A galaxy smeared by the same
PSF has chi = chi^0 + P^g g + P^sm q*, so the anisotropy correction is
``chi^aniso = chi - P^sm q*`` (:mod:`ksb.shear`).  The paper prints
q* = (P*sm)^-1 chi* together with chi^aniso = chi + P^sm q*, which is
inconsistent with its own eq. (4); the test that settles
it is that the corrected stars have zero mean ellipticity.

This module holds the model and its sign conventions: :func:`q_star`,
:func:`anisotropy_correction`, :func:`trace_ratio`, the 2-D polynomials and
:class:`PSFModel`, which evaluates q*(x, y) anywhere and interpolates
<tr P*sh / tr P*sm> to any rg.  The fit that makes a model from the stars
is :mod:`ksb.psf.fit`, its file :mod:`ksb.psf.file`.

Polynomial coordinates are normalised, u = (x - XOFF) / XSCALE and
v = (y - YOFF) / YSCALE with XOFF = (NAXIS1 + 1) / 2, XSCALE = NAXIS1 / 2,
so that u, v run over [-1, 1] across the image and the fit is well
conditioned.
"""

from dataclasses import dataclass, field

import numpy as np

from .. import tensors
from ..errors import KsbValueError


def poly_terms(order):
    """Exponents (i, j) of u^i v^j with i + j <= order, by total degree."""
    return [(d - j, j) for d in range(order + 1) for j in range(d + 1)]


def design_matrix(u, v, terms):
    """(N, nterm) matrix of u^i v^j."""
    u = np.asarray(u, dtype=float)
    v = np.asarray(v, dtype=float)
    return np.stack([u**i * v**j for i, j in terms], axis=-1)


@dataclass
class Normalisation:
    """x, y -> u, v = (x - xoff) / xscale, (y - yoff) / yscale."""

    xoff: float
    xscale: float
    yoff: float
    yscale: float

    @classmethod
    def for_image(cls, shape):
        """Map the image (shape (ny, nx), FITS coordinates) onto [-1, 1]^2."""
        ny, nx = shape
        return cls(0.5 * (nx + 1), 0.5 * nx, 0.5 * (ny + 1), 0.5 * ny)

    def __call__(self, x, y):
        return ((np.asarray(x, dtype=float) - self.xoff) / self.xscale,
                (np.asarray(y, dtype=float) - self.yoff) / self.yscale)


def q_star(e, psm):
    """Stellar anisotropy kernel q* = (P*sm)^-1 chi* (pix^2), per star.

    Parameters
    ----------
    e : ndarray (N, 2)
        chi* of the stars.
    psm : ndarray (N, 2, 2)
        P*sm of the stars (pix^-2).
    """
    return tensors.solve(psm, e)


@dataclass
class PshPsmTable:
    """<tr P*sh / tr P*sm> per filter scale (the PSHPSM table)."""

    rg: np.ndarray
    mean: np.ndarray
    sigma: np.ndarray
    err: np.ndarray
    nstar: np.ndarray


def trace_ratio(table):
    """tr[P^sh] / tr[P^sm] of each row (pix^2)."""
    with np.errstate(divide="ignore", invalid="ignore"):
        return (tensors.trace(tensors.from_columns(table, "psh"))
                / tensors.trace(tensors.from_columns(table, "psm")))


@dataclass
class PSFModel:
    """q*(x, y) polynomial and <tr P*sh / tr P*sm>(rg) table.

    Attributes
    ----------
    order : int
    terms : list of (i, j)
    coef : ndarray (nterm, 2)
    norm : Normalisation
    pshpsm : PshPsmTable
    image_shape : (ny, nx)
    sigma_q : ndarray (2,)
    meta : dict
        Header keywords of the model (locus bounds, counts, ...).
    pixel : ksb.psf.pixel.PixelPSF or None
        The pixel-level PSF model (metacalibration deconvolves by it).
    """

    order: int
    terms: list
    coef: np.ndarray
    norm: Normalisation
    pshpsm: PshPsmTable
    image_shape: tuple
    sigma_q: np.ndarray = field(default_factory=lambda: np.full(2, np.nan))
    meta: dict = field(default_factory=dict)
    q_scales: np.ndarray = None   # (S,) scales of the per-scale q* fits, or None
    q_coef: np.ndarray = None     # (S, nterm, 2); NaN rows where a scale had too few stars
    pixel: object = None          # ksb.psf.pixel.PixelPSF (HDU PSFPIX), or None

    def q(self, x, y):
        """q*(x, y) at 1-based FITS positions, shape (N, 2), pix^2."""
        u, v = self.norm(np.atleast_1d(x), np.atleast_1d(y))
        return design_matrix(u, v, self.terms) @ self.coef

    def q_at_scale(self, x, y, rg):
        """q*(x, y) of the stars measured with the weight scale ``rg`` (N, 2).

        Each filter scale has its own polynomial (fitted to the stars
        remeasured at that scale); between scales the polynomials' values
        are linearly interpolated in rg, outside them the end scales are
        used.  This is Hoekstra et al.'s (1998) choice of measuring the
        stellar quantities with the galaxy's weight, an alternative to the
        paper's q* at the stars' own scale (:meth:`q`).
        """
        if self.q_scales is None:
            raise KsbValueError("this PSF model has no per-scale q* fits (HDU QPOLYRG)", "q_scale")
        ok = np.isfinite(self.q_coef).all(axis=(1, 2))
        if not ok.any():
            raise KsbValueError("no filter scale had enough stars for a q* fit", "q_scale")
        scales = self.q_scales[ok]
        u, v = self.norm(np.atleast_1d(x), np.atleast_1d(y))
        a = design_matrix(u, v, self.terms)                     # (N, nterm)
        vals = np.einsum("nt,stc->nsc", a, self.q_coef[ok])     # (N, S, 2)
        rg = np.clip(np.asarray(rg, dtype=float), scales[0], scales[-1])
        k = np.clip(np.searchsorted(scales, rg, side="right") - 1, 0, max(len(scales) - 2, 0))
        if len(scales) == 1:
            return vals[:, 0, :]
        t = ((rg - scales[k]) / (scales[k + 1] - scales[k]))[:, None]
        rows = np.arange(len(rg))
        return (1 - t) * vals[rows, k] + t * vals[rows, k + 1]

    def pshpsm_at(self, rg):
        """<tr P*sh / tr P*sm> linearly interpolated to ``rg`` (pix^2).

        Outside the tabulated scales the end values are used (see
        :meth:`rg_outside`).  Scales without stars are skipped.
        """
        t = self.pshpsm
        ok = np.isfinite(t.mean) & (t.nstar > 0)
        if not ok.any():
            return np.full(np.shape(rg), np.nan)
        return np.interp(np.asarray(rg, dtype=float), t.rg[ok], t.mean[ok])

    def rg_outside(self, rg):
        """True where ``rg`` lies outside the scales of the PSHPSM table."""
        t = self.pshpsm
        ok = np.isfinite(t.mean) & (t.nstar > 0)
        if not ok.any():
            return np.ones(np.shape(rg), dtype=bool)
        rg = np.asarray(rg, dtype=float)
        return (rg < t.rg[ok].min()) | (rg > t.rg[ok].max())


def anisotropy_correction(e, psm, q):
    """chi^aniso = chi - P^sm q* (Erben et al. 2001, eq. (6), with the sign of this module).

    Parameters
    ----------
    e : ndarray (N, 2)
    psm : ndarray (N, 2, 2), pix^-2
    q : ndarray (N, 2), pix^2
    """
    return np.asarray(e, dtype=float) - tensors.matvec(psm, q)
