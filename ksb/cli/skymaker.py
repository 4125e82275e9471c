"""ksb-skymaker CATALOG -o IMAGE: simulate an image (E. Bertin's SkyMaker)."""

import contextlib

import numpy as np

from ..config import Option
from ..fits import atomic_output, read_table, write_image, write_table
from ..progress import Progress
from ..sim.optics import TERMS
from ..sim.skylist import read_skymaker_list
from ..sim.skymaker import SkyConfig, config_from_options, header_cards, simulate
from .common import Tool

D = SkyConfig()
P = D.psf
U = P.pupil

_TERM_HELP = {
    "defocus": "defocus (rho^2)", "spherical": "spherical aberration (rho^4)",
    "coma_x": "coma along x (rho^3 cos t)", "coma_y": "coma along y (rho^3 sin t)",
    "ast_0": "astigmatism at 0 deg (rho^2 cos 2t)", "ast_45": "astigmatism at 45 deg "
    "(rho^2 sin 2t)", "tri_0": "triangular aberration at 0 deg (rho^3 cos 3t)",
    "tri_30": "triangular aberration at 30 deg (rho^3 sin 3t)",
    "quad_0": "quadratic aberration at 0 deg (rho^4 cos 4t)",
    "quad_22": "quadratic aberration at 22.5 deg (rho^4 sin 4t)",
}

OPTIONS = (
    Option("nx", int, D.nx, "pix", "image width (NAXIS1)", ge=1),
    Option("ny", int, D.ny, "pix", "image height (NAXIS2)", ge=1),
    Option("pixscale", float, D.pixscale, "arcsec", "pixel scale (arcsec/pixel)", ge=1e-6),
    Option("magzp", float, D.magzp, "mag", "magnitude of 1 ADU in the image (the paper: "
           "32.6 for 12 x 600 s at CFHT)"),
    Option("gain", float, D.gain, "e-/ADU", "equivalent conversion factor (the paper: 36)",
           ge=1e-6),
    Option("ron", float, D.ron, "e-", "read-out noise of the image in equivalent "
           "electrons (12 reads of 5 e-: 17.3)", ge=0.0),
    Option("saturate", float, D.saturate, "ADU", "saturation level; pixels above are "
           "clipped (0 = none)", ge=0.0),
    Option("exptime", float, D.exptime, "s", "exposure time (header EXPTIME only)",
           ge=0.0),
    Option("sky_mag", float, D.sky_mag, "mag/arcsec2", "sky surface brightness (the "
           "paper: 19.9 in I)"),
    Option("add_sky", bool, D.add_sky, "", "leave the sky level in the image (--no-add-sky:"
           " sky-subtracted image, same noise)"),
    Option("noise", str, D.noise, "", "noise model: poisson (photon noise on sky + objects "
           "and Gaussian read-out noise), gaussian (constant sigma), none",
           choices=("poisson", "gaussian", "none")),
    Option("noise_sigma", float, D.noise_sigma, "ADU", "sigma of the gaussian noise model; "
           "default: the sky noise sqrt(sky gain + ron^2) / gain", ge=0.0),
    Option("galaxy_model", str, D.galaxy_model, "", "bulge_disk (de Vaucouleurs or Sersic "
           "bulge + exponential disk) or gaussian (one exp(-x'^2/a^2 - y'^2/b^2) with the "
           "scale, axis ratio and angle of the dominant component; paper sect. 4)",
           choices=("bulge_disk", "gaussian")),
    Option("trunc", float, D.trunc, "sigma", "cut galaxy wings at the isophote of this "
           "fraction of the sky noise sigma (keeping between trunc_keep and 99.9 % of each "
           "component's light); fluxes are renormalised to the catalogue's", ge=0.0),
    Option("trunc_keep", float, D.trunc_keep, "", "least fraction of each bulge or disk's "
           "light kept inside its truncation isophote", ge=0.5, le=0.999),
    Option("stars.density", float, D.star_density, "deg-2", "internal stars per square "
           "degree brighter than stars.faint (the paper: 42000 to I = 25; 0 = none)",
           ge=0.0),
    Option("stars.slope", float, D.star_slope, "dex/mag", "slope of the star counts "
           "d log N / dm", ge=1e-3),
    Option("stars.bright", float, D.star_bright, "mag", "bright limit of the star field"),
    Option("stars.faint", float, D.star_faint, "mag", "faint limit of the star field"),
    Option("aureole.sb", float, D.aureole_sb, "mag/arcsec2", "aureole (r^-2 halo) surface "
           "brightness 1' from a 0-mag star"),
    Option("aureole.radius", int, D.aureole_radius, "pix", "aureole radius, also the margin "
           "around the frame where objects still shine in (0 = no aureole)", ge=0),
    Option("psf.model", str, P.model, "", "optical (pupil, aberrations, seeing, tracking) or "
           "gaussian (psf.gauss_a, _b, _angle; paper sect. 4)",
           choices=("optical", "gaussian")),
    Option("psf.seeing", float, P.seeing, "arcsec", "atmospheric FWHM (long-exposure "
           "Kolmogorov OTF; 0 = none)", ge=0.0),
    Option("psf.wavelength", float, P.wavelength, "micron", "monochromatic wavelength",
           ge=1e-3),
    Option("psf.m1", float, U.m1, "m", "primary mirror diameter", ge=1e-3),
    Option("psf.m2", float, U.m2, "m", "central obstruction diameter (0 = none)", ge=0.0),
    Option("psf.arms", int, U.arms, "", "number of spider arms", ge=0),
    Option("psf.arm_width", float, U.arm_width * 1000, "mm", "spider arm thickness",
           ge=0.0),
    Option("psf.arm_angle", float, U.arm_angle, "deg", "position angle of the first arm "
           "(CCW from +x)"),
    *(Option(f"psf.{t}", tuple, (0.0,), "arcsec", f"d80 of the {_TERM_HELP[t]}"
             + (": c0, or c0,cx,cy for d80 = c0 + cx u + cy v with u = (x-1)/(nx-1) - 1/2 "
                "and v = (y-1)/(ny-1) - 1/2 across the field" if t == TERMS[0] else
                ", as --psf-defocus"))
      for t in TERMS),
    Option("psf.drift", float, P.drift, "arcsec", "tracking drift: full length of a "
           "uniform drift", ge=0.0),
    Option("psf.drift_angle", float, P.drift_angle, "deg", "drift direction (CCW from +x)"),
    Option("psf.jitter", float, P.jitter, "arcsec", "tracking jitter rms (Gaussian)",
           ge=0.0),
    Option("psf.jitter_axis", str, P.jitter_axis, "", "jitter in both directions "
           "(isotropic, as SkyMaker) or only across the drift (orthogonal)",
           choices=("isotropic", "orthogonal")),
    Option("psf.grid", int, P.grid, "", "PSFs per axis on the field grid when aberrations "
           "vary (bilinear interpolation between them)", ge=2),
    Option("psf.optics_size", int, P.optics_size, "pix", "field of the optical PSF "
           "computation (sets the pupil sampling lambda / (size * pixscale))", ge=16),
    Option("psf.gauss_a", float, P.gauss_a, "pix", "Gaussian PSF a* in "
           "exp(-x'^2/a^2 - y'^2/b^2) (paper: 2.012 for 0.7\" at 0.2\"/pix)", ge=1e-3),
    Option("psf.gauss_b", float, P.gauss_b, "pix", "Gaussian PSF b*", ge=1e-3),
    Option("psf.gauss_angle", float, P.gauss_angle, "deg", "Gaussian PSF angle of a* "
           "(CCW from +x)"),
    Option("psf.pixel", bool, P.pixel, "", "convolve with the square pixel footprint"),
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
    "GAIN, SATURATE, MAGZP, PIXSCALE, SEEING and the PSF parameters in the header. "
    "Positions in the catalogue are 1-based FITS pixels; objects centred outside the "
    "frame (within the aureole margin) are drawn too."
)


def read_catalog(path, rng):
    """A FITS table (ksb-stuff catalogue) or a SkyMaker ASCII list."""
    with open(path, "rb") as fh:
        head = fh.read(9)
    if head.startswith(b"SIMPLE"):
        table, _ = read_table(path, required=("x", "y", "mag"))
        return table
    return read_skymaker_list(path, rng=rng)


def run(r):
    c = r.config
    cat_path = r.inputs["CATALOG"]
    cfg = config_from_options(c)
    rng = np.random.default_rng(np.random.SeedSequence([c["seed"], 2]))
    table = read_catalog(cat_path, rng)
    with Progress(len(table), "ksb-skymaker", quiet=r.quiet) as bar:
        def progress(done, total):
            bar.total = total
            bar.update(done)
        sim = simulate(table, cfg, seed=c["seed"], source=cat_path, progress=progress)
    pixconv = ("PIXCONV", "FITS", "x, y are 1-based; centre of first pixel = (1, 1)")
    # all outputs appear together, or none (each is renamed into place at the end)
    with contextlib.ExitStack() as stack:
        tmp_image = stack.enter_context(atomic_output(r.output))
        tmp_truth = stack.enter_context(atomic_output(c["truth"])) if c["truth"] else None
        tmp_psf = stack.enter_context(atomic_output(c["psf_out"])) if c["psf_out"] else None
        write_image(tmp_image, sim.image, header=r.cards() + header_cards(cfg, sim)
                    + [pixconv])
        if tmp_truth:
            write_table(tmp_truth, sim.truth, header=r.cards() + [
                ("MAGZP", cfg.magzp, "magnitude zero-point"), pixconv], table_name="truth")
        if tmp_psf:
            write_image(tmp_psf, sim.psf_image, header=r.cards() + header_cards(cfg, sim)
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
