"""The calibrated shear: g = <chi> / <R> with the response measured on the data.

ksb-shear ``--calibration metacal`` reads the five catalogues of ksb-metacal
(:mod:`ksb.metacal`: the same objects measured on the images sheared by
nothing, +-dg in g1 and +-dg in g2, all through the same round target PSF)
and estimates (Sheldon & Huff 2017, eqs. 8-12; Sheldon et al. 2020)::

    R_ij = (<chi_i>_{j+} - <chi_i>_{j-}) / (2 dg),     g = R^-1 <chi>_noshear,

(with ``mcal_response="isotropic"``: R^-1 replaced by the inverse
of R with its component along the shear's direction taken from the one
across it, :func:`isotropic_shear`, exact at large shear for isotropic
ensembles), where every mean <.>_s is over the galaxies that pass the cuts
**on catalogue s, with catalogue s's own measurements**: the paper's cuts of
:mod:`ksb.selection` (border, eigenvalues, flux, dpos, neighbours, flags,
S/N) and the galaxy cuts (r_h above the stellar locus of the target PSF,
fainter than saturation).  The mean of each catalogue over its own
selection makes R the total response, shear plus selection (the matched
rows also give the shear part alone, R_gamma = <chi(j+) - chi(j-)>_noshear
/ (2 dg), and the selection part R_S = R - R_gamma, reported).

Weights: ``weight="snr"`` gives each galaxy w = 1 / (s_e^2 + (a / snr)^2)
from the S/N measured on *its own* catalogue, so the weights respond to the
shear and that response is part of R; ``"none"`` weighs all alike.

No per-galaxy inverse, no P^g: the paper's estimators (:mod:`ksb.shear`)
stay as they are; this is the estimator beside them.

Errors: a bootstrap of spatial cells (``cell`` pixels square): the five
catalogues are not matched row by row in general (metadetect), but a cell
holds the same sky in all five, so resampling cells resamples the galaxies
of all five together; R is recomputed for every resampling.
"""

from dataclasses import dataclass

import numpy as np

from . import schema
from .config import Config, param
from .errors import InputError
from .flags import NEGEIG, NEGFLUX
from .selection import select

SHEARS = ("noshear", "1p", "1m", "2p", "2m")

#: EXTNAME of each catalogue in ksb-metacal's file (an EXTNAME starts with a letter)
EXTNAMES = {name: "NOSHEAR" if name == "noshear" else f"SHEAR_{name.upper()}"
            for name in SHEARS}


@dataclass(frozen=True)
class CalibrationConfig(Config):
    """ksb-shear's options for the calibrated estimate."""

    calibration: str = param("none", "", "'none': the paper's tensor and scalar estimators "
                             "(SHAPES from ksb-measure); 'metacal': g = <chi> / <R> with the "
                             "response measured on the data (SHAPES from ksb-metacal)",
                             choices=("none", "metacal"))
    mcal_weight: str = param("snr", "", "weights of the calibrated mean: 'snr' = 1 / (s_e^2 + "
                             "(2 / snr)^2) with each catalogue's own S/N (the response "
                             "includes theirs), 'none' = equal", choices=("snr", "none"))
    mcal_shape_noise: float = param(0.35, "", "s_e of the 'snr' weights (scatter of chi per "
                                    "component)", gt=0.0, le=10.0)
    mcal_cell: float = param(128.0, "pix", "cell size of the spatial bootstrap of the "
                             "calibrated estimate", gt=0.0, le=1e5)
    mcal_soft: float = param(1.0, "", "softening of the cuts on measured values (dpos, "
                             "neighbour, border, S/N, r_h) in the calibrated estimate: the "
                             "weight rises smoothly across each threshold (see "
                             "galaxy_weights); 0 = hard cuts as the paper's", ge=0.0, le=1.0)
    mcal_emax: float = param(1.0, "", "galaxies with |chi| above this are cut (softened below "
                             "it): failed measurements", gt=0.0, le=10.0)
    mcal_response: str = param("linear", "", "how the field shear follows from <chi> and "
                               "R: 'linear' = R^-1 <chi> (exact to first order in g for any "
                               "set of galaxies; +5..+20 % at |g| = 0.3), 'isotropic' = the "
                               "response across the shear's direction used along it too, "
                               "after undoing the shear composition (exact at any shear for "
                               "an isotropic set of galaxies, which the round target PSF keeps "
                               "isotropic; see isotropic_shear): for strong shears; NaN "
                               "where no shear with |g| < 1 fits",
                               choices=("linear", "isotropic"))
    mcal_snr_min: float = param(10.0, "", "S/N cut of the calibrated estimate (softened; "
                                "--snr-min overrides): objects near the detection threshold "
                                "must carry no weight, since whether they are detected jumps "
                                "between the sheared images", ge=0.0, le=1e6)


@dataclass
class CalibratedShear:
    """Result of :func:`metacal_shear`."""

    g: np.ndarray            # (2,) calibrated shear
    g_err: np.ndarray        # (2,) bootstrap error
    r: np.ndarray            # (2, 2) total response (shear + selection)
    r_gamma: np.ndarray      # (2, 2) shear response of the noshear selection (matched rows)
    r_err: np.ndarray        # (2, 2) bootstrap error of r
    mean_e: np.ndarray       # (2,) weighted <chi> of the noshear selection
    ngal: dict               # catalogue -> galaxies selected
    keep: dict               # catalogue -> bool array of the selection
    weights: dict            # catalogue -> weights (0 outside the selection)
    counts: dict             # cut -> objects removed (noshear catalogue)


#: S/N a detection needs to count as a neighbour of the calibrated estimate's
#: neighbour cut: the paper's detection threshold (nu > 4, Erben et al. 2001, sect. 5)
NEIGHBOUR_SNR_MIN = 4.0


def smoothstep(z):
    """0 below 0, 1 above 1, 3 z^2 - 2 z^3 between (continuous with its derivative)."""
    z = np.clip(np.nan_to_num(np.asarray(z, dtype=float), nan=-1.0), 0.0, 1.0)
    return z * z * (3.0 - 2.0 * z)


def ramp(value, lo, hi):
    """Weight of a cut value > threshold softened over [lo, hi] (hard if lo == hi).

    NaN values get weight 0.
    """
    v = np.asarray(value, dtype=float)
    if hi <= lo:
        with np.errstate(invalid="ignore"):
            return (v > lo).astype(float)
    return np.where(np.isfinite(v), smoothstep((v - lo) / (hi - lo)), 0.0)


def galaxy_weights(table, image_shape, selection_cfg, cfg, rh_min, mag_min):
    """The cuts of the calibrated estimate on one catalogue, with its own values.

    The paper's cuts (:mod:`ksb.selection`) and the galaxy cuts, each a
    factor of the galaxy's weight.  Binary ones stay binary (flags,
    eigenvalues, flux, finite values, saturation: magnitude above
    ``mag_min``).  The cuts on continuous measured values are softened by
    ``cfg.mcal_soft`` (0: hard, as the paper): the weight rises smoothly
    (:func:`smoothstep`) across the threshold over
    dpos in max_dpos (1 -+ 0.5 s), the neighbour distance and the border
    distance in rg * threshold (1 -+ 0.25 s), S/N in snr_min (1 -+ 0.3 s),
    r_h in rh_min (1 .. 1 + 0.1 s) (above the locus edge: stars stay
    out), and |chi| below emax (1 - 0.2 s .. 1) (failed measurements; the
    NEGEIG flag is |chi| >= 1).  A hard cut on a noisy value makes each object near the threshold
    jump in or out between the sheared catalogues, which the response
    measures only as the noise of a few jumps; a soft one changes each
    weight a little (Sheldon & Huff 2017 note the selection response is
    measurable for any cut; its noise is what the softening reduces).

    Returns
    -------
    w : ndarray (N,)
        The selection factor in [0, 1].
    counts : dict
        Cut -> objects whose weight it set to 0 (sequential).
    """
    from dataclasses import replace

    from .selection import border_distance, nearest_neighbour, positions

    hard = select(table, image_shape, replace(selection_cfg, border=0.0, max_dpos=0.0,
                                              neighbour=0.0, snr_min=None))
    w = hard.keep.astype(float)
    counts = {k: v for k, v in hard.counts.items()}
    f = float(cfg.mcal_soft)
    x, y = positions(table)
    rg = np.asarray(table["rg"], dtype=float)
    snr_min = selection_cfg.snr_min if selection_cfg.snr_min is not None else cfg.mcal_snr_min
    with np.errstate(invalid="ignore", divide="ignore"):
        factors = []
        if selection_cfg.border:
            b = border_distance(x, y, image_shape) / rg
            factors.append(("border", ramp(b, selection_cfg.border * (1 - 0.25 * f),
                                           selection_cfg.border * (1 + 0.25 * f))))
        if selection_cfg.max_dpos:
            d = np.asarray(table["dpos"], dtype=float)
            t = selection_cfg.max_dpos
            factors.append(("dpos", 1.0 - ramp(d, t * (1 - 0.5 * f), t * (1 + 0.5 * f))
                            if f else (d <= t).astype(float)))
        if selection_cfg.neighbour:
            # a neighbour is a detection whose measurement found light above
            # the detection threshold (flux and eigenvalues > 0, S/N >=
            # NEIGHBOUR_SNR_MIN): the noise peaks below it are re-found
            # anywhere on each sheared image (one 12.5 px from a galaxy in
            # SHEAR_1P was 4.5 px in SHEAR_1M), and a galaxy's weight jumped
            # with them (6.4 -> 0: m2 = +0.035 on a noise-free pair)
            lit = (((np.asarray(table["flags"]) & (NEGFLUX | NEGEIG)) == 0)
                   & (np.nan_to_num(np.asarray(table["snr"], dtype=float)) >= NEIGHBOUR_SNR_MIN))
            nb = nearest_neighbour(x, y, among=lit) / rg
            t = selection_cfg.neighbour
            factors.append(("neighbour", ramp(nb, t * (1 - 0.25 * f), t * (1 + 0.25 * f))))
        if snr_min:
            factors.append(("snr", ramp(table["snr"], snr_min * (1 - 0.3 * f),
                                        snr_min * (1 + 0.3 * f))))
        # |chi| near or above 1 (a weighted Q with a vanishing eigenvalue: a
        # failed measurement); cut softly so that the NEGEIG flag, which
        # flips between the sheared images for such objects, carries no weight
        emod = np.hypot(np.asarray(table["e1"], dtype=float), np.asarray(table["e2"], dtype=float))
        emax = cfg.mcal_emax
        factors.append(("emax", 1.0 - ramp(emod, emax * (1 - 0.2 * f), emax) if f
                        else (emod < emax).astype(float)))
        rh = np.asarray(table["rh"], dtype=float)
        factors.append(("locus", ramp(rh, rh_min, rh_min * (1 + 0.1 * f))
                        if np.isfinite(rh_min) else np.isfinite(rh).astype(float)))
        if mag_min is not None and np.isfinite(mag_min):
            factors.append(("saturated", (np.asarray(table["mag"], dtype=float) > mag_min)
                            .astype(float)))
    for name, fac in factors:
        counts[name] = int(((w > 0) & ~(fac > 0)).sum())
        w = w * fac
    return w, counts


def weights(table, w_sel, cfg):
    """Per-object weights: the selection factor times the S/N weight (own S/N)."""
    if cfg.mcal_weight == "none":
        return w_sel
    snr = np.asarray(table["snr"], dtype=float)
    with np.errstate(divide="ignore", invalid="ignore"):
        w = 1.0 / (cfg.mcal_shape_noise**2 + (2.0 / snr) ** 2)
    return np.where((w_sel > 0) & np.isfinite(w) & (snr > 0), w * w_sel, 0.0)


def _cell_sums(table, w, image_shape, cell):
    """Per spatial cell: sum w, sum w chi_1, sum w chi_2 (ncell, 3), cells by position."""
    ny, nx = image_shape
    ncx = max(1, int(np.ceil(nx / cell)))
    ncy = max(1, int(np.ceil(ny / cell)))
    x = np.nan_to_num(np.asarray(table["x"], dtype=float) - 0.5)
    y = np.nan_to_num(np.asarray(table["y"], dtype=float) - 0.5)
    cx = np.clip((x // cell).astype(int), 0, ncx - 1)
    cy = np.clip((y // cell).astype(int), 0, ncy - 1)
    idx = cy * ncx + cx
    e1 = np.where(w > 0, np.asarray(table["e1"], dtype=float), 0.0)
    e2 = np.where(w > 0, np.asarray(table["e2"], dtype=float), 0.0)
    ncell = ncx * ncy
    return np.stack([np.bincount(idx, w, ncell), np.bincount(idx, w * e1, ncell),
                     np.bincount(idx, w * e2, ncell)], axis=1)


def _solve(r, e):
    """R^-1 e for (..., 2, 2) and (..., 2) arrays (NaN where R is singular)."""
    det = r[..., 0, 0] * r[..., 1, 1] - r[..., 0, 1] * r[..., 1, 0]
    with np.errstate(invalid="ignore", divide="ignore"):
        g1 = (r[..., 1, 1] * e[..., 0] - r[..., 0, 1] * e[..., 1]) / det
        g2 = (r[..., 0, 0] * e[..., 1] - r[..., 1, 0] * e[..., 0]) / det
    return np.stack([g1, g2], axis=-1)


def isotropic_shear(r, e, iters=4):
    """The field shear from <chi> and the response R, exact at any |g| for isotropic ensembles.

    For an ensemble of random orientations measured through a round PSF
    (the metacalibration target), the mean ellipticity is a covariant
    function of the shear alone, <chi>(g) = f(|g|^2) g, whatever f is
    (galaxy profiles, weights, selection).  Its derivative in the total
    shear is D = f 1 + 2 f' g g^T: across the shear's direction it is f
    itself, along it f + 2 f' |g|^2.  Metacalibration applies its +-dg
    after the data's shear g, so it measures R = D J with J the Jacobian of
    the shear composition (:func:`composition_jacobian`; 1 -+ |g|^2 along
    and across g).  So g = A^-1 <chi> with D = R J^-1 and A = D - (D_par -
    D_perp) u u^T (u = g / |g|, D_par = u^T D u, D_perp = v^T D v, v = u
    turned by 90 degrees) recovers g without the O(|g|^2) error of
    R^-1 <chi>.  A keeps R's other terms (its anisotropy, off-diagonal
    leakage).  u and J come from the previous iterate, starting from
    R^-1 <chi>; at small |g| the correction is O(|g|^2) and u's noise does
    not matter (D_par ~ D_perp).

    J is a shear's only for |g| < 1: where the start or an iterate leaves
    the unit disc (a response too noisy, or too small, for the data: no
    shear has |g| >= 1) the result is NaN, not a number of no meaning.

    Parameters
    ----------
    r : ndarray (..., 2, 2)
    e : ndarray (..., 2)
    iters : int

    Returns
    -------
    ndarray (..., 2)
        NaN where no shear in the unit disc is found.
    """
    g = _solve(r, e)
    out = ~(np.hypot(g[..., 0], g[..., 1]) < 1.0)
    for _ in range(iters):
        g = _solve(effective_response(r, np.where(out[..., None], 0.0, g)), e)
        out |= ~(np.hypot(g[..., 0], g[..., 1]) < 1.0)
    return np.where(out[..., None], np.nan, g)


def composition_jacobian(g):
    """d g_tot / d dg at dg = 0 for a shear dg applied after g (GalSim's shears).

    The product S(dg) S(g) is a shear g_tot after a rotation, g_tot = (g +
    dg) / (1 + conj(dg) g) in complex notation, so g_tot = g + dg - conj(dg)
    g^2 to first order: along g the step is shortened by 1 - |g|^2, across
    it lengthened by 1 + |g|^2 (the rotation does not change an isotropic
    ensemble's mean).  Returns (..., 2, 2).
    """
    g = np.asarray(g, dtype=float)
    p = g[..., 0] ** 2 - g[..., 1] ** 2
    q = 2.0 * g[..., 0] * g[..., 1]
    return np.stack([np.stack([1.0 - p, -q], axis=-1), np.stack([-q, 1.0 + p], axis=-1)],
                    axis=-2)


def effective_response(r, g):
    """The matrix A of :func:`isotropic_shear` about the shear g: <chi> = A g.

    D = R J^-1 is the derivative of <chi> in the total shear (J:
    :func:`composition_jacobian`), and A = D - (D_par - D_perp) u u^T with u
    the direction of g.
    """
    g = np.asarray(g, dtype=float)
    j = composition_jacobian(np.nan_to_num(g))
    # D = R J^-1, i.e. D^T = J^-T R^T
    d = np.swapaxes(np.linalg.solve(np.swapaxes(j, -1, -2), np.swapaxes(r, -1, -2)), -1, -2)
    with np.errstate(invalid="ignore", divide="ignore"):
        u = g / np.hypot(g[..., :1], g[..., 1:])
    u = np.where(np.isfinite(u), u, np.array([1.0, 0.0]))
    v = np.stack([-u[..., 1], u[..., 0]], axis=-1)
    dpar = np.einsum("...i,...ij,...j->...", u, d, u)
    dperp = np.einsum("...i,...ij,...j->...", v, d, v)
    return d - (dpar - dperp)[..., None, None] * u[..., :, None] * u[..., None, :]


def _estimate(sums, dg, response="linear"):
    """g, R, <chi> from the summed (..., 5, 3) [sum w, sum w e1, sum w e2] per catalogue."""
    with np.errstate(invalid="ignore", divide="ignore"):
        mean = sums[..., 1:] / sums[..., :1]                 # (..., 5, 2)
    r = np.stack([(mean[..., 1, :] - mean[..., 2, :]), (mean[..., 3, :] - mean[..., 4, :])],
                 axis=-1) / (2.0 * dg)                       # (..., 2 [i], 2 [j])
    e0 = mean[..., 0, :]
    g = isotropic_shear(r, e0) if response == "isotropic" else _solve(r, e0)
    return g, r, e0


def metacal_shear(tables, image_shape, dg, selection_cfg, cfg, rh_min, mag_min=None,
                  nboot=200, rng=None):
    """The calibrated field shear from the five metacalibration catalogues.

    Parameters
    ----------
    tables : dict name -> structured ndarray
        The catalogues of :data:`SHEARS` (ksb-metacal's HDUs).
    image_shape : (ny, nx)
    dg : float
        Shear step of the sheared images.
    selection_cfg : ksb.selection.SelectionConfig
    cfg : CalibrationConfig
    rh_min : float
        Galaxies have r_h above this on their catalogue (the stellar locus
        edge for the target PSF).
    mag_min : float, optional
        Galaxies are fainter than this (saturation).
    nboot : int
    rng : numpy.random.Generator

    Returns
    -------
    CalibratedShear
    """
    missing = [s for s in SHEARS if s not in tables]
    if missing:
        raise InputError(f"no catalogue for {', '.join(missing)}", "SHAPES")
    rng = rng if rng is not None else np.random.default_rng(0)
    keep, w, counts, ngal, sums = {}, {}, None, {}, []
    for name in SHEARS:
        t = tables[name]
        w_sel, c = galaxy_weights(t, image_shape, selection_cfg, cfg, rh_min, mag_min)
        w[name] = weights(t, w_sel, cfg)
        keep[name] = w[name] > 0
        ngal[name] = int(keep[name].sum())
        if name == "noshear":
            counts = c
        sums.append(_cell_sums(t, w[name], image_shape, cfg.mcal_cell))
    sums = np.stack(sums, axis=1)                        # (ncell, 5, 3)
    g, r, e0 = _estimate(sums.sum(axis=0), dg, cfg.mcal_response)
    # the shear response alone: the same (noshear-selected) rows in the sheared images
    r_gamma = np.full((2, 2), np.nan)
    t0 = tables["noshear"]
    if all(len(tables[s]) == len(t0) for s in SHEARS) and w["noshear"].sum() > 0:
        w0 = w["noshear"]
        for j, (p, m) in enumerate((("1p", "1m"), ("2p", "2m"))):
            for i, col in enumerate(("e1", "e2")):
                d = (np.asarray(tables[p][col], float) - np.asarray(tables[m][col], float))
                d = np.where(w0 > 0, d, 0.0)
                r_gamma[i, j] = np.nansum(w0 * d) / w0.sum() / (2.0 * dg)
    g_err = np.full(2, np.nan)
    r_err = np.full((2, 2), np.nan)
    ncell = len(sums)
    if nboot and ncell > 1:
        draws = rng.integers(0, ncell, size=(nboot, ncell))
        counts_per = np.stack([np.bincount(d, minlength=ncell) for d in draws]).astype(float)
        boot = np.einsum("bc,cst->bst", counts_per, sums)
        gb, rb, _ = _estimate(boot, dg, cfg.mcal_response)
        g_err = np.nanstd(gb, axis=0)
        r_err = np.nanstd(rb, axis=0)
    return CalibratedShear(g=g, g_err=g_err, r=r, r_gamma=r_gamma, r_err=r_err, mean_e=e0,
                           ngal=ngal, keep=keep, weights=w, counts=counts)


def shear_table(tables, cs, dg, response="linear"):
    """The ``shear_mcal`` table: the noshear galaxies and their calibrated estimates.

    g1, g2 are R^-1 chi with the field's total response R (with
    ``response="isotropic"`` the matrix A of :func:`isotropic_shear`), so
    that their weighted mean is the field's g; r11 .. r22 the galaxy's own shear response
    (chi(j+) - chi(j-)) / (2 dg) where the catalogues are matched row by
    row (NaN otherwise).
    """
    t0 = tables["noshear"]
    sel = np.flatnonzero(cs.keep["noshear"])
    rows = t0[sel]
    out = schema.empty("shear_mcal", len(rows))
    for name in ("id", "x", "y", "rg", "snr", "mag", "rh", "e1", "e2", "flags"):
        out[name] = rows[name]
    e = np.column_stack([rows["e1"], rows["e2"]]).astype(float)
    # the matrix the field estimate inverts (R, or A of isotropic_shear)
    a = effective_response(cs.r, cs.g) if response == "isotropic" else cs.r
    # no field shear (isotropic_shear found none with |g| < 1): no A about it either
    if np.isfinite(a).all() and np.linalg.det(a) != 0 and \
            (response != "isotropic" or np.isfinite(cs.g).all()):
        g = e @ np.linalg.inv(a).T
    else:
        g = np.full_like(e, np.nan)
    out["g1"], out["g2"] = g[:, 0], g[:, 1]
    out["weight"] = cs.weights["noshear"][sel]
    if all(len(tables[s]) == len(t0) for s in SHEARS):
        for j, (p, m) in enumerate((("1p", "1m"), ("2p", "2m"))):
            for i, col in enumerate(("e1", "e2")):
                d = np.asarray(tables[p][col][sel], float) - np.asarray(tables[m][col][sel],
                                                                        float)
                out[f"r{i + 1}{j + 1}"] = d / (2.0 * dg)
    return out
