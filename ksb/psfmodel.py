"""The PSF model of KSB: q*(x, y) and <tr P*sh / tr P*sm>(rg) (Erben et al. 2001).

Signs and normalisation.  With the moments of :mod:`ksb.moments` a small
anisotropic smearing kernel with p_a = int q phi2_a changes chi by
``+P^sm p``.  A star is a point smeared by the PSF: its isotropic part
leaves chi* = 0, so chi* = P*sm p and the *stellar anisotropy kernel* is

    q* = (P*sm)^-1 chi*                                  (sect. shearestsec)

(units pix^2, because P^sm is in pix^-2).  A galaxy smeared by the same
PSF has chi = chi^0 + P^g g + P^sm q*, so the anisotropy correction is
``chi^aniso = chi - P^sm q*`` (:mod:`ksb.shear`).  The paper prints
q* = (P*sm)^-1 chi* together with chi^aniso = chi + P^sm q*, which is
inconsistent with its own eq. (correctionformula); the test that settles
it is that the corrected stars have zero mean ellipticity.

This module holds

* the q* of each star and the 2-D polynomial fit of each component, with
  the paper's clipping (step 5 of sect. selectionsec): fit, estimate
  sigma_qj = sqrt(chi^2_j,min / (N* - 1)), reject the stars deviating by
  more than ``clip_nsigma`` (1) sigma in either component, refit;
* the P*sh / P*sm table: the kept stars remeasured at filter scales
  rg = 1..9 px (step 6), the stars with problems at a scale dropped (the
  cuts of step 3, :mod:`ksb.selection`), and the mean of
  tr[P*sh] / tr[P*sm] with its scatter and count at every scale;
* :class:`PSFModel`, which evaluates q*(x, y) anywhere and interpolates
  <tr P*sh / tr P*sm> to any rg.

Polynomial coordinates are normalised, u = (x - XOFF) / XSCALE and
v = (y - YOFF) / YSCALE with XOFF = (NAXIS1 + 1) / 2, XSCALE = NAXIS1 / 2,
so that u, v run over [-1, 1] across the image and the fit is well
conditioned.
"""

from dataclasses import dataclass, field, replace

import numpy as np

from . import flags as F
from . import schema
from .errors import InputError
from .selection import select
from .starsel import find_locus, in_locus, peak_pixels, saturated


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


def psm_matrix(table):
    """(N, 2, 2) P^sm from the psm11..psm22 columns."""
    return np.stack([np.stack([table["psm11"], table["psm12"]], -1),
                     np.stack([table["psm21"], table["psm22"]], -1)], -2).astype(float)


def psh_matrix(table):
    """(N, 2, 2) P^sh from the psh11..psh22 columns."""
    return np.stack([np.stack([table["psh11"], table["psh12"]], -1),
                     np.stack([table["psh21"], table["psh22"]], -1)], -2).astype(float)


def solve2(a, b):
    """Solve a x = b for a batch of 2x2 systems; NaN where a is singular.

    Parameters
    ----------
    a : ndarray (N, 2, 2)
    b : ndarray (N, 2)
    """
    a = np.asarray(a, dtype=float)
    b = np.asarray(b, dtype=float)
    det = a[:, 0, 0] * a[:, 1, 1] - a[:, 0, 1] * a[:, 1, 0]
    with np.errstate(divide="ignore", invalid="ignore"):
        inv = np.where((det != 0) & np.isfinite(det), 1.0 / det, np.nan)
        x0 = (a[:, 1, 1] * b[:, 0] - a[:, 0, 1] * b[:, 1]) * inv
        x1 = (a[:, 0, 0] * b[:, 1] - a[:, 1, 0] * b[:, 0]) * inv
    return np.stack([x0, x1], axis=-1)


def q_star(e, psm):
    """Stellar anisotropy kernel q* = (P*sm)^-1 chi* (pix^2), per star.

    Parameters
    ----------
    e : ndarray (N, 2)
        chi* of the stars.
    psm : ndarray (N, 2, 2)
        P*sm of the stars (pix^-2).
    """
    return solve2(psm, e)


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
    nterm = len(terms)
    finite = np.isfinite(u) & np.isfinite(v) & np.isfinite(q).all(axis=1)
    used = finite.copy()
    need = nterm + 1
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
            if good.sum() < nterm:
                raise InputError(f"only {int(good.sum())} stars survive the "
                                 f"{clip_nsigma:g}-sigma clipping; order {order} needs "
                                 f"{nterm}: lower --order or raise --clip-nsigma", source)
            used = good
            coef = _lstsq(a[used], q[used])
            sigma = sigma_of(used, coef)
    clipped = finite & ~used
    return QFit(coef=coef, terms=terms, used=used, clipped=clipped, sigma=sigma)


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
        return ((table["psh11"] + table["psh22"]) / (table["psm11"] + table["psm22"])).astype(
            float)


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
    from .measure import measure  # lazy: ksb-shear reads PSF models without it

    scales = np.asarray(scales, dtype=float)
    n, s = len(x), len(scales)
    xx = np.tile(np.asarray(x, dtype=float), s)
    yy = np.tile(np.asarray(y, dtype=float), s)
    rg = np.repeat(scales, n)
    shapes = measure(image, xx, yy, rg, measure_cfg, mask=mask)
    cuts = select(shapes, image.shape, replace(selection_cfg, neighbour=None))
    ratio = trace_ratio(shapes).reshape(s, n)
    return ratio, cuts.keep.reshape(s, n), shapes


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
            raise ValueError("this PSF model has no per-scale q* fits")
        ok = np.isfinite(self.q_coef).all(axis=(1, 2))
        if not ok.any():
            raise ValueError("no filter scale had enough stars for a q* fit")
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
    """chi^aniso = chi - P^sm q* (eq. anisotropycorrection with the sign of this module).

    Parameters
    ----------
    e : ndarray (N, 2)
    psm : ndarray (N, 2, 2), pix^-2
    q : ndarray (N, 2), pix^2
    """
    return np.asarray(e, dtype=float) - np.einsum("nab,nb->na", psm, q)


def rescale_flags(good):
    """PSF_RESCALE for stars dropped at one or more scales, and their scale count."""
    nscale = good.sum(axis=0).astype(np.int32)
    flag = np.where(nscale < good.shape[0], F.PSF_RESCALE, 0).astype(np.int32)
    return flag, nscale


@dataclass
class FitConfig:
    """Parameters of the q* fit and the P*sh/P*sm table (:func:`build`).

    Attributes
    ----------
    order : int
        Order of the q* polynomials (the paper: 2).
    clip_nsigma : float
        Reject stars deviating by more than this many sigma_q (the paper: 1).
    clip_iter : int
        Reject-and-refit rounds (the paper: 1).
    scales : sequence of float
        Filter scales rg of the P*sh/P*sm table, pixels (the paper: 1..9).
    """

    order: int = 2
    clip_nsigma: float = 1.0
    clip_iter: int = 1
    scales: tuple = (1, 2, 3, 4, 5, 6, 7, 8, 9)


def build(shapes, image, selection_cfg, star_cfg, fit_cfg, measure_cfg, mask=None,
          source="SHAPES"):
    """ksb-psffit's kernel: star selection, q* fit, P*sh/P*sm table.

    Parameters
    ----------
    shapes : structured ndarray
        ksb-measure output for the whole image.
    image : ndarray (ny, nx)
        The image that was measured (raw, sky included).
    selection_cfg : ksb.selection.SelectionConfig
        The step-3/4 cuts applied before the stars are chosen.
    star_cfg : ksb.starsel.StarSelectConfig
    fit_cfg : FitConfig
    measure_cfg : ksb.measure.MeasureConfig
        Used to remeasure the stars at every filter scale.
    mask : ndarray of bool, optional
        Bad pixels.
    source : str
        Name of SHAPES for error messages.

    Returns
    -------
    model : PSFModel
    stars : structured ndarray (``stars`` schema): every object in the
        locus box, with ``used`` and the reason flags of the others
    locus : ksb.starsel.Locus
    info : dict
        Counts and diagnostics (selection counts, candidates, saturated,
        clipped, mean corrected star ellipticity and its error).
    """
    n = len(shapes)
    if n == 0:
        raise InputError("table is empty: no objects to select stars from", source)
    sel = select(shapes, image.shape, selection_cfg)
    rh = np.asarray(shapes["rh"], dtype=float)
    mag = np.asarray(shapes["mag"], dtype=float)
    snr = np.asarray(shapes["snr"], dtype=float)
    clean = sel.keep.copy()
    if star_cfg.snr_min is not None:
        with np.errstate(invalid="ignore"):
            clean &= snr >= star_cfg.snr_min
    locus = find_locus(rh, mag, clean, star_cfg, source)
    # saturated stars in the band are clean too when SATURATE is unknown, and
    # flagged SATURATED by ksb-measure otherwise: both belong to the locus box
    other = sel.reasons | (np.asarray(shapes["flags"]) & selection_cfg.reject_flags)
    only_sat = (~clean) & ((other & ~F.SATURATED) == 0) & ((shapes["flags"] & F.SATURATED) != 0)
    with np.errstate(invalid="ignore"):
        band = (rh >= locus.rh_min) & (rh <= locus.rh_max) & (mag <= locus.mag_faint)
    if locus.how.get("mag_bright") == "auto" and (band & (clean | only_sat)).any():
        locus.mag_bright = float(np.min(mag[band & (clean | only_sat)]))
    cand = np.flatnonzero(in_locus(rh, mag, locus))
    rows = shapes[cand]
    stars = schema.empty("stars", len(cand))
    for name in ("id", "x", "y", "mag", "flux", "rh", "rg", "snr", "e1", "e2",
                 "psm11", "psm12", "psm21", "psm22", "flags"):
        stars[name] = rows[name]
    stars["flags"] |= sel.reasons[cand]
    sky = rows["sky"] if "sky" in rows.dtype.names else np.zeros(len(cand))
    peak_raw, peak = peak_pixels(image, rows["x"], rows["y"], sky, mask=mask)
    stars["peak"] = peak
    known = (rows["flags"] & F.SATURATED) != 0
    sat, mag_sat, sat_level, sat_how = saturated(peak_raw, peak, rows["flux"], rows["mag"],
                                                 star_cfg, known=known)
    locus.mag_sat, locus.sat_level = mag_sat, sat_level
    locus.how["saturation"] = sat_how
    stars["flags"][sat] |= F.STAR_SATURATED
    usable = clean[cand] & ~sat
    if usable.sum() == 0:
        raise InputError(f"no usable star in the stellar locus (r_h {locus.rh_min:.3g}.."
                         f"{locus.rh_max:.3g} px, mag {locus.mag_bright:.3g}.."
                         f"{locus.mag_faint:.3g}); give the bounds with --rh-min/--rh-max/"
                         "--mag-bright/--mag-faint", source)

    e = np.column_stack([rows["e1"], rows["e2"]]).astype(float)
    psm = psm_matrix(rows)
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
    info = {"counts": sel.counts, "ncand": len(cand), "nsat": int(sat.sum()),
            "nusable": int(usable.sum()), "nclip": int(fit.clipped.sum()), "nstars": nu,
            "ecor_mean": mean_cor, "ecor_err": err_cor,
            "e_mean": e[used].mean(axis=0)}
    meta = {"rh_min": locus.rh_min, "rh_max": locus.rh_max, "rh_centre": locus.rh_centre,
            "mag_bright": locus.mag_bright, "mag_faint": locus.mag_faint,
            "mag_sat": locus.mag_sat, "sat_level": locus.sat_level, "nstars": nu}
    model = PSFModel(order=fit_cfg.order, terms=fit.terms, coef=fit.coef, norm=norm,
                     pshpsm=table, image_shape=tuple(image.shape), sigma_q=fit.sigma,
                     meta=meta, q_scales=np.asarray(fit_cfg.scales, dtype=float),
                     q_coef=q_coef)
    return model, stars, locus, info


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
    q = q_star(e.reshape(-1, 2), psm_matrix(shapes)).reshape(s, n, 2)
    u, v = norm(shapes["x"][:n], shapes["y"][:n])
    a = design_matrix(u, v, terms)
    out = np.full((s, len(terms), 2), np.nan)
    for k in range(s):   # a handful of scales, each one small least-squares fit
        sel = good[k] & np.isfinite(q[k]).all(axis=1)
        if sel.sum() >= len(terms) + 1:
            out[k] = _lstsq(a[sel], q[k][sel])
    return out
