"""The paper's object cuts (Erben et al. 2001, steps 3 and 4 of sect. 5).

Before stars or galaxies are used, objects "with obvious problems during the
analysis process" are removed:

1. closer than ``border`` rg (3) to the image border;
2. an eigenvalue A^2, B^2 of Q_ij (eq. (21)) not positive;
3. negative total flux;
4. peak-to-centroid offset ``dpos`` above ``max_dpos`` (0.1 px; the paper's
   fig. 10: an efficient way to reject blends, since the detection
   position comes from the smoothed and the centroid from the raw image);
5. a neighbour within ``neighbour`` rg (3) (step 4);

and, which the paper does not list because its catalogues had no such
rows, objects carrying any of the measurement / detection flags in
``reject_flags`` (off the image, masked or saturated pixels, no
convergence, no sky) or with non-finite ellipticity / polarisabilities.

Each cut can be switched off (``None``).  :func:`select` returns the
per-object reasons as :mod:`ksb.flags` bits and the number of objects each
cut removed, counted in the order above (each cut counts only the objects
that survived the previous ones, so the counts add up to the total cut).
"""

from dataclasses import dataclass

import numpy as np

from . import flags as F
from . import tensors
from .config import Config, param

#: measurement / detection flags that make an object unusable by default
DEFAULT_REJECT = F.mask("EDGE", "MASKED", "SATURATED", "NOCONVERGE", "WANDER", "NOSKY",
                        "DET_EDGE", "DET_MASKED", "DET_SATURATED")

#: the columns every cut needs
REQUIRED = ("x", "y", "rg", "e1", "e2", *tensors.columns("psm"), *tensors.columns("psh"),
            "flux", "flags")


@dataclass(frozen=True)
class SelectionConfig(Config):
    """Parameters of :func:`select` (the paper's cuts; 0 or None switches one off)."""

    border: float = param(3.0, "rg", "cut objects closer than this to the image border "
                          "(Erben et al. 2001, sect. 5, step 3; 0 = off)", ge=0.0,
                          le=100.0)
    max_dpos: float = param(0.1, "pix", "cut objects whose peak-to-centroid offset dpos "
                            "(ksb-measure --centroid) is above this (step 3; blends; 0 = off)",
                            ge=0.0, le=1000.0)
    neighbour: float = param(3.0, "rg", "cut objects with another object closer than this "
                             "(step 4; 0 = off)", ge=0.0, le=100.0)
    reject_flags: int = param(DEFAULT_REJECT, "", "cut objects with any of these flag bits "
                              "(see README; NEGEIG and NEGFLUX are always cut)", ge=0,
                              le=2**31 - 1)
    snr_min: float = param(None, "", "cut galaxies below this S/N (off by default: the paper "
                           "uses all objects, the weights take care of the noisy ones)", ge=0.0,
                           le=1e6)


@dataclass
class Selection:
    """Result of :func:`select`.

    Attributes
    ----------
    keep : ndarray of bool
        Objects passing every cut.
    reasons : ndarray of int32
        SEL_* / NEGEIG / NEGFLUX flag bits of the cuts each object fails
        (all that apply, not only the first).
    counts : dict
        Cut name -> number of objects it removed (sequential, in order).
    """

    keep: np.ndarray
    reasons: np.ndarray
    counts: dict


def _col(table, name, default=np.nan):
    if name in table.dtype.names:
        return np.asarray(table[name], dtype=float)
    return np.full(len(table), default)


def positions(table):
    """Centroid (x, y), falling back to the input position where it is NaN."""
    x, y = _col(table, "x"), _col(table, "y")
    xin, yin = _col(table, "xin"), _col(table, "yin")
    bad = ~(np.isfinite(x) & np.isfinite(y))
    x = np.where(bad, xin, x)
    y = np.where(bad, yin, y)
    return x, y


def border_distance(x, y, shape):
    """Distance (pixels) of 1-based (x, y) from the nearest image border.

    The image covers FITS coordinates 0.5 .. NAXIS + 0.5 on each axis.
    """
    ny, nx = shape
    return np.minimum.reduce([x - 0.5, nx + 0.5 - x, y - 0.5, ny + 0.5 - y])


def nearest_neighbour(x, y, among=None):
    """Distance from each object to the nearest other object (inf if alone).

    Objects without a finite position are neither neighbours nor measured.
    ``among`` (bool, optional): only these objects count as neighbours (each
    object is still measured against them).
    """
    from .neighbours import nearest
    n = len(x)
    d = np.full(n, np.inf)
    ok = np.isfinite(x) & np.isfinite(y)
    cand = ok if among is None else ok & np.asarray(among, dtype=bool)
    pts = np.column_stack([x[cand], y[cand]])
    if cand.sum() >= 2:
        d[cand], _ = nearest(pts)  # the nearest other object
    rest = ok & ~cand
    if rest.any() and cand.any():
        d[rest], _ = nearest(pts, np.column_stack([x[rest], y[rest]]))
    return d


def select(table, image_shape, cfg=None, mask=None):
    """Apply the paper's cuts to a SHAPES table.

    Parameters
    ----------
    table : structured ndarray
        ksb-measure output (columns :data:`REQUIRED`, plus ``dpos``,
        ``b2``, ``snr`` where those cuts are on).
    image_shape : (ny, nx)
        Shape of the measured image (for the border cut).
    cfg : SelectionConfig, optional
    mask : ndarray of bool, optional
        Only these rows are candidates (e.g. the stellar locus); all rows
        still count as neighbours.

    Returns
    -------
    Selection
    """
    cfg = cfg or SelectionConfig()
    n = len(table)
    x, y = positions(table)
    rg = _col(table, "rg")
    flags = np.asarray(table["flags"], dtype=np.int64)
    cand = np.ones(n, dtype=bool) if mask is None else np.asarray(mask, dtype=bool).copy()
    reasons = np.zeros(n, dtype=np.int32)
    fails = {}  # cut name -> bool array (True = cut)

    with np.errstate(invalid="ignore"):
        if cfg.border:
            fails["border"] = ~(border_distance(x, y, image_shape) >= cfg.border * rg)
            reasons[fails["border"]] |= F.SEL_BORDER
        b2 = _col(table, "b2", default=1.0)
        # |chi| >= 1 is a Q that is not positive definite, whatever the flags say
        # (a SHAPES table edited by hand: e1 = 1e30 gave a field mean of 1e30)
        chi = np.hypot(_col(table, "e1"), _col(table, "e2"))
        fails["negeig"] = ((flags & F.NEGEIG) != 0) | ~(b2 > 0) | (chi >= 1)
        reasons[fails["negeig"]] |= F.NEGEIG
        fails["negflux"] = ((flags & F.NEGFLUX) != 0) | ~(_col(table, "flux") > 0)
        reasons[fails["negflux"]] |= F.NEGFLUX
        if cfg.max_dpos:
            fails["dpos"] = ~(_col(table, "dpos", default=0.0) <= cfg.max_dpos)
            reasons[fails["dpos"]] |= F.SEL_DPOS
        if cfg.neighbour:
            fails["neighbour"] = ~(nearest_neighbour(x, y) >= cfg.neighbour * rg)
            reasons[fails["neighbour"]] |= F.SEL_NEIGHBOUR
        fails["flags"] = (flags & int(cfg.reject_flags)) != 0
        finite = np.isfinite(x) & np.isfinite(y) & np.isfinite(rg) & (rg > 0)
        for name in REQUIRED[3:-2]:
            finite &= np.isfinite(_col(table, name))
        fails["nonfinite"] = ~finite
        if cfg.snr_min is not None:
            fails["snr"] = ~(_col(table, "snr") >= cfg.snr_min)

    keep = cand.copy()
    counts = {}
    for name, bad in fails.items():
        counts[name] = int((keep & bad).sum())
        keep &= ~bad
    return Selection(keep=keep, reasons=reasons, counts=counts)
