"""Stuff's galaxy model (Bertin): a field of bulge + disk galaxies, optionally sheared.

The model, as Erben et al. (2001, sect. 3) use it
through E. Bertin's Stuff, re-implemented from its description and public
defaults:

1. **Volume.**  Redshift slices of constant comoving depth (5 h^-1 Mpc) from
   z = 0 to ``zmax`` (:meth:`ksb.sim.cosmology.Cosmology.slices`), over the
   field plus a margin on every side, so that galaxies centred just outside
   the frame still spill light into it.
2. **Numbers.**  For each slice and Hubble type (E, S0, Sab, Sbc, Scd,
   Sdm/Irr by default) a Poisson number of galaxies, mean = slice volume x
   the integral of that type's Schechter function (phi*, M*, alpha in the
   reference band B_J, evolving as phi* (1+z)^P and M* + Q ln(1+z)) from the
   bright LF limit to the faintest absolute magnitude that can still be
   brighter than the magnitude limit in the slice.
3. **Each galaxy.**  z uniform in its slice; absolute magnitude M (reference
   band, as seen at the galaxy's inclination) by rejection sampling; disk
   inclination i (isotropic, or Stuff's uniform in angle up to 85 deg);
   internal extinction alpha_T log10(1 / cos i) in the reference band
   reddening bulge and disk SEDs; apparent magnitude and bulge-to-total in
   the observed band from linear K-corrections of the bulge and disk SEDs
   (:mod:`ksb.sim.kcorrection`); magnitude cut.
4. **Sizes.**  Disk scale length from the de Jong & Lacey (2000)
   size-luminosity relation, h = h* (L_disk / L*)^(-beta) with log-normal
   scatter sigma_lambda, h* = r_e* / 1.67835; bulge effective radius from
   Binggeli, Sandage & Tarenghi (1984): log10 r_e falls by 0.3 per magnitude
   brighter than M_knee and by 0.1 per magnitude fainter; both evolve as
   (1 + z)^revol and are converted to arcsec with the angular-diameter
   distance.  Component magnitudes for the size laws are M - 2.5 log10(B/T)
   (bulge) and M - 2.5 log10(1 - B/T) (disk), corrected for the evolution of
   M* (surface brightness is kept).
5. **Shapes.**  Disk axis ratio q_d = sqrt(cos^2 i + q0^2 sin^2 i) for a disk
   of intrinsic thickness q0 (Stuff: q0 = 0); bulge: an oblate spheroid of
   intrinsic axis ratio ~ N(0.65, 0.18) seen at the same inclination; one
   random position angle for both.  Sizes are semi-major axes (SkyMaker's
   convention).
6. **Shear.**  A constant reduced shear (g1, g2) applied exactly to bulge and
   disk separately (:mod:`ksb.sim.shear`); the intrinsic shapes are kept.
   ``rotate`` turns every intrinsic orientation by a fixed angle after all
   random draws, so ``rotate = 90`` with the same seed gives the ring
   partner whose intrinsic ellipticities are exactly opposite.

Differences from Stuff, on purpose: magnitude limits apply in the observed
band (Stuff cuts in the reference band; ``limit_band="reference"`` does
that); the bulge knee radius is in h^-1 kpc as Stuff documents it (its code
divides by h twice); the disk has a finite thickness; the shear has
GalSim's sign and is exact for bulges too.  Stuff's LMC extinction curve is
replaced by Cardelli et al. (1989), which GalSim-based code can evaluate.
"""

from dataclasses import dataclass, replace

import numpy as np

from ksb import cache, memory, schema
from ksb.config import Config, param
from ksb.errors import ConfigError
from ksb.sim import luminosity
from ksb.sim.cosmology import Cosmology
from ksb.sim.kcorrection import MAGSYS, Band, KTable
from ksb.sim.shear import shear_ellipse, shear_matrix

ARCSEC_PER_RAD = 180.0 / np.pi * 3600.0
RE_TO_H = 1.67835  # effective radius / scale length of an exponential disk


@dataclass(frozen=True)
class StuffConfig(Config):
    """Every parameter of the model: the ksb-stuff options (declared once, here).

    Defaults are Stuff's, field and cosmology the paper's.  Per-type tuples
    have one entry per Hubble type (``hubble_t``).  Magnitudes in the
    reference band and the LF parameters are, as in Stuff, for h = 1
    (M - 5 log10 h, phi* in h^3 Mpc^-3, sizes in h^-1 kpc).  Options
    ``lf.*``, ``disk.*`` and ``bulge.*`` are the fields ``lf_*``, ``disk_*``
    and ``bulge_*``.
    """

    # field
    nx: int = param(2048, "pix", "field width (the paper: 2048)", ge=1, le=10**6)
    ny: int = param(2048, "pix", "field height", ge=1, le=10**6)
    pixscale: float = param(0.206, "arcsec", "pixel scale (the paper: 0.206)", ge=1e-4, le=3600.0)
    margin: float = param(0.05, "", "galaxies are also placed this fraction of the field "
                          "beyond each edge (x, y outside 0.5 ... n + 0.5), as Stuff does",
                          ge=0.0, le=1.0)
    # photometry
    band: str = param("ACS_wfc_F814W", "", "observed band: a GalSim bandpass (LSST_u ... "
                      "LSST_y, ACS_wfc_F435W ... F850LP, WFC3_...) or B_J; the default is the "
                      "paper's I")
    magsys: str = param("vega", "", "magnitude system of mag", choices=MAGSYS)
    ref_band: str = param("B_J", "", "band of the luminosity functions (Stuff: B_J, Couch & "
                          "Newell, built in)")
    ref_magsys: str = param("vega", "", "magnitude system of the luminosity functions",
                            choices=MAGSYS)
    mag_limits: tuple = param((16.0, 28.0), "mag", "keep galaxies with bright <= mag <= "
                              "faint", length=2, ge=-100.0, le=100.0)
    limit_band: str = param("observed", "", "band of mag_limits: the observed band, or the "
                            "reference band as Stuff does", choices=("observed", "reference"))
    igm: bool = param(True, "", "Madau (1995) intergalactic absorption")
    r_v: float = param(3.1, "", "R_V of the internal extinction law (Cardelli et al. 1989)",
                       ge=1.0, le=10.0)
    # cosmology
    h0: float = param(65.0, "km/s/Mpc", "Hubble constant (the paper: 65)", ge=1.0, le=1000.0)
    omega_m: float = param(0.3, "", "matter density", ge=0.0, le=10.0)
    omega_l: float = param(0.7, "", "cosmological-constant density", ge=0.0, le=10.0)
    zmax: float = param(20.0, "", "farthest redshift simulated", ge=0.01, le=20.0)
    slice_depth: float = param(5.0, "Mpc/h", "comoving depth of a redshift slice", ge=0.01, le=1e4)
    # galaxy types
    hubble_t: tuple = param((-6.0, -2.0, 2.0, 4.0, 6.0, 10.0), "", "de Vaucouleurs stage T "
                            "of each galaxy type; its length is the number of types, every "
                            "per-type list must match", ge=-10.0, le=20.0)
    bt: tuple = param((1.0, 0.57, 0.32, 0.16, 0.049, 0.0), "", "bulge/total in the reference "
                      "band, per type", ge=0.0, le=1.0)
    sed_bulge: tuple = param(("E", "E", "E", "E", "E", "E"), "", "bulge SED per type (E, Sbc, "
                             "Scd, Im: GalSim's CWW templates), comma-separated", item=str)
    sed_disk: tuple = param(("E", "E", "Sbc", "Sbc", "Scd", "Im"), "", "disk SED per type, "
                            "comma-separated", item=str)
    # luminosity functions (reference band)
    lf_phistar: tuple = param((4.95e-3, 4.95e-3, 7.2e-3, 5.0e-3, 1.2e-3, 1.2e-3), "h^3/Mpc^3",
                              "Schechter phi* per type", ge=0.0, le=1.0, name="lf.phistar")
    lf_mstar: tuple = param((-19.58, -19.58, -19.53, -19.17, -19.15, -19.15), "mag",
                            "Schechter M* - 5 log10 h per type", ge=-40.0, le=0.0, name="lf.mstar")
    lf_alpha: tuple = param((-0.54, -0.54, -0.99, -1.24, -1.50, -1.50), "",
                            "Schechter alpha per type", ge=-5.0, le=5.0, name="lf.alpha")
    lf_phistar_evol: tuple = param((-1.7, -1.7, -1.2, -1.2, -1.2, 1.9), "",
                                   "dln(phi*)/dln(1+z) per type", ge=-20.0, le=20.0,
                                   name="lf.phistar_evol")
    lf_mstar_evol: tuple = param((-1.0, -1.0, -1.0, -1.0, -1.0, -1.5), "mag",
                                 "dM*/dln(1+z) per type", ge=-20.0, le=20.0, name="lf.mstar_evol")
    lf_mag_limits: tuple = param((-27.0, -13.0), "mag", "bright and faint limits of the "
                                 "luminosity functions (M - 5 log10 h)", length=2,
                                 ge=-40.0, le=0.0, name="lf.mag_limits")
    # internal extinction (de Vaucouleurs' alpha per type)
    disk_extinct: tuple = param((0.0, 0.75, 1.23, 1.47, 1.47, 1.23), "mag", "internal "
                                "extinction alpha per type: alpha log10(1/cos i) in the "
                                "reference band", ge=0.0, le=10.0, name="disk.extinct")
    # disk sizes (de Jong & Lacey 2000)
    disk_beta: float = param(-0.214, "", "de Jong & Lacey size-luminosity slope: h ~ L^-beta",
                             ge=-5.0, le=5.0, name="disk.beta")
    disk_rstar: float = param(3.85, "kpc/h", "effective radius of an L* disk",
                              ge=0.0, le=1000.0, name="disk.rstar")
    disk_sigma_lambda: float = param(0.36, "", "log-normal scatter of disk sizes (sigma of "
                                     "ln h)", ge=0.0, le=5.0, name="disk.sigma_lambda")
    disk_revol: float = param(-0.40, "", "disk size evolution dln(h)/dln(1+z)",
                              ge=-10.0, le=10.0, name="disk.revol")
    disk_thickness: float = param(0.1, "", "axis ratio of an edge-on disk (Stuff: 0)",
                                  ge=0.0, le=1.0, name="disk.thickness")
    # bulge sizes (Binggeli et al. 1984)
    bulge_mknee: float = param(-20.0, "mag", "Binggeli et al. knee magnitude (M - 5 log10 h)",
                               ge=-40.0, le=0.0, name="bulge.mknee")
    bulge_rknee: float = param(1.58, "kpc/h", "bulge effective radius at the knee",
                               ge=0.0, le=1000.0, name="bulge.rknee")
    bulge_revol: float = param(-0.50, "", "bulge size evolution dln(re)/dln(1+z)",
                               ge=-10.0, le=10.0, name="bulge.revol")
    bulge_q_mean: float = param(0.65, "", "mean intrinsic bulge axis ratio", ge=0.0, le=1.0,
                                name="bulge.q_mean")
    bulge_q_sigma: float = param(0.18, "", "its scatter", ge=0.0, le=1.0, name="bulge.q_sigma")
    # inclinations
    inclination: str = param("isotropic", "", "disk inclinations: isotropic (cos i uniform) "
                             "or uniform_angle (Stuff: i uniform in 0 ... max_inclination)",
                             choices=("isotropic", "uniform_angle"))
    max_inclination: float = param(85.0, "deg", "largest inclination for uniform_angle; the "
                                   "extinction is capped at this inclination", ge=1.0, le=90.0)

    #: the per-type fields, one entry per Hubble type
    PER_TYPE = ("bt", "sed_bulge", "sed_disk", "lf_phistar", "lf_mstar", "lf_alpha",
                "lf_phistar_evol", "lf_mstar_evol", "disk_extinct")

    def check(self):
        """Per-type tuples as long as ``hubble_t``; magnitude limits increasing."""
        names = {o.path[-1]: o.name for o in self.options()}
        n = len(self.hubble_t)
        for f in self.PER_TYPE:
            k = len(getattr(self, f))
            if k != n:
                raise ConfigError(f"{k} {'entry' if k == 1 else 'entries'} for {n} galaxy "
                                  "types (hubble_t)", names[f])
        for f in ("mag_limits", "lf_mag_limits"):
            bright, faint = getattr(self, f)
            if bright >= faint:
                raise ConfigError(f"must be two increasing magnitudes (bright, faint), not "
                                  f"{bright:g}, {faint:g}", names[f])
        # a universe with light from every redshift up to zmax: E(z)^2 > 0 there
        # (omega_m = omega_l = 10 has none beyond z ~ 0.4)
        a = 1.0 + np.linspace(0.0, self.zmax, 2001)
        e2 = self.omega_m * a**3 + (1.0 - self.omega_m - self.omega_l) * a**2 + self.omega_l
        if not (e2 > 0).all():
            z = float(a[np.argmax(e2 <= 0)] - 1.0)
            raise ConfigError(f"omega_m = {self.omega_m:g} and omega_l = {self.omega_l:g} give "
                              f"no universe out to zmax = {self.zmax:g} (H(z)^2 <= 0 at z = "
                              f"{z:.3g})", "omega_l")

    def with_(self, **kw):
        """A copy with some values changed (validated)."""
        return replace(self, **kw)


class Model:
    """The parts of the model that do not depend on the random draws.

    Building it (cosmology and K-correction tables) takes a fraction of a
    second; :func:`make_catalogue` reuses one when given.
    """

    DM_GRID = np.arange(0.0, 1.75, 0.125)  # reference-band internal extinction [mag]

    def __init__(self, cfg):
        self.cfg = cfg
        self.cosmo = Cosmology(cfg.h0, cfg.omega_m, cfg.omega_l, zmax=cfg.zmax)
        h = self.cosmo.h
        self.delta_mh = 5.0 * np.log10(h)  # M(h=1) -> M for this H0
        zg = np.expm1(np.linspace(0.0, np.log1p(cfg.zmax), 300))
        dmax = max(cfg.disk_extinct) * -np.log10(np.cos(np.radians(cfg.max_inclination)))
        self.dm_grid = self.DM_GRID[self.DM_GRID <= dmax + self.DM_GRID[1]]
        if len(self.dm_grid) < 2:
            self.dm_grid = self.DM_GRID[:2]
        seds = sorted(set(cfg.sed_bulge) | set(cfg.sed_disk))
        reference = cfg.limit_band == "reference"

        def build():
            band = Band(cfg.band, cfg.magsys)
            ref = Band(cfg.ref_band, cfg.ref_magsys)
            out = {f"obs_{s}": KTable(s, band, ref, zg, self.dm_grid, cfg.igm, cfg.r_v).k
                   for s in seds}
            if reference:
                # Stuff's cut on the redshifted reference band, which it computes without
                # intergalactic absorption (only the observed bands get it)
                out.update({f"lim_{s}": KTable(s, ref, ref, zg, self.dm_grid, False,
                                               cfg.r_v).k for s in seds})
            return out

        # the tables (and the GalSim import they need) are cached on disk
        key = [1, cache.source(cfg.band), cfg.magsys, cache.source(cfg.ref_band),
               cfg.ref_magsys, cfg.zmax, self.dm_grid.tolist(), cfg.igm, cfg.r_v,
               [cache.source(s) for s in seds], reference]
        tab = cache.arrays("ktables", key, build)
        self.k_obs = {s: KTable.from_table(s, zg, self.dm_grid, tab[f"obs_{s}"]) for s in seds}
        self.k_lim = ({s: KTable.from_table(s, zg, self.dm_grid, tab[f"lim_{s}"])
                       for s in seds} if reference else self.k_obs)
        self.z_grid = zg

    # -- photometry ---------------------------------------------------------------
    def k_total(self, tables, t, z, dm):
        """Total K' of type t: -2.5 log10(bt k_b + (1 - bt) k_d), and B/T seen."""
        bt = self.cfg.bt[t]
        kb = 10.0 ** (-0.4 * tables[self.cfg.sed_bulge[t]](z, dm)) if bt > 0 else 0.0
        kd = 10.0 ** (-0.4 * tables[self.cfg.sed_disk[t]](z, dm)) if bt < 1 else 0.0
        kt = bt * kb + (1.0 - bt) * kd
        with np.errstate(divide="ignore", invalid="ignore"):
            return -2.5 * np.log10(kt), np.where(kt > 0, bt * kb / kt, bt)

    def faintest_absmag(self, t, zlo, zhi):
        """Faintest M that can pass the magnitude limit anywhere in each slice.

        The brightest apparent magnitude of M = 0 over the slice's redshifts
        (grid nodes inside and both edges) and over every extinction.
        """
        zg = self.z_grid
        nodes = [np.asarray(zlo), np.asarray(zhi)]
        m0 = []
        for zz in nodes:
            m0.append(self._m0_min(t, zz))
        node_m0 = self._m0_min(t, zg)
        best = np.minimum(m0[0], m0[1])
        # grid nodes strictly inside a slice (slices are usually thinner than the grid)
        i0 = np.searchsorted(zg, zlo, side="right")
        i1 = np.searchsorted(zg, zhi, side="left")
        inside = np.flatnonzero(i1 > i0)
        for s in inside:
            best[s] = min(best[s], node_m0[i0[s]:i1[s]].min())
        with np.errstate(invalid="ignore"):
            return self.cfg.mag_limits[1] - best

    def _m0_min(self, t, z):
        z = np.asarray(z, dtype=float)
        mu = self.cosmo.distmod(z)
        k = np.full(z.shape, np.inf)
        for d in self.dm_grid:
            k = np.minimum(k, self.k_total(self.k_lim, t, z, np.full(z.shape, d))[0])
        return mu + k


def make_catalogue(cfg, rng, g1=0.0, g2=0.0, rotate=0.0, model=None):
    """A Stuff galaxy catalogue.

    Parameters
    ----------
    cfg : StuffConfig
    rng : numpy.random.Generator
        All random draws come from it, in a fixed order, before the shear
        and the rotation, so ``rotate`` and (g1, g2) change nothing else.
    g1, g2 : float
        Constant reduced shear (GalSim convention, |g| < 1; else
        :class:`~ksb.errors.KsbValueError`, before any work).
    rotate : float
        Angle [deg] added to every intrinsic position angle.
    model : Model, optional
        Precomputed tables for ``cfg``.

    Returns
    -------
    numpy structured array
        The ``catalogue`` table of :mod:`ksb.schema`, one row per galaxy
        inside ``cfg.mag_limits``; x, y 1-based pixels (the field spans
        0.5 ... nx + 0.5; the margin lies outside), sizes in arcsec
        (semi-major axes), angles in deg CCW from +x.
    """
    shear_matrix(g1, g2)  # |g| < 1, checked before the work
    model = Model(cfg) if model is None else model
    cosmo = model.cosmo
    h = cosmo.h
    dmh = model.delta_mh
    width = cfg.nx * (1.0 + 2.0 * cfg.margin)
    height = cfg.ny * (1.0 + 2.0 * cfg.margin)
    omega = width * height * (cfg.pixscale / ARCSEC_PER_RAD) ** 2  # sr
    zlo, zhi, vol = cosmo.slices(cfg.slice_depth / h, cfg.zmax)
    zmid = 0.5 * (zlo + zhi)
    m_bright = cfg.lf_mag_limits[0] + dmh
    # the mean counts of every type and slice first (no random draw): the memory
    # the galaxies will take is known before any is drawn
    means, faint = [], []
    for t in range(len(cfg.hubble_t)):
        mstar0 = cfg.lf_mstar[t] + dmh
        phistar0 = cfg.lf_phistar[t] * h ** 3  # Mpc^-3
        ms, ps = luminosity.evolve(mstar0, phistar0, cfg.lf_mstar_evol[t],
                                   cfg.lf_phistar_evol[t], zmid)
        m_faint = np.minimum(cfg.lf_mag_limits[1] + dmh, model.faintest_absmag(t, zlo, zhi))
        ok = m_faint > m_bright
        mean = np.zeros(len(zlo))
        mean[ok] = vol[ok] * omega * luminosity.number(m_bright, m_faint[ok], ps[ok],
                                                       ms[ok], cfg.lf_alpha[t])
        means.append(mean)
        faint.append(m_faint)
    total = float(np.sum([m.sum() for m in means]))
    memory.require(memory.STUFF_PER_GALAXY * total, f"a {cfg.nx} x {cfg.ny} field of "
                   f"{total:.3g} galaxies", "--nx, --ny")
    parts = []
    for t in range(len(cfg.hubble_t)):
        mstar0 = cfg.lf_mstar[t] + dmh
        phistar0 = cfg.lf_phistar[t] * h ** 3  # Mpc^-3
        mean, m_faint = means[t], faint[t]
        n = rng.poisson(mean)
        sl = np.repeat(np.arange(len(zlo)), n)
        z = zlo[sl] + (zhi[sl] - zlo[sl]) * rng.random(len(sl))
        ms_z, _ = luminosity.evolve(mstar0, phistar0, cfg.lf_mstar_evol[t],
                                    cfg.lf_phistar_evol[t], z)
        absmag = luminosity.sample(rng, m_bright, m_faint[sl], ms_z, cfg.lf_alpha[t])
        parts.append(_galaxies(cfg, model, rng, t, z, absmag, ms_z - mstar0, mstar0))
    cat = np.concatenate(parts) if parts else schema.empty("catalogue", 0)
    lo, hi = cfg.mag_limits
    mlim = cat["_mlim"]
    cat = cat[(mlim >= lo) & (mlim <= hi)]
    out = schema.empty("catalogue", len(cat))
    for name in out.dtype.names:
        if name in cat.dtype.names:
            out[name] = cat[name]
    # positions: uniform over field + margins, 1-based pixel coordinates
    n = len(out)
    out["id"] = np.arange(1, n + 1)
    _shapes(out, cat, g1, g2, rotate)
    # positions last, drawn for the kept galaxies only
    out["x"] = 0.5 - cfg.margin * cfg.nx + width * cat["_u"]
    out["y"] = 0.5 - cfg.margin * cfg.ny + height * cat["_v"]
    return out


_WORK = [("type", "i4"), ("hubble_t", "f8"), ("z", "f8"), ("absmag", "f8"), ("mag", "f8"),
         ("_mlim", "f8"), ("bt", "f8"), ("incl", "f8"), ("bulge_re0", "f8"),
         ("bulge_q0", "f8"), ("pa", "f8"), ("disk_h0", "f8"), ("disk_q0", "f8"),
         ("_u", "f8"), ("_v", "f8")]


def _galaxies(cfg, model, rng, t, z, absmag, dm_evol, mstar0):
    """Inclination, photometry, sizes, shapes of galaxies of type t (one draw order)."""
    n = len(z)
    g = np.zeros(n, dtype=_WORK)
    g["type"], g["hubble_t"], g["z"], g["absmag"] = t, cfg.hubble_t[t], z, absmag
    cosmo = model.cosmo
    bt = cfg.bt[t]
    # inclination: isotropic (cos i uniform) or Stuff's uniform in angle
    u = rng.random(n)
    if cfg.inclination == "uniform_angle":
        incl = u * cfg.max_inclination
    else:
        incl = np.degrees(np.arccos(u))
    cosi = np.cos(np.radians(incl))
    g["incl"] = incl
    # internal extinction in the reference band (Stuff: alpha log10(1/cos i))
    cos_cap = np.cos(np.radians(cfg.max_inclination))
    dm_ext = -cfg.disk_extinct[t] * np.log10(np.maximum(cosi, cos_cap))
    mu = cosmo.distmod(z)
    k_t, bt_obs = model.k_total(model.k_obs, t, z, dm_ext)
    g["mag"] = absmag + mu + k_t
    g["bt"] = bt_obs
    if model.k_lim is model.k_obs:
        g["_mlim"] = g["mag"]
    else:
        g["_mlim"] = absmag + mu + model.k_total(model.k_lim, t, z, dm_ext)[0]
    # sizes [kpc] -> arcsec through D_A [Mpc]
    da_kpc = cosmo.angular_distance(z) * 1e3
    h = cosmo.h
    gauss = rng.standard_normal(n)
    if bt < 1.0:
        m_disk = absmag - 2.5 * np.log10(1.0 - bt) - dm_evol
        h_kpc = (cfg.disk_rstar / h / RE_TO_H
                 * np.exp(luminosity.LN10_04 * cfg.disk_beta * (m_disk - mstar0)
                          + cfg.disk_sigma_lambda * gauss)
                 * (1.0 + z) ** cfg.disk_revol)
        g["disk_h0"] = h_kpc / da_kpc * ARCSEC_PER_RAD
    q0 = cfg.disk_thickness
    g["disk_q0"] = np.sqrt(cosi ** 2 + q0 ** 2 * (1.0 - cosi ** 2))
    qb = np.abs(cfg.bulge_q_mean + cfg.bulge_q_sigma * rng.standard_normal(n))
    qb = np.clip(qb, 0.05, 1.0)
    g["bulge_q0"] = np.sqrt(cosi ** 2 + qb ** 2 * (1.0 - cosi ** 2))
    if bt > 0.0:
        m_bulge = absmag - 2.5 * np.log10(bt) - dm_evol - (cfg.bulge_mknee + model.delta_mh)
        slope = np.where(m_bulge < 0.0, 0.3, 0.1)
        re_kpc = cfg.bulge_rknee / h * 10.0 ** (-slope * m_bulge) * (1.0 + z) ** cfg.bulge_revol
        g["bulge_re0"] = re_kpc / da_kpc * ARCSEC_PER_RAD
    g["pa"] = rng.uniform(-180.0, 180.0, n)
    g["_u"], g["_v"] = rng.random(n), rng.random(n)
    return g


def _shapes(out, cat, g1, g2, rotate):
    """Intrinsic (rotated) and sheared bulge and disk columns of ``out``."""
    pa0 = (cat["pa"] + rotate + 180.0) % 360.0 - 180.0
    out["bulge_pa0"] = pa0
    out["disk_pa0"] = pa0
    for comp, size in (("bulge", "re"), ("disk", "h")):
        a0 = cat[f"{comp}_{size}0"]
        q0 = cat[f"{comp}_q0"]
        out[f"{comp}_{size}0"], out[f"{comp}_q0"] = a0, q0
        if g1 == 0.0 and g2 == 0.0:  # rendered = intrinsic, bit for bit
            out[f"{comp}_{size}"], out[f"{comp}_q"], out[f"{comp}_pa"] = a0, q0, pa0
            continue
        # the map is linear in size: shear the unit ellipse, then scale
        a1, q1, pa1 = shear_ellipse(np.ones_like(a0), q0, pa0, g1, g2)
        out[f"{comp}_{size}"] = a0 * a1
        out[f"{comp}_q"] = q1
        out[f"{comp}_pa"] = pa1
