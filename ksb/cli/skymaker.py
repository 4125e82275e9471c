"""ksb-skymaker CATALOG -o IMAGE: simulate an image (E. Bertin's SkyMaker)."""

import contextlib

import numpy as np

from .. import config
from .. import wcs as skywcs
from ..config import Option
from ..fits import atomic_output, read_table, split_spec, write_image, write_table
from ..progress import Progress
from ..provenance import merge
from ..sim.skylist import read_skymaker_list
from ..sim.skymaker import SkyConfig, header_cards, simulate, wcs_cards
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
    list; returns the table and its HISTORY (empty for a list)."""
    with open(split_spec(path)[0], "rb") as fh:
        head = fh.read(9)
    if head.startswith(b"SIMPLE"):
        table, header = read_table(path, required=("x", "y", "mag"))
        return table, header.get("HISTORY", [])
    return read_skymaker_list(path, rng=rng), []


def sky_config(path=None):
    """The :class:`SkyConfig` a YAML file gives ksb-skymaker (validated, defaults filled)."""
    return SkyConfig.from_values(config.load(path, TOOL.options, "skymaker") if path else {})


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
    OPTIONS, run, DESCRIPTION, seed=True, outputs=("truth", "psf_out"))


def main(argv=None):
    """Console entry point; returns the exit status."""
    return TOOL.main(argv)
