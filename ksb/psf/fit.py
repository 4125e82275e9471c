"""The PSF fit of ksb-psffit: q*(x, y) and <tr P*sh / tr P*sm>(rg) from the stars.

Steps 5 and 6 of Erben et al. (2001, sect. 5), after the star
selection of :mod:`ksb.psf.stars`:

* the q* of each star and the 2-D polynomial fit of each component, with
  the paper's clipping (step 5): fit, estimate
  sigma_qj = sqrt(chi^2_j,min / (N* - 1)), reject the stars deviating by
  more than ``clip_nsigma`` (1) sigma in either component, refit;
* the P*sh / P*sm table: the kept stars remeasured at filter scales
  rg = 1..9 px (step 6), the stars with problems at a scale dropped (the
  cuts of step 3, :mod:`ksb.selection`), and the mean of
  tr[P*sh] / tr[P*sm] with its scatter and count at every scale; the q*
  polynomial of the same stars at every scale (ksb-shear --q-scale rg).

:func:`build` chains the steps into the :class:`ksb.psf.model.PSFModel`.
"""

from dataclasses import dataclass, replace

import numpy as np

from .. import flags as F
from .. import schema, tensors
from ..config import Config, param
from ..errors import ConfigError, InputError
from ..selection import select
from .model import (
    Normalisation,
    PSFModel,
    PshPsmTable,
    anisotropy_correction,
    design_matrix,
    poly_terms,
    q_star,
    trace_ratio,
)
from .stars import locus_stars


@dataclass
class QFit:
    """Result of :func:`fit_q`."""

    coef: np.ndarray          # (nterm, 2): coefficients of q1, q2
    terms: list               # [(i, j), ...]
    used: np.ndarray          # (N,) bool: stars in the final fit
    clipped: np.ndarray       # (N,) bool: stars removed by the clipping
    sigma: np.ndarray         # (2,) sigma_qj of the final fit


def _lstsq(a, b):
    coef, *_ = np.linalg.lstsq(a, b, rcond=None)
    return coef


def min_stars(order):
    """The fewest stars a q* polynomial of ``order`` is fitted to: as many as its
    terms (the fewest that determine it), before and after the clipping alike
    (one number in both messages; the clipping always allowed this many)."""
    return len(poly_terms(order))


def fit_q(u, v, q, order=2, clip_nsigma=1.0, clip_iter=1, source="stars"):
    """Fit q*_1(u, v) and q*_2(u, v) with 2-D polynomials, clipping outliers.

    The paper's rule (step 5): chi^2_j = sum_i (q*_j,i - p_j(u_i, v_i))^2,
    sigma_qj = sqrt(chi^2_j,min / (N* - 1)); stars deviating by more than
    ``clip_nsigma`` sigma_qj in *either* component are rejected and the
    fit is repeated (``clip_iter`` times; the paper: once).

    Parameters
    ----------
    u, v : ndarray (N,)
        Normalised star positions.
    q : ndarray (N, 2)
        q* of the stars (rows with NaN are ignored).
    order : int
        Polynomial order (2: six coefficients per component).
    clip_nsigma : float or None
        Rejection threshold; None or 0 disables the clipping.
    clip_iter : int
        Number of reject-and-refit rounds.
    source : str
        Name for error messages.

    Returns
    -------
    QFit

    Raises
    ------
    InputError
        Fewer stars than the polynomial needs (before or after clipping).
    """
    terms = poly_terms(order)
    finite = np.isfinite(u) & np.isfinite(v) & np.isfinite(q).all(axis=1)
    used = finite.copy()
    need = min_stars(order)
    if used.sum() < need:
        raise InputError(f"{int(used.sum())} stars with a usable q*: a polynomial of order "
                         f"{order} needs at least {need}; lower --order or check the star "
                         "selection (--rh-min/--rh-max/--mag-bright/--mag-faint)", source)
    a = design_matrix(u, v, terms)
    coef = _lstsq(a[used], q[used])

    def sigma_of(sel, c):
        res = q[sel] - a[sel] @ c
        return np.sqrt((res**2).sum(axis=0) / max(sel.sum() - 1, 1))

    sigma = sigma_of(used, coef)
    if clip_nsigma:
        for _ in range(int(clip_iter)):
            res = np.abs(q - a @ coef)
            # rounding-level slack, so that an exact fit (sigma = 0) rejects nobody
            slack = 1e-12 * np.nanmax(np.abs(q[used]), axis=0)
            with np.errstate(invalid="ignore"):
                good = used & (res <= clip_nsigma * sigma[None, :] + slack).all(axis=1)
            if good.sum() == used.sum():
                break
            if good.sum() < need:
                raise InputError(f"only {int(good.sum())} stars survive the "
                                 f"{clip_nsigma:g}-sigma clipping; a polynomial of order "
                                 f"{order} needs at least {need}: lower --order or raise "
                                 "--clip-nsigma", source)
            used = good
            coef = _lstsq(a[used], q[used])
            sigma = sigma_of(used, coef)
    clipped = finite & ~used
    return QFit(coef=coef, terms=terms, used=used, clipped=clipped, sigma=sigma)


def pshpsm_table(scales, ratio, good):
    """Mean, scatter, error and count of tr P*sh / tr P*sm per scale.

    Parameters
    ----------
    scales : ndarray (S,)
    ratio : ndarray (S, N)
        tr P*sh / tr P*sm of N stars at each scale.
    good : ndarray of bool (S, N)
        Stars without problems at that scale.
    """
    good = good & np.isfinite(ratio)
    n = good.sum(axis=1)
    r = np.where(good, ratio, 0.0)
    with np.errstate(divide="ignore", invalid="ignore"):
        mean = r.sum(axis=1) / n
        var = np.where(good, (ratio - mean[:, None]) ** 2, 0.0).sum(axis=1) / (n - 1)
        sig = np.sqrt(var)
        err = sig / np.sqrt(n)
    mean = np.where(n > 0, mean, np.nan)
    sig = np.where(n > 1, sig, np.nan)
    err = np.where(n > 1, err, np.nan)
    return PshPsmTable(rg=np.asarray(scales, dtype=float), mean=mean, sigma=sig, err=err,
                       nstar=n.astype(np.int32))


def remeasure(image, x, y, scales, measure_cfg, selection_cfg, mask=None):
    """Measure stars at every filter scale in one call; apply the step-3 cuts.

    All stars x all scales are one :func:`ksb.measure.measure` call (the
    positions repeated, one rg per row).  After each processing the
    objects with problems are rejected (step 6): the cuts of
    :func:`ksb.selection.select` except the neighbour cut (the stars were
    isolated at their own scale), with ``dpos`` measured from the star's
    centroid at its own scale.

    Returns
    -------
    ratio : ndarray (S, N)
        tr P*sh / tr P*sm.
    good : ndarray of bool (S, N)
    shapes : structured ndarray (S * N,)
        The raw measurements (scale-major).
    """
    from ..measure import measure  # lazy: ksb-shear reads PSF models without it

    scales = np.asarray(scales, dtype=float)
    n, s = len(x), len(scales)
    xx = np.tile(np.asarray(x, dtype=float), s)
    yy = np.tile(np.asarray(y, dtype=float), s)
    rg = np.repeat(scales, n)
    shapes = measure(image, xx, yy, rg, measure_cfg, mask=mask)
    cuts = select(shapes, image.shape, replace(selection_cfg, neighbour=None))
    ratio = trace_ratio(shapes).reshape(s, n)
    return ratio, cuts.keep.reshape(s, n), shapes


def scale_fits(shapes, good, norm, terms):
    """q* polynomial at every filter scale from the remeasured stars.

    Parameters
    ----------
    shapes : structured ndarray (S * N,)
        :func:`remeasure`'s measurements, scale-major.
    good : ndarray of bool (S, N)
    norm : Normalisation
    terms : list of (i, j)

    Returns
    -------
    ndarray (S, nterm, 2): NaN where a scale has fewer than nterm + 1 stars.
    """
    s, n = good.shape
    e = np.column_stack([shapes["e1"], shapes["e2"]]).astype(float).reshape(s, n, 2)
    q = q_star(e.reshape(-1, 2), tensors.from_columns(shapes, "psm")).reshape(s, n, 2)
    u, v = norm(shapes["x"][:n], shapes["y"][:n])
    a = design_matrix(u, v, terms)
    out = np.full((s, len(terms), 2), np.nan)
    for k in range(s):   # a handful of scales, each one small least-squares fit
        sel = good[k] & np.isfinite(q[k]).all(axis=1)
        if sel.sum() >= len(terms) + 1:
            out[k] = _lstsq(a[sel], q[k][sel])
    return out


def rescale_flags(good):
    """PSF_RESCALE for stars dropped at one or more scales, and their scale count."""
    nscale = good.sum(axis=0).astype(np.int32)
    flag = np.where(nscale < good.shape[0], F.PSF_RESCALE, 0).astype(np.int32)
    return flag, nscale


@dataclass(frozen=True)
class FitConfig(Config):
    """Parameters of the q* fit and the P*sh/P*sm table (:func:`build`)."""

    order: int = param(2, "", "order of the 2-D polynomials for q*_1(x, y), q*_2(x, y) "
                       "(Erben et al. 2001, sect. 5: 2)", ge=0, le=6)
    clip_nsigma: float = param(1.0, "sigma_q", "reject stars deviating by more than this in "
                               "q*_1 or q*_2 and refit (Erben et al. 2001: 1; 0 = no clipping)",
                               ge=0.0, le=100.0)
    clip_iter: int = param(1, "", "reject-and-refit rounds (Erben et al. 2001: 1)", ge=0,
                          le=100)
    scales: tuple = param((1.0, 2.0, 3.0, 4.0, 5.0, 6.0, 7.0, 8.0, 9.0), "pix",
                          "filter scales rg at which the kept stars are remeasured for "
                          "<tr P*sh / tr P*sm> (comma-separated)", ge=0.05, le=1000.0)

    def check(self):
        if not self.scales:
            raise ConfigError("give at least one filter scale", "scales")
        if len(set(self.scales)) != len(self.scales):
            raise ConfigError("filter scales must be distinct", "scales")
        object.__setattr__(self, "scales", tuple(sorted(self.scales)))


def build(shapes, image, selection_cfg, star_cfg, fit_cfg, measure_cfg, mask=None,
          source="SHAPES", pixel_cfg=None, gain=None, rng=None, log=None):
    """ksb-psffit's kernel: star selection, q* fit, P*sh/P*sm table.

    Parameters
    ----------
    shapes : structured ndarray
        ksb-measure output for the whole image.
    image : ndarray (ny, nx)
        The image that was measured (raw, sky included).
    selection_cfg : ksb.selection.SelectionConfig
        The step-3/4 cuts applied before the stars are chosen.
    star_cfg : ksb.psf.stars.StarSelectConfig
    fit_cfg : FitConfig
    measure_cfg : ksb.measure.MeasureConfig
        Used to remeasure the stars at every filter scale.
    mask : ndarray of bool, optional
        Bad pixels.
    source : str
        Name of SHAPES for error messages.
    pixel_cfg : ksb.psf.pixel.PixelConfig, optional
        Also fit the pixel PSF model (:mod:`ksb.psf.pixel`) to the clean
        locus stars; None: no pixel model.
    gain : float, optional
        e-/ADU, for the stars' Poisson noise in the pixel fit.
    rng : numpy.random.Generator, optional
        Chooses the stars reserved for validating the pixel model.
    log : callable(str), optional
        Told when the pixel model cannot be fitted (the rest still is).

    Returns
    -------
    model : PSFModel
    stars : structured ndarray (``stars`` schema): every object in the
        locus box, with ``used`` and the reason flags of the others
    locus : ksb.psf.stars.Locus
    info : dict
        Counts and diagnostics (selection counts, candidates, saturated,
        clipped, mean corrected star ellipticity and its error); with a
        pixel model, ``pixstars``: the PIXSTARS table.
    """
    n = len(shapes)
    if n == 0:
        raise InputError("table is empty: no objects to select stars from", source)
    sel = select(shapes, image.shape, selection_cfg)
    cands = locus_stars(shapes, image, sel, selection_cfg.reject_flags, star_cfg, mask=mask,
                        source=source)
    locus, cand, usable = cands.locus, cands.index, cands.usable
    rows = shapes[cand]
    stars = schema.empty("stars", len(cand))
    for name in ("id", "x", "y", "mag", "flux", "rh", "rg", "snr", "e1", "e2",
                 *tensors.columns("psm"), "flags"):
        stars[name] = rows[name]
    stars["flags"] |= sel.reasons[cand]
    stars["peak"] = cands.peak
    stars["flags"][cands.saturated] |= F.STAR_SATURATED

    e = np.column_stack([rows["e1"], rows["e2"]]).astype(float)
    psm = tensors.from_columns(rows, "psm")
    q = q_star(e, psm)
    stars["q1"], stars["q2"] = q[:, 0], q[:, 1]
    norm = Normalisation.for_image(image.shape)
    u, v = norm(rows["x"], rows["y"])
    qu = np.where(usable[:, None], q, np.nan)
    fit = fit_q(u, v, qu, fit_cfg.order, fit_cfg.clip_nsigma, fit_cfg.clip_iter, source)
    stars["flags"][fit.clipped] |= F.PSF_CLIPPED
    used = fit.used

    ratio, good, rshapes = remeasure(image, rows["x"][used], rows["y"][used], fit_cfg.scales,
                                     measure_cfg, selection_cfg, mask=mask)
    table = pshpsm_table(fit_cfg.scales, ratio, good)
    q_coef = scale_fits(rshapes, good, norm, fit.terms)
    if not (table.nstar > 0).any():
        raise InputError("no star survived the remeasurement at any filter scale "
                         f"({', '.join(f'{s:g}' for s in fit_cfg.scales)} px)", source)
    rflag, nscale = rescale_flags(good)
    stars["flags"][np.flatnonzero(used)] |= rflag
    stars["nscale"][np.flatnonzero(used)] = nscale
    stars["used"] = used.astype(np.int16)

    qfit = design_matrix(u, v, fit.terms) @ fit.coef
    stars["q1fit"], stars["q2fit"] = qfit[:, 0], qfit[:, 1]
    stars["dq1"], stars["dq2"] = q[:, 0] - qfit[:, 0], q[:, 1] - qfit[:, 1]
    ecor = anisotropy_correction(e, psm, qfit)
    stars["e1cor"], stars["e2cor"] = ecor[:, 0], ecor[:, 1]

    nu = int(used.sum())
    mean_cor = ecor[used].mean(axis=0)
    err_cor = ecor[used].std(axis=0, ddof=1) / np.sqrt(nu) if nu > 1 else np.full(2, np.nan)
    info = {"counts": sel.counts, "ncand": len(cand), "nsat": int(cands.saturated.sum()),
            "nusable": int(usable.sum()), "nclip": int(fit.clipped.sum()), "nstars": nu,
            "ecor_mean": mean_cor, "ecor_err": err_cor,
            "e_mean": e[used].mean(axis=0)}
    meta = {"rh_min": locus.rh_min, "rh_max": locus.rh_max, "rh_centre": locus.rh_centre,
            "mag_bright": locus.mag_bright, "mag_faint": locus.mag_faint,
            "mag_sat": locus.mag_sat, "sat_level": locus.sat_level, "nstars": nu}
    pixel = None
    if pixel_cfg is not None:
        pixel, info["pixstars"] = _pixel_model(image, rows[usable], norm, pixel_cfg, gain,
                                               locus, mask, star_cfg.saturate, rng, source,
                                               log)
    model = PSFModel(order=fit_cfg.order, terms=fit.terms, coef=fit.coef, norm=norm,
                     pshpsm=table, image_shape=tuple(image.shape), sigma_q=fit.sigma,
                     meta=meta, q_scales=np.asarray(fit_cfg.scales, dtype=float),
                     q_coef=q_coef, pixel=pixel)
    return model, stars, locus, info


def _pixel_model(image, rows, norm, cfg, gain, locus, mask, saturate, rng, source, log):
    """The pixel PSF model of the clean locus stars, or (None, None) with a warning."""
    from .file import pixstars_table
    from .pixel import fit as pixel_fit

    try:
        pixel, pf = pixel_fit(image, rows["x"], rows["y"], norm, cfg, gain=gain,
                              rh=locus.rh_centre, mask=mask, saturate=saturate, rng=rng,
                              source=source)
    except InputError as exc:
        if log is not None:
            log(f"warning: no pixel PSF model: {exc.problem}")
        return None, None
    return pixel, pixstars_table(rows, pf)
