"""ksb-stuff -o CATALOG.fits: a galaxy catalogue with Stuff's model, optionally sheared."""

import numpy as np

from .. import config, schema
from ..config import Option
from ..fits import atomic_output, write_table
from ..sim.skylist import format_skymaker_list
from ..sim.stuff import StuffConfig, make_catalogue
from .common import Tool

#: the model's options are StuffConfig's; these are the run's own
OPTIONS = StuffConfig.options() + (
    Option("g1", float, 0.0, "", "reduced shear g1 applied to bulge and disk exactly "
           "(GalSim sign: g1 > 0 stretches along x; areas and magnitudes are kept, no "
           "convergence)", ge=-1.0, le=1.0),
    Option("g2", float, 0.0, "", "reduced shear g2 (g2 > 0 stretches along x = y)",
           ge=-1.0, le=1.0),
    Option("rotate", float, 0.0, "deg", "add this angle to every intrinsic position angle "
           "(90 with the same seed: the ring partner, intrinsic ellipticities flipped)",
           ge=-360.0, le=360.0),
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
    "Output columns: " + schema.help_columns("catalogue") + " (the field is 0.5 ... "
    "nx + 0.5; type is the 0-based index into hubble_t, default 0=E 1=S0 2=Sab 3=Sbc "
    "4=Scd 5=Irr; sizes along the semi-major axis; bulge_* and disk_* as rendered "
    "(sheared), the *0 columns intrinsic). Header: G1 G2 SEED ROTATE, NX NY PIXSCALE "
    "BAND MAGSYS, and the effective configuration."
)


def stuff_config(path=None):
    """The :class:`StuffConfig` a YAML file gives ksb-stuff (validated, defaults filled)."""
    return StuffConfig.from_values(config.load(path, TOOL.options, "stuff") if path else {})


def run(r):
    c = r.config
    cfg = r.make(StuffConfig)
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
              ("MAGSYS", cfg.magsys, "magnitude system of mag")]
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
    [], OPTIONS, run, DESCRIPTION, seed=True, outputs=("list",), configs=(StuffConfig,))


def main(argv=None):
    """Console entry point; returns the exit status."""
    return TOOL.main(argv)
