"""ksb-skymaker CATALOG -o IMAGE: simulate an image (E. Bertin's SkyMaker)."""

import contextlib
import gzip
import os

import numpy as np

from .. import config, memory
from .. import wcs as skywcs
from ..config import Option
from ..errors import InputError
from ..fits import (
    atomic_output,
    check_numeric,
    read_table,
    split_spec,
    table_rows,
    write_image,
    write_table,
)
from ..progress import Progress
from ..provenance import merge
from ..sim.skylist import parse_skymaker_list, read_skymaker_list
from ..sim.skymaker import GALAXY_COLUMNS, SkyConfig, header_cards, simulate, wcs_cards
from .common import Tool

#: the image's options are SkyConfig's (psf.* from its PSFConfig); these are the run's own
OPTIONS = SkyConfig.options() + (
    Option("truth", str, None, "", "also write this FITS table of every rendered object: "
           "id x y (1-based) mag flux is_star"),
    Option("psf_out", str, None, "", "also write the PSF at the field centre to this FITS "
           "image (49 x 49, unit sum, pixel response included)"),
)

DESCRIPTION = (
    "Method (Erben et al. 2001, appendix): PSF = telescope diffraction (pupil with "
    "obstruction and spider arms, aberrations as pupil phase terms normalised in d80, "
    "SkyMaker's constants) x long-exposure Kolmogorov seeing x tracking drift (top-hat) "
    "and jitter (Gaussian) x pixel footprint, all as transfer functions; galaxies = "
    "de Vaucouleurs (or Sersic, code 210) bulge + exponential disk, sizes along the "
    "semi-major axis, drawn analytically in Fourier space (exact flux, wings cut at an "
    "isophote, no boxy edge); stars from counts (42000 / deg^2 to I = 25, slope 0.3) "
    "plus any code-100 rows of the list; the r^-2 aureole; uniform sky, Poisson photon "
    "and Gaussian read-out noise; saturation clip. The image is float32 in ADU with "
    "GAIN, SATURATE, MAGZP, PIXSCALE, SEEING, the PSF parameters and a TAN WCS "
    "(wcs.ra, wcs.dec at the centre pixel, CD = PIXSCALE turned by wcs.rotation) in the "
    "header; --truth adds ra, dec [deg] to its table. "
    "Positions in the catalogue are 1-based FITS pixels; objects centred outside the "
    "frame (within the aureole margin) are drawn too."
)


def read_catalog(path, rng):
    """A FITS table (ksb-stuff catalogue; ``FILE[EXT]`` allowed) or a SkyMaker ASCII
    list, either of them gzipped; returns the table and its HISTORY (empty for a
    list).  An empty file, a list without an object line or a file that is
    neither is an InputError (a catalogue that says nothing is a mistake, not an
    image of stars only); a FITS table without rows is a valid empty catalogue."""
    name = split_spec(path)[0]
    if os.path.isdir(name):
        raise InputError("is a directory, not a catalogue", path)
    if not os.path.isfile(name):
        raise InputError("is not a regular file (a device, pipe or socket), not a catalogue",
                         path)
    with open(name, "rb") as fh:
        head = fh.read(9)
    packed = head[:2] == b"\x1f\x8b"
    if packed:  # gzip, as CFITSIO reads it: look inside
        try:
            with gzip.open(name, "rb") as fh:
                head = fh.read(9)
        except (OSError, EOFError) as exc:
            raise InputError(f"not a readable gzip file ({type(exc).__name__})", path) from None
    if not head:
        raise InputError("is empty: neither a FITS table nor a SkyMaker list", path)
    if head.startswith(b"SIMPLE"):
        table, header = read_table(path, required=("x", "y", "mag"))
        check_numeric(table, GALAXY_COLUMNS + ("id", "code", "bulge_n"), path)
        return table, header.get("HISTORY", [])
    if packed:
        try:
            with gzip.open(name, "rt", encoding="ascii") as fh:
                text = fh.read()
        except (OSError, EOFError, UnicodeDecodeError) as exc:
            raise InputError(f"cannot read as an ASCII list ({type(exc).__name__})",
                             path) from None
        table = parse_skymaker_list(text, source=path, rng=rng)
    else:
        table = read_skymaker_list(path, rng=rng)
    if len(table) == 0:
        raise InputError("holds no object line (100 for a star, 200 or 210 for a galaxy): "
                         "neither a SkyMaker list nor a FITS table", path)
    return table, []


def sky_config(path=None):
    """The :class:`SkyConfig` a YAML file gives ksb-skymaker (validated, defaults filled)."""
    return SkyConfig.from_values(config.load(path, TOOL.options, "skymaker") if path else {})


def estimate(r):
    """The memory of the image with its aureole margin, the optical PSF and the
    objects (catalogue rows, internal stars), from the options."""
    cfg = r.make(SkyConfig)
    m = cfg.margin
    h, w = cfg.ny + 2 * m, cfg.nx + 2 * m
    parts = [(memory.SKYMAKER_PER_PIXEL * h * w,
              f"a {cfg.nx} x {cfg.ny} image" + (f" (with its {m}-pixel aureole margin)"
                                                if m else ""), "--nx, --ny")]
    if cfg.psf.model == "optical":
        # the pupil grid (ksb.sim.optics.PupilGrid): m1 / du cells across the mirror,
        # du = lambda / (optics_size * pixscale), and the baselines beyond it
        c = cfg.psf
        m = (c.pupil.m1 * c.optics_size * cfg.pixscale / 206264.806 / (c.wavelength * 1e-6)
             + c.optics_size + 8)
        parts.append((memory.OPTICS_PER_CELL * m * m,
                      f"the optical PSF (a pupil grid of {m:.3g}^2 cells: psf.m1, "
                      "psf.optics_size, pixscale, psf.wavelength)", "--psf-optics-size"))
    area = h * w * (cfg.pixscale / 3600.0) ** 2
    parts.append((memory.SKYMAKER_PER_OBJECT * cfg.star_density * area,
                  f"{cfg.star_density * area:.3g} internal stars", "--stars-density"))
    path = r.inputs["CATALOG"]
    name = split_spec(path)[0]
    try:
        rows = table_rows(path)
    except InputError:  # a SkyMaker list (or not a catalogue: read_catalog says so)
        rows = os.path.getsize(name) // 20 if os.path.isfile(name) else 0
    parts.append((memory.SKYMAKER_PER_OBJECT * rows, f"a catalogue of {rows} rows", path))
    return parts


def run(r):
    c = r.config
    cat_path = r.inputs["CATALOG"]
    cfg = r.make(SkyConfig)
    rng = np.random.default_rng(np.random.SeedSequence([c["seed"], 2]))
    table, history = read_catalog(cat_path, rng)
    with Progress(len(table), "ksb-skymaker", quiet=r.quiet) as bar:
        def progress(done, total):
            bar.total = total
            bar.update(done)
        sim = simulate(table, cfg, seed=c["seed"], source=cat_path, progress=progress)
    # all outputs appear together, or none (each is renamed into place at the end)
    with contextlib.ExitStack() as stack:
        tmp_image = stack.enter_context(atomic_output(r.output))
        tmp_truth = stack.enter_context(atomic_output(c["truth"])) if c["truth"] else None
        tmp_psf = stack.enter_context(atomic_output(c["psf_out"])) if c["psf_out"] else None
        # the catalogue's HISTORY goes on into every product
        cards = r.cards(previous=merge(history))
        wcs = wcs_cards(cfg)
        write_image(tmp_image, sim.image, header=cards + header_cards(cfg, sim) + wcs)
        if tmp_truth:
            sky = skywcs.from_header({k: v for k, v, _ in wcs}, "wcs")
            write_table(tmp_truth, skywcs.add_radec(sim.truth, sky), header=cards + [
                ("MAGZP", cfg.magzp, "magnitude zero-point")] + wcs, table_name="truth")
        if tmp_psf:
            write_image(tmp_psf, sim.psf_image, header=cards + header_cards(cfg, sim)
                        + [("PSFCEN", 25, "PSF centroid pixel (1-based, both axes)")])
    r.log(f"{sim.ngals} galaxies and {sim.nstars} stars, sky {sim.sky:.1f} ADU, "
          f"sigma {sim.sigma:.2f} ADU -> {r.output}")


TOOL = Tool(
    "ksb-skymaker", "skymaker",
    "Simulate a sky image from a galaxy catalogue: stars, galaxies, PSF, aureole, sky "
    "and noise (E. Bertin's SkyMaker as Erben et al. 2001 describe it).",
    [("CATALOG", ("FITS table from ksb-stuff (x y mag bt bulge_re bulge_q bulge_pa "
                  "disk_h disk_q disk_pa; sizes in arcsec along the semi-major axis, angles "
                  "in deg) or a SkyMaker ASCII list (100 star: x y mag; 200 galaxy: x y mag "
                  "bt bulge_re bulge_q bulge_pa disk_h disk_q disk_pa [z]; 210: as 200 with "
                  "the Sersic n after bt)."))],
    OPTIONS, run, DESCRIPTION, seed=True, outputs=("truth", "psf_out"), configs=(SkyConfig,),
    estimate=estimate)


def main(argv=None):
    """Console entry point; returns the exit status."""
    return TOOL.main(argv)
