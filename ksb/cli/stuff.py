"""ksb-stuff -o CATALOG.fits: a galaxy catalogue with Stuff's model, optionally sheared."""

import numpy as np

from .. import config
from ..config import Option
from ..errors import ConfigError
from ..fits import atomic_output, write_table
from ..sim.shear import shear_matrix
from ..sim.skylist import format_skymaker_list
from ..sim.stuff import StuffConfig, make_catalogue
from .common import Tool

D = StuffConfig()


def _csv(values):
    return ",".join(values)


OPTIONS = (
    Option("nx", int, D.nx, "pix", "field width (the paper: 2048)", ge=1),
    Option("ny", int, D.ny, "pix", "field height", ge=1),
    Option("pixscale", float, D.pixscale, "arcsec", "pixel scale (the paper: 0.206)",
           ge=1e-4),
    Option("margin", float, D.margin, "", "galaxies are also placed this fraction of the "
           "field beyond each edge (x, y outside 0.5 ... n + 0.5), as Stuff does", ge=0.0,
           le=1.0),
    Option("band", str, D.band, "", "observed band: a GalSim bandpass (LSST_u ... LSST_y, "
           "ACS_wfc_F435W ... F850LP, WFC3_...) or B_J; the default is the paper's I"),
    Option("magsys", str, D.magsys, "", "magnitude system of mag", choices=("AB", "vega")),
    Option("ref_band", str, D.ref_band, "", "band of the luminosity functions (Stuff: "
           "B_J, Couch & Newell, built in)"),
    Option("ref_magsys", str, D.ref_magsys, "", "magnitude system of the luminosity "
           "functions", choices=("AB", "vega")),
    Option("mag_limits", tuple, tuple(D.mag_limits), "mag", "keep galaxies with bright <= "
           "mag <= faint"),
    Option("limit_band", str, D.limit_band, "", "band of mag_limits: the observed band, or "
           "the reference band as Stuff does", choices=("observed", "reference")),
    Option("igm", bool, D.igm, "", "Madau (1995) intergalactic absorption"),
    Option("r_v", float, D.r_v, "", "R_V of the internal extinction law (Cardelli et al. "
           "1989)", ge=1.0, le=10.0),
    Option("h0", float, D.h0, "km/s/Mpc", "Hubble constant (the paper: 65)", ge=1.0),
    Option("omega_m", float, D.omega_m, "", "matter density", ge=0.0, le=10.0),
    Option("omega_l", float, D.omega_l, "", "cosmological-constant density", ge=0.0,
           le=10.0),
    Option("zmax", float, D.zmax, "", "farthest redshift simulated", ge=0.01, le=20.0),
    Option("slice_depth", float, D.slice_depth, "Mpc/h", "comoving depth of a redshift "
           "slice", ge=0.01),
    Option("hubble_t", tuple, tuple(D.hubble_t), "", "de Vaucouleurs stage T of each galaxy "
           "type; its length is the number of types, every per-type list must match"),
    Option("bt", tuple, tuple(D.bt), "", "bulge/total in the reference band, per type",
           ge=0.0, le=1.0),
    Option("sed_bulge", str, _csv(D.sed_bulge), "", "bulge SED per type (E, Sbc, Scd, Im: "
           "GalSim's CWW templates), comma-separated"),
    Option("sed_disk", str, _csv(D.sed_disk), "", "disk SED per type, comma-separated"),
    Option("lf.phistar", tuple, tuple(D.lf_phistar), "h^3/Mpc^3", "Schechter phi* per type",
           ge=0.0),
    Option("lf.mstar", tuple, tuple(D.lf_mstar), "mag", "Schechter M* - 5 log10 h per type"),
    Option("lf.alpha", tuple, tuple(D.lf_alpha), "", "Schechter alpha per type"),
    Option("lf.phistar_evol", tuple, tuple(D.lf_phistar_evol), "", "dln(phi*)/dln(1+z) per "
           "type"),
    Option("lf.mstar_evol", tuple, tuple(D.lf_mstar_evol), "mag", "dM*/dln(1+z) per type"),
    Option("lf.mag_limits", tuple, tuple(D.lf_mag_limits), "mag", "bright and faint limits of "
           "the luminosity functions (M - 5 log10 h)"),
    Option("disk.extinct", tuple, tuple(D.disk_extinct), "mag", "internal extinction alpha "
           "per type: alpha log10(1/cos i) in the reference band", ge=0.0),
    Option("disk.beta", float, D.disk_beta, "", "de Jong & Lacey size-luminosity slope: "
           "h ~ L^-beta"),
    Option("disk.rstar", float, D.disk_rstar, "kpc/h", "effective radius of an L* disk",
           ge=0.0),
    Option("disk.sigma_lambda", float, D.disk_sigma_lambda, "", "log-normal scatter of disk "
           "sizes (sigma of ln h)", ge=0.0),
    Option("disk.revol", float, D.disk_revol, "", "disk size evolution dln(h)/dln(1+z)"),
    Option("disk.thickness", float, D.disk_thickness, "", "axis ratio of an edge-on disk "
           "(Stuff: 0)", ge=0.0, le=1.0),
    Option("bulge.mknee", float, D.bulge_mknee, "mag", "Binggeli et al. knee magnitude "
           "(M - 5 log10 h)"),
    Option("bulge.rknee", float, D.bulge_rknee, "kpc/h", "bulge effective radius at the "
           "knee", ge=0.0),
    Option("bulge.revol", float, D.bulge_revol, "", "bulge size evolution dln(re)/dln(1+z)"),
    Option("bulge.q_mean", float, D.bulge_q_mean, "", "mean intrinsic bulge axis ratio",
           ge=0.0, le=1.0),
    Option("bulge.q_sigma", float, D.bulge_q_sigma, "", "its scatter", ge=0.0),
    Option("inclination", str, D.inclination, "", "disk inclinations: isotropic (cos i "
           "uniform) or uniform_angle (Stuff: i uniform in 0 ... max_inclination)",
           choices=("isotropic", "uniform_angle")),
    Option("max_inclination", float, D.max_inclination, "deg", "largest inclination for "
           "uniform_angle; the extinction is capped at this inclination", ge=1.0,
           le=90.0),
    Option("g1", float, 0.0, "", "reduced shear g1 applied to bulge and disk exactly "
           "(GalSim sign: g1 > 0 stretches along x; areas and magnitudes are kept, no "
           "convergence)", ge=-1.0, le=1.0),
    Option("g2", float, 0.0, "", "reduced shear g2 (g2 > 0 stretches along x = y)",
           ge=-1.0, le=1.0),
    Option("rotate", float, 0.0, "deg", "add this angle to every intrinsic position angle "
           "(90 with the same seed: the ring partner, intrinsic ellipticities flipped)"),
    Option("list", str, None, "", "also write SkyMaker's ASCII list (code 200 lines) to "
           "this file"),
)

DESCRIPTION = (
    "Model (Bertin's Stuff, as used by Erben et al. 2001 sect. 3): redshift "
    "slices of constant comoving depth; per slice and Hubble type a Poisson "
    "number of galaxies from an evolving Schechter function in the reference "
    "band; K-corrections of bulge and disk from GalSim's CWW templates; "
    "internal extinction by inclination; de Jong & Lacey disks, Binggeli et "
    "al. bulges; a constant reduced shear applied exactly to bulge and disk "
    "separately. "
    "Output columns: id x y (1-based pixels; the field is 0.5 ... nx + 0.5) mag "
    "type (0-based index into hubble_t; default 0=E 1=S0 2=Sab 3=Sbc 4=Scd 5=Irr) "
    "hubble_t z absmag bt (observed band) incl (deg) bulge_re (arcsec, "
    "semi-major) bulge_q bulge_pa (deg) disk_h (arcsec, semi-major scale length) "
    "disk_q disk_pa: as rendered (sheared); bulge_re0 bulge_q0 bulge_pa0 disk_h0 "
    "disk_q0 disk_pa0: intrinsic. Header: G1 G2 SEED ROTATE, NX NY PIXSCALE "
    "BAND MAGSYS, and the effective configuration."
)


def stuff_config(path=None):
    """The :class:`StuffConfig` a YAML file gives ksb-stuff (validated, defaults filled)."""
    from_file = config.load(path, OPTIONS, "stuff") if path else {}
    return config_from_options(config.resolve(OPTIONS, from_file, {}))


def config_from_options(c):
    """The :class:`StuffConfig` of resolved option values (names with '.' -> '_')."""
    kw = {}
    for name in StuffConfig.names():
        key = name if name in c else name.replace("_", ".", 1)
        if key not in c:
            continue
        v = c[key]
        if name in ("sed_bulge", "sed_disk"):
            v = tuple(s.strip() for s in v.split(",") if s.strip())
        elif isinstance(v, list):
            v = tuple(v)
        kw[name] = v
    try:
        return StuffConfig(**kw)
    except ValueError as exc:
        raise ConfigError(str(exc), "config") from None


def run(r):
    c = r.config
    cfg = config_from_options(c)
    try:
        shear_matrix(c["g1"], c["g2"])
    except ValueError as exc:
        raise ConfigError(str(exc), "--g1/--g2") from None
    rng = np.random.default_rng(c["seed"])
    cat = make_catalogue(cfg, rng, g1=c["g1"], g2=c["g2"], rotate=c["rotate"])
    cards = r.cards()
    cards += [("G1", c["g1"], "applied reduced shear g1 (GalSim sign)"),
              ("G2", c["g2"], "applied reduced shear g2"),
              ("SEED", c["seed"], "random seed"),
              ("ROTATE", c["rotate"], "[deg] added to every intrinsic position angle"),
              ("NGAL", len(cat), "galaxies in the table"),
              ("NX", cfg.nx, "[pix] field width"), ("NY", cfg.ny, "[pix] field height"),
              ("PIXSCALE", cfg.pixscale, "[arcsec/pix] pixel scale"),
              ("BAND", cfg.band, "observed band of mag"),
              ("MAGSYS", cfg.magsys, "magnitude system of mag"),
              ("PIXCONV", "FITS", "x, y are 1-based; centre of first pixel = (1, 1)")]
    if c["list"]:
        text = format_skymaker_list(cat, comments=[
            (f"ksb-stuff catalogue, seed {c['seed']}, g = ({c['g1']:g}, {c['g2']:g}), "
             f"rotate {c['rotate']:g} deg"),
            ("200 x y mag bt bulge_re[\"] bulge_q bulge_pa[deg] disk_h[\"] disk_q "
             "disk_pa[deg] z T")])
        with atomic_output(c["list"]) as tmp:
            with open(tmp, "w", encoding="ascii") as f:
                f.write(text)
            write_table(r.output, cat, header=cards, table_name="catalogue")
    else:
        write_table(r.output, cat, header=cards, table_name="catalogue")
    r.log(f"{len(cat)} galaxies, {cfg.mag_limits[0]:g} <= {cfg.band} <= "
          f"{cfg.mag_limits[1]:g} -> {r.output}")


TOOL = Tool(
    "ksb-stuff", "stuff",
    "Make a galaxy catalogue with E. Bertin's Stuff model (Erben et al. 2001, "
    "sect. 3), optionally sheared by a constant reduced shear.",
    [], OPTIONS, run, DESCRIPTION, seed=True, outputs=("list",))


def main(argv=None):
    """Console entry point; returns the exit status."""
    return TOOL.main(argv)
