"""KSB shear estimators, weights and field means (Erben et al. 2001, sect. 2.1).

For every galaxy (steps 7 and 8 of sect. 5):

* PSF anisotropy correction with the stellar kernel q*(x, y) of the PSF
  model (:mod:`ksb.psf.model` explains the sign)::

      chi^aniso = chi - P^sm q*(x, y)

* the pre-seeing shear polarisability (eq. (4)) with the
  scalar ratio of the stars' traces at the galaxy's rg, as the paper uses
  it (step 6: the mean of tr[P*sh] / tr[P*sm])::

      P^g = P^sh - P^sm <tr P*sh / tr P*sm>(rg)

* the tensor estimate g = (P^g)^-1 chi^aniso (eq. (11)) and the
  scalar one g = chi^aniso / P^g_s with P^g_s = tr(P^g) / 2
  (eq. (12));
* weights U = 1 / sigma_g^2, sigma_g^2 = (1/N) sum |g|^2 over the galaxy's
  N (20) nearest neighbours in the parameter space pi_U = (rg, S/N), with
  the distance of the paper's eq. (9) (sect. 2.1),
  d = sqrt(sum_i (pi_i^k - pi_i^l)^2) on rg in pixels and S/N as they are
  (the paper notes that rebinning would change the neighbours and leaves
  it there), separately for the tensor and the scalar estimate.  With
  ``knn_scale="spread"`` the axes are made comparable first: each is
  divided by its robust spread, S/N taken as log10(S/N) with
  ``snr_axis="log"`` (the chain's choice before the position-cut study,
  ``configs/chain-iterate.yaml``).  The galaxy itself is one of its N
  neighbours, which bounds the weight of a wild estimate by N / |g|^2
  (without it, one galaxy with a small |g| among wild neighbours takes a
  weight that moves a field mean by tens of per cent: measured on the
  SkyMaker grid);
* field means with the weighted mean of eq. (10), and errors from
  bootstrap resampling of the galaxies (sect. 4.2, 200
  resamplings), weights kept fixed.
"""

from dataclasses import dataclass, fields

import numpy as np

from . import schema, tensors
from ._modules import make_callable as _make_callable
from .config import Config, param
from .errors import KsbValueError
from .psf.model import anisotropy_correction
from .selection import select
from .sky import robust_sigma


def pre_seeing_polarisability(psh, psm, ratio):
    """P^g = P^sh - P^sm <tr P*sh / tr P*sm> (Erben et al. 2001, eq. (4)), (N, 2, 2)."""
    return psh - psm * np.asarray(ratio, dtype=float)[:, None, None]


def tensor_estimate(pg, e_aniso):
    """g = (P^g)^-1 chi^aniso (Erben et al. 2001, eq. (11)); NaN where P^g is singular."""
    return tensors.solve(pg, e_aniso)


def scalar_pg(pg):
    """P^g_s = tr(P^g) / 2 (Erben et al. 2001, eq. (12))."""
    return 0.5 * tensors.trace(pg)


def scalar_estimate(pg, e_aniso):
    """g = chi^aniso / P^g_s (Erben et al. 2001, eq. (12))."""
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.asarray(e_aniso, dtype=float) / scalar_pg(pg)[:, None]


def smooth_pg(rg, pg, k=20):
    """P^g_smooth: the element-wise median of P^g over the k nearest galaxies in rg.

    Erben et al. (2001, sect. 4.1, fig. 2) smooth P^g with the
    nearest-neighbour scheme of the weights and the median, and find P^g to
    depend mainly on the object size rg (a smoothing in rg alone being "as
    good as" one in rg and |chi|).  The tensor estimate inverts P^g per
    galaxy, and the inverse of a noisy matrix is biased high (E[1/P] >
    1/E[P]); the smoothed P^g is nearly noise-free.

    Parameters
    ----------
    rg : ndarray (N,)
    pg : ndarray (N, 2, 2)
    k : int
        Neighbours, the galaxy itself included.

    Returns
    -------
    ndarray (N, 2, 2)
    """
    from scipy.spatial import cKDTree
    rg = np.asarray(rg, dtype=float)
    n = len(rg)
    if n == 0:
        return np.asarray(pg, dtype=float).copy()
    _, idx = cKDTree(rg[:, None]).query(rg[:, None], k=min(int(k), n))
    idx = np.asarray(idx).reshape(n, -1)
    return np.median(np.asarray(pg, dtype=float)[idx], axis=1)


def _spread(v):
    s = robust_sigma(v)
    if not (np.isfinite(s) and s > 0):
        s = float(np.std(v)) if len(v) > 1 else 0.0
    return s if s > 0 else 1.0


def weight_space(rg, snr, snr_axis="log", scale="spread"):
    """The parameter space pi_U = (rg, S/N) for the neighbour search.

    S/N enters as log10(S/N) for ``snr_axis="log"``.  With
    ``scale="spread"`` each axis is divided by its robust spread
    (3-sigma-clipped standard deviation); with ``"none"`` the axes are
    taken as they are (rg in pixels), as in the paper's distance
    (sect. 2.1).

    Returns
    -------
    ndarray (N, 2)
    """
    rg = np.asarray(rg, dtype=float)
    snr = np.asarray(snr, dtype=float)
    if snr_axis == "log":
        with np.errstate(divide="ignore", invalid="ignore"):
            s = np.log10(np.where(snr > 0, snr, np.nan))
    elif snr_axis == "linear":
        s = snr
    else:
        raise KsbValueError(f"must be 'log' or 'linear', not {snr_axis!r}", "snr_axis")
    if scale == "none":
        return np.column_stack([rg, s])
    if scale != "spread":
        raise KsbValueError(f"must be 'spread' or 'none', not {scale!r}", "knn_scale")
    return np.column_stack([rg / _spread(rg), s / _spread(s)])


def knn_weights(points, g, k=20):
    """U = 1 / sigma_g^2 with sigma_g^2 = mean |g|^2 of the k nearest neighbours.

    Parameters
    ----------
    points : ndarray (N, M)
        Scaled parameter space (:func:`weight_space`).
    g : ndarray (N, 2)
        Shear estimates.
    k : int
        Neighbours, the galaxy itself included (fewer if N < k).

    Returns
    -------
    ndarray (N,)
    """
    from .neighbours import knn
    n = len(points)
    if n == 0:
        return np.zeros(0)
    k = int(min(k, n))
    _, idx = knn(points, k)  # cKDTree's neighbours, without importing scipy.spatial
    g2 = (np.asarray(g, dtype=float) ** 2).sum(axis=1)
    sigma2 = g2[idx].mean(axis=1)
    with np.errstate(divide="ignore"):
        return 1.0 / sigma2


def weighted_mean(g, w):
    """<g> = sum g U / sum U (Erben et al. 2001, eq. (10)).

    The equation's error sigma^2 = 1 / sum U holds only for weights that are
    absolute inverse variances; as the paper does, errors come from the
    bootstrap (:func:`bootstrap_means`).
    """
    w = np.asarray(w, dtype=float)
    return (np.asarray(g, dtype=float) * w[:, None]).sum(axis=0) / w.sum()


def bootstrap_means(estimates, nboot=200, rng=None, chunk_entries=4_000_000):
    """Weighted means of bootstrap resamplings of the galaxies.

    Each resampling draws N galaxies out of N with replacement (the
    paper's sect. 4.2); all estimators are resampled with the
    same draws.  Draws are an (Nboot, N) index matrix, processed in
    chunks of about ``chunk_entries`` entries.

    Parameters
    ----------
    estimates : sequence of (g (N, 2), w (N,))
        The estimators to resample together.
    nboot : int
    rng : numpy.random.Generator

    Returns
    -------
    list of ndarray (nboot, 2): the resampled weighted means per estimator
    """
    rng = rng if rng is not None else np.random.default_rng(0)
    n = len(estimates[0][1])
    out = [np.full((nboot, 2), np.nan) for _ in estimates]
    if n == 0 or nboot == 0:
        return out
    prepared = [(np.asarray(w, dtype=float), np.asarray(g, dtype=float)
                 * np.asarray(w, dtype=float)[:, None]) for g, w in estimates]
    step = max(1, int(chunk_entries // n))
    for b0 in range(0, nboot, step):
        nb = min(step, nboot - b0)
        idx = rng.integers(0, n, size=(nb, n))
        for k, (w, gw) in enumerate(prepared):
            sw = w[idx].sum(axis=1)
            with np.errstate(invalid="ignore", divide="ignore"):
                out[k][b0:b0 + nb, 0] = gw[idx, 0].sum(axis=1) / sw
                out[k][b0:b0 + nb, 1] = gw[idx, 1].sum(axis=1) / sw
    return out


def bootstrap_error(means):
    """sigma^2 = (1/Nboot) sum (g_boot - <g_boot>)^2 (Erben et al. 2001, sect. 4.2)."""
    return np.sqrt(np.nanmean((means - np.nanmean(means, axis=0)) ** 2, axis=0))


@dataclass(frozen=True)
class ShearConfig(Config):
    """Parameters of :func:`estimate`: the ksb-shear options besides the cuts
    of :class:`ksb.selection.SelectionConfig`.  ``seed`` (of the bootstrap)
    is the tool's --seed."""

    rh_min: float = param(None, "pix", "galaxies have r_h above this; default: the upper "
                          "edge of the stellar locus in PSFMODEL (RHMAX)", ge=0.0,
                          le=1000.0)
    mag_min: float = param(None, "mag", "galaxies are fainter than this; default: the "
                           "saturation magnitude in PSFMODEL (MAGSAT) if ksb-psffit found one",
                           ge=-100.0, le=100.0)
    pg_min: float = param(None, "", "cut galaxies with P^g_s = tr(P^g)/2 at or below this "
                          "(0: the P^g <= 0 objects, which carry no shear signal, Erben et al. "
                          "2001, sect. 4.1); default: no cut, the paper's SkyMaker analysis "
                          "estimates the shear of every galaxy (sect. 5, step 7)",
                          ge=-10.0, le=10.0)
    q_scale: str = param("star", "", "q* for the anisotropy correction: 'star' = measured at "
                         "the stars' own scale (Erben et al. 2001), 'rg' = the stars "
                         "remeasured with the galaxy's weight scale (Hoekstra et al. 1998; "
                         "PSFMODEL's QPOLYRG, interpolated in rg)", choices=("star", "rg"))
    pg_smooth: str = param("none", "", "P^g per galaxy: 'none' = raw (the paper's final "
                           "choice), 'rg' = its median over the pg_knn nearest galaxies in rg "
                           "(the paper's P^g_smooth, sect. 4.1), which removes the noise bias "
                           "of the tensor inverse", choices=("none", "rg"))
    pg_knn: int = param(20, "", "neighbours in rg for --pg-smooth rg", ge=1, le=10000)
    knn: int = param(20, "", "neighbours N in (rg, S/N) for the weights U = 1/sigma_g^2, "
                     "the galaxy itself included (Erben et al. 2001, sect. 5: 20)", ge=1,
                     le=10000)
    knn_scale: str = param("none", "", "axes of the weight space: 'none' = rg (pix) and "
                           "S/N as they are, the paper's distance (sect. 2.1); 'spread' = "
                           "each divided by its robust spread", choices=("none", "spread"))
    snr_axis: str = param("linear", "", "S/N axis of the weight space: S/N (the paper's) "
                          "or log10(S/N)", choices=("log", "linear"))
    nboot: int = param(200, "", "bootstrap resamplings for the errors of the field means",
                       ge=2, le=100000)
    seed: int = 0


@dataclass
class Galaxies:
    """Per-galaxy quantities of :func:`galaxy_shears` (arrays over the galaxies)."""

    q: np.ndarray          # (N, 2) q*(x, y)
    e_aniso: np.ndarray    # (N, 2)
    ratio: np.ndarray      # (N,) <tr P*sh / tr P*sm>(rg)
    pg: np.ndarray         # (N, 2, 2)
    pg_s: np.ndarray       # (N,)
    g: np.ndarray          # (N, 2) tensor
    g_s: np.ndarray        # (N, 2) scalar

    @classmethod
    def from_pg(cls, q, e_aniso, ratio, pg):
        """Both estimates from chi^aniso and P^g (Erben et al. 2001, eqs. (11) and (12))."""
        return cls(q=q, e_aniso=e_aniso, ratio=ratio, pg=pg, pg_s=scalar_pg(pg),
                   g=tensor_estimate(pg, e_aniso), g_s=scalar_estimate(pg, e_aniso))

    def finite(self):
        """Galaxies whose tensor and scalar estimates are both finite."""
        return np.isfinite(self.g).all(axis=1) & np.isfinite(self.g_s).all(axis=1)

    def take(self, sel):
        """The galaxies selected by the boolean or index array ``sel``."""
        return Galaxies(**{f.name: getattr(self, f.name)[sel] for f in fields(self)})


def galaxy_shears(table, model, q_scale="star"):
    """Anisotropy correction, P^g and both estimates for the rows of ``table``.

    Parameters
    ----------
    table : structured ndarray
        SHAPES rows (x, y, rg, e1, e2, psm.., psh..).
    model : ksb.psf.model.PSFModel
    q_scale : str
        "star": q* measured at the stars' own scale (Erben et al.); "rg":
        q* of the stars measured with the galaxy's weight scale (Hoekstra
        et al. 1998), interpolated between the filter scales.
    """
    e = np.column_stack([table["e1"], table["e2"]]).astype(float)
    psm = tensors.from_columns(table, "psm")
    psh = tensors.from_columns(table, "psh")
    if not len(table):
        q = np.zeros((0, 2))
    elif q_scale == "rg":
        q = model.q_at_scale(table["x"], table["y"], table["rg"])
    else:
        q = model.q(table["x"], table["y"])
    e_aniso = anisotropy_correction(e, psm, q)
    ratio = model.pshpsm_at(table["rg"])
    pg = pre_seeing_polarisability(psh, psm, ratio)
    return Galaxies.from_pg(q, e_aniso, ratio, pg)


@dataclass
class FieldShear:
    """Field means and bootstrap errors of both estimators."""

    g: np.ndarray            # (2,) tensor weighted mean
    g_err: np.ndarray        # (2,) bootstrap error
    g_s: np.ndarray          # (2,) scalar
    g_s_err: np.ndarray
    w: np.ndarray            # (N,) tensor weights
    w_s: np.ndarray          # (N,) scalar weights
    ngal: int


def field_shear(rg, snr, g, g_s, cfg=None):
    """Weights, weighted means and bootstrap errors for the selected galaxies.

    Parameters
    ----------
    rg, snr : ndarray (N,)
    g, g_s : ndarray (N, 2)
        Tensor and scalar estimates (finite).
    cfg : ShearConfig
    """
    cfg = cfg or ShearConfig()
    n = len(rg)
    if n == 0:
        nan = np.full(2, np.nan)
        return FieldShear(nan, nan, nan, nan, np.zeros(0), np.zeros(0), 0)
    pts = weight_space(rg, snr, cfg.snr_axis, cfg.knn_scale)
    w = knn_weights(pts, g, cfg.knn)
    w_s = knn_weights(pts, g_s, cfg.knn)
    mean = weighted_mean(g, w)
    mean_s = weighted_mean(g_s, w_s)
    rng = np.random.default_rng(cfg.seed)
    boot = bootstrap_means([(g, w), (g_s, w_s)], cfg.nboot, rng)
    return FieldShear(g=mean, g_err=bootstrap_error(boot[0]), g_s=mean_s,
                      g_s_err=bootstrap_error(boot[1]), w=w, w_s=w_s, ngal=n)


def estimate(shapes, model, selection_cfg=None, cfg=None):
    """Select the galaxies of a SHAPES table and estimate the field's shear.

    Parameters
    ----------
    shapes : structured ndarray
        ksb-measure output.
    model : ksb.psf.model.PSFModel
    selection_cfg : ksb.selection.SelectionConfig
        The paper's step-3/4 cuts.
    cfg : ShearConfig
        With ``rh_min`` None, galaxies have r_h above the upper edge of the
        stellar locus recorded in the PSF model (``RHMAX``); with
        ``mag_min`` None, they are fainter than the magnitude where the star
        selection found saturation (``MAGSAT``), if it did.

    Returns
    -------
    table : structured ndarray, ``shear`` schema, one row per galaxy
    field : FieldShear
    counts : dict
        Cut name -> objects removed (sequential; see :mod:`ksb.selection`).
    """
    cfg = cfg or ShearConfig()
    rh_min, mag_min = cfg.rh_min, cfg.mag_min
    sel = select(shapes, model.image_shape, selection_cfg)
    keep = sel.keep.copy()
    counts = dict(sel.counts)
    rh = np.asarray(shapes["rh"], dtype=float)
    mag = np.asarray(shapes["mag"], dtype=float)
    if rh_min is None:
        rh_min = model.meta.get("rh_max", np.nan)
    if mag_min is None:
        mag_min = model.meta.get("mag_sat", np.nan)
    with np.errstate(invalid="ignore"):
        cut = ~(rh > rh_min) if np.isfinite(rh_min) else ~np.isfinite(rh)
        counts["locus"] = int((keep & cut).sum())
        keep &= ~cut
        if mag_min is not None and np.isfinite(mag_min):
            cut = ~(mag > mag_min)
            counts["saturated"] = int((keep & cut).sum())
            keep &= ~cut
    rows = shapes[keep]
    gal = galaxy_shears(rows, model, cfg.q_scale)
    with np.errstate(invalid="ignore"):
        bad = ~gal.finite()
        if cfg.pg_min is not None:
            bad |= ~(gal.pg_s > cfg.pg_min)
        snr = np.asarray(rows["snr"], dtype=float)
        # the weights need a place in (rg, S/N)
        nosnr = ~bad & ~(np.isfinite(snr) & ((snr > 0) if cfg.snr_axis == "log" else True))
    counts["pg"] = int(bad.sum())
    counts["nosnr"] = int(nosnr.sum())
    good = ~(bad | nosnr)
    rows, gal = rows[good], gal.take(good)
    if cfg.pg_smooth == "rg":
        gal = Galaxies.from_pg(gal.q, gal.e_aniso, gal.ratio,
                               smooth_pg(rows["rg"], gal.pg, cfg.pg_knn))
        ok = gal.finite()
        counts["pg"] += int((~ok).sum())
        rows, gal = rows[ok], gal.take(ok)
    fs = field_shear(rows["rg"], rows["snr"], gal.g, gal.g_s, cfg)
    # the galaxies keep every SHAPES column too (IMCAT's carry-through)
    return schema.carry(shear_table(rows, gal, fs), rows), fs, counts


def shear_table(rows, gal, fs):
    """The ``shear`` schema table from SHAPES rows and their estimates."""
    out = schema.empty("shear", len(rows))
    for name in ("id", "x", "y", "rg", "snr", "mag", "rh", "e1", "e2", "flags"):
        out[name] = rows[name]
    out["q1"], out["q2"] = gal.q[:, 0], gal.q[:, 1]
    out["e1_aniso"], out["e2_aniso"] = gal.e_aniso[:, 0], gal.e_aniso[:, 1]
    out["pshpsm"] = gal.ratio
    tensors.to_columns(gal.pg, "pg", out)
    out["pg"] = gal.pg_s
    out["g1"], out["g2"] = gal.g[:, 0], gal.g[:, 1]
    out["g1_scalar"], out["g2_scalar"] = gal.g_s[:, 0], gal.g_s[:, 1]
    out["weight"], out["weight_scalar"] = fs.w, fs.w_s
    return out


# ksb.shear(shapes, model, ...) is the API function (ksb.api.shear)
_make_callable(__name__, "shear")
