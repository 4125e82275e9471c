"""ksb-skymaker's kernel: a catalogue in, a simulated image out (SkyMaker, Bertin).

Erben et al. (2001), sect. 6 and appendix.  :func:`simulate` takes the
objects of a catalogue (a ksb-stuff ``catalogue`` table or a SkyMaker list
table) and a :class:`SkyConfig`, and returns the image, the truth table of
every rendered object and the PSF image:

1. the PSF model (:mod:`ksb.sim.psf`): optics, seeing, tracking, pixel, or
   the Gaussian PSF of the semi-analytic experiments (sect. 4);
2. the internal star field (:mod:`ksb.sim.stars`), spread over the image
   and a margin of ``aureole_radius`` pixels;
3. galaxies and stars drawn in Fourier space (:mod:`ksb.sim.render`) onto a
   noise-free image with that margin;
4. the aureole (:mod:`ksb.sim.aureole`), convolving the whole margined
   image, then the margin is cut;
5. sky, Poisson photon and Gaussian read-out noise (:mod:`ksb.sim.noise`),
   and the saturation clip.

Random numbers come from ``numpy.random.SeedSequence(seed)``, one child
stream for the stars and one for the noise: the same seed gives the same
image, and changing the noise does not move the stars.
"""

from dataclasses import dataclass

import numpy as np

from .. import memory, schema
from .. import wcs as skywcs
from ..config import Config, nested, param
from ..errors import ConfigError, InputError
from .aureole import FFTCanvas, apply_aureole, aureole_kernel
from .noise import NOISE_MODELS, noise_sigma, noisy_image, sky_level
from .optics import TERMS
from .psf import PSFConfig, PSFModel
from .render import BULGE_DISK, GAUSSIAN, POINT, Renderer, Sources
from .stars import star_field

#: SkyMaker list code of a star
STAR_CODE = 100
#: the most photo-electrons an object (or the sky in a pixel) may hold: numpy's
#: Poisson draws stop near 1e19, and float32 pixels in ADU stay exact far below
MAX_ELECTRONS = 1e17
#: the largest object size drawn (pixels): the largest stamp of the renderer
MAX_SIZE_PIX = 1215
#: aberration term -> header keyword stem (D80<stem>, DX<stem>, DY<stem>)
HEADER_CODE = {"defocus": "DEF", "spherical": "SPH", "coma_x": "COMX", "coma_y": "COMY",
               "ast_0": "AST0", "ast_45": "AST45", "tri_0": "TRI0", "tri_30": "TRI30",
               "quad_0": "QUA0", "quad_22": "QUA22"}


@dataclass(frozen=True)
class SkyConfig(Config):
    """Everything :func:`simulate` needs: the ksb-skymaker options.

    Defaults are the paper's image (sect. 6.1 and appendix): 2048^2 pixels
    of 0.206", zero-point 32.6, 36 e-/ADU, sky 19.9 mag/arcsec^2, 0.7"
    seeing on a 3.5 m telescope with a 1 m obstruction and four spider arms
    at 30 degrees.  Each option is declared once, here and in the nested
    :class:`~ksb.sim.psf.PSFConfig` (options ``psf.*``).
    """

    nx: int = param(2048, "pix", "image width (NAXIS1)", ge=1, le=10**6)
    ny: int = param(2048, "pix", "image height (NAXIS2)", ge=1, le=10**6)
    pixscale: float = param(0.206, "arcsec", "pixel scale (arcsec/pixel)", ge=1e-6, le=3600.0)
    magzp: float = param(32.6, "mag", "magnitude of 1 ADU in the image (the paper: 32.6 for "
                         "12 x 600 s at CFHT)", ge=-100.0, le=100.0)
    gain: float = param(36.0, "e-/ADU", "equivalent conversion factor (the paper: 36)",
                        ge=1e-6, le=1e6)
    ron: float = param(17.3, "e-", "read-out noise of the image in equivalent electrons "
                       "(12 reads of 5 e-: 17.3)", ge=0.0, le=1e6)
    saturate: float = param(65535.0, "ADU", "saturation level; pixels above are clipped "
                            "(0 = none)", ge=0.0, le=1e30)
    exptime: float = param(7200.0, "s", "exposure time (header EXPTIME only)", ge=0.0, le=1e9)
    sky_mag: float = param(19.9, "mag/arcsec2", "sky surface brightness (the paper: 19.9 "
                           "in I)", ge=-10.0, le=50.0)
    add_sky: bool = param(True, "", "leave the sky level in the image (--no-add-sky: "
                          "sky-subtracted image, same noise)")
    noise: str = param("poisson", "", "noise model: poisson (photon noise on sky + objects "
                       "and Gaussian read-out noise), gaussian (constant sigma), none",
                       choices=NOISE_MODELS)
    noise_sigma: float = param(None, "ADU", "sigma of the gaussian noise model; default: "
                               "the sky noise sqrt(sky gain + ron^2) / gain", ge=0.0, le=1e30)
    galaxy_model: str = param("bulge_disk", "", "bulge_disk (de Vaucouleurs or Sersic bulge "
                              "+ exponential disk) or gaussian (one exp(-x'^2/a^2 - y'^2/b^2) "
                              "with the scale, axis ratio and angle of the dominant "
                              "component; paper sect. 4)", choices=("bulge_disk", "gaussian"))
    trunc: float = param(0.05, "sigma", "cut galaxy wings at the isophote of this fraction "
                         "of the sky noise sigma (keeping between trunc_keep and 99.9 % of "
                         "each component's light); fluxes are renormalised to the "
                         "catalogue's", ge=0.0, le=100.0)
    trunc_keep: float = param(0.995, "", "least fraction of each bulge or disk's light kept "
                              "inside its truncation isophote", ge=0.5, le=0.999)
    star_density: float = param(42000.0, "deg-2", "internal stars per square degree brighter "
                                "than stars.faint (the paper: 42000 to I = 25; 0 = none)",
                                ge=0.0, le=1e8, name="stars.density")
    star_slope: float = param(0.3, "dex/mag", "slope of the star counts d log N / dm",
                              ge=1e-3, le=5.0, name="stars.slope")
    star_bright: float = param(15.0, "mag", "bright limit of the star field",
                               ge=-10.0, le=50.0, name="stars.bright")
    star_faint: float = param(25.0, "mag", "faint limit of the star field",
                              ge=-10.0, le=50.0, name="stars.faint")
    aureole_sb: float = param(16.0, "mag/arcsec2", "aureole (r^-2 halo) surface brightness "
                              "1' from a 0-mag star", ge=-10.0, le=50.0, name="aureole.sb")
    aureole_radius: int = param(200, "pix", "aureole radius, also the margin around the frame "
                                "where objects still shine in (0 = no aureole)",
                                ge=0, le=10000, name="aureole.radius")
    wcs_ra: float = param(150.0, "deg", "right ascension (ICRS) of the image centre: CRVAL1 of "
                          "the TAN WCS written into the header", ge=0.0, lt=360.0,
                          name="wcs.ra")
    wcs_dec: float = param(2.0, "deg", "declination (ICRS) of the image centre: CRVAL2",
                           ge=-90.0, le=90.0, name="wcs.dec")
    wcs_rotation: float = param(0.0, "deg", "angle from +y to north, counter-clockwise "
                                "(CROTA2; 0 = north up, east left); the CD matrix is "
                                "PIXSCALE times this rotation, with east to the left of north",
                                ge=-360.0, le=360.0, name="wcs.rotation")
    psf: PSFConfig = nested(PSFConfig)

    def check(self):
        if self.star_density > 0 and self.star_faint <= self.star_bright:
            raise ConfigError(f"must be fainter than stars.bright ({self.star_bright:g}) "
                              "when stars.density > 0", "stars.faint")
        if self.sky * self.gain > MAX_ELECTRONS:
            raise ConfigError(f"{self.sky_mag:g} mag/arcsec2 is {self.sky:.2g} ADU per pixel "
                              f"({self.sky * self.gain:.2g} e-) with magzp {self.magzp:g} and "
                              f"gain {self.gain:g}: above the {MAX_ELECTRONS:.0e} e- whose "
                              "photon noise can be drawn", "sky_mag")
        star = 10.0 ** (0.4 * (self.magzp - self.star_bright)) * self.gain
        if self.star_density > 0 and star > MAX_ELECTRONS:
            raise ConfigError(f"a star of {self.star_bright:g} mag is {star:.2g} e- with "
                              f"magzp {self.magzp:g} and gain {self.gain:g}: above the "
                              f"{MAX_ELECTRONS:.0e} e- whose photon noise can be drawn",
                              "stars.bright")

    @property
    def sky(self):
        """Sky level (ADU per pixel)."""
        return sky_level(self.sky_mag, self.magzp, self.pixscale)

    @property
    def sigma(self):
        """Noise sigma per pixel (ADU) of the sky-limited image."""
        if self.noise == "gaussian" and self.noise_sigma is not None:
            return float(self.noise_sigma)
        return noise_sigma(self.sky, self.gain, self.ron)

    @property
    def margin(self):
        return max(int(self.aureole_radius), 0)


# -- the catalogue -----------------------------------------------------------------

GALAXY_COLUMNS = ("bt", "bulge_re", "bulge_q", "bulge_pa", "disk_h", "disk_q", "disk_pa")


def sources_from_table(table, cfg, source="catalogue"):
    """Convert a catalogue table to :class:`~ksb.sim.render.Sources`.

    Parameters
    ----------
    table : structured ndarray
        Columns ``x``, ``y`` (1-based FITS pixels), ``mag``; for galaxies
        ``bt``, ``bulge_re`` (arcsec, semi-major), ``bulge_q``, ``bulge_pa``
        (deg), ``disk_h`` (arcsec, semi-major), ``disk_q``, ``disk_pa``;
        optional ``id``, ``bulge_n`` (default 4) and ``code`` (100 = star,
        as in SkyMaker lists).
    cfg : SkyConfig
    source : str
        File name for error messages.

    Returns
    -------
    sources : Sources
        Positions in the coordinates of the margined drawing array.
    ids : ndarray (int64)
    is_star : ndarray (bool)
    mag : ndarray

    Raises
    ------
    InputError
        Missing columns, non-finite positions or magnitudes, a present
        component with a non-positive size or an axis ratio outside (0, 1],
        a Sersic index outside [0.5, 10].
    """
    names = table.dtype.names
    missing = [c for c in ("x", "y", "mag") if c not in names]
    if missing:
        raise InputError(f"table has no column {', '.join(repr(m) for m in missing)}", source)
    n = len(table)
    x = np.asarray(table["x"], float)
    y = np.asarray(table["y"], float)
    mag = np.asarray(table["mag"], float)
    if not (np.isfinite(x).all() and np.isfinite(y).all() and np.isfinite(mag).all()):
        raise InputError("x, y and mag must be finite in every row", source)
    far = (np.abs(x) > 1e9) | (np.abs(y) > 1e9)
    if far.any():
        i = int(np.argmax(far))
        raise InputError(f"row {i + 1}: x, y = {x[i]:g}, {y[i]:g} lie more than 1e9 pixels "
                         "from the image", source)
    with np.errstate(over="ignore"):
        electrons = 10.0 ** (0.4 * (cfg.magzp - mag)) * cfg.gain
    bright = ~(electrons <= MAX_ELECTRONS)
    if bright.any():
        i = int(np.argmax(bright))
        limit = cfg.magzp - 2.5 * np.log10(MAX_ELECTRONS / cfg.gain)
        raise InputError(f"row {i + 1}: mag {mag[i]:g} is {electrons[i]:.2g} e- (magzp "
                         f"{cfg.magzp:g}, gain {cfg.gain:g}): brighter than the "
                         f"{MAX_ELECTRONS:.0e} e- whose photon noise can be drawn "
                         f"(mag < {limit:.1f})", source)
    ids = np.asarray(table["id"], np.int64) if "id" in names else np.arange(1, n + 1)
    is_star = np.zeros(n, bool)
    if "code" in names:
        is_star = np.asarray(table["code"]) == STAR_CODE
    gal = ~is_star
    if gal.any():
        missing = [c for c in GALAXY_COLUMNS if c not in names]
        if missing:
            raise InputError("galaxies need column(s) " + ", ".join(repr(m) for m in missing),
                             source)

    def col(name, default):
        v = np.asarray(table[name], float) if name in names else np.full(n, default)
        return np.where(np.isfinite(v), v, default)

    bt = np.where(gal, col("bt", 0.0), 0.0)
    if ((bt < 0) | (bt > 1)).any():
        raise InputError("bt (bulge-to-total) must lie in [0, 1]", source)
    has_b, has_d = gal & (bt > 0), gal & (bt < 1)
    p = cfg.pixscale
    comp = {}
    for part, size, present in (("bulge", "bulge_re", has_b), ("disk", "disk_h", has_d)):
        a = col(size, 1.0) / p
        q = col(f"{part}_q", 1.0)
        pa = np.radians(col(f"{part}_pa", 0.0))
        if (present & ~(a > 0)).any():
            raise InputError(f"{size} must be > 0 where the {part} is present", source)
        big = present & (a > MAX_SIZE_PIX)
        if big.any():
            i = int(np.argmax(big))
            raise InputError(f"row {i + 1}: {size} = {a[i] * p:g} arcsec is {a[i]:.3g} pixels: "
                             f"larger than the largest stamp ({MAX_SIZE_PIX} pixels) "
                             "ksb-skymaker draws", source)
        if (present & ~((q > 0) & (q <= 1))).any():
            raise InputError(f"{part}_q must lie in (0, 1]", source)
        comp[part] = (np.where(present, a, 1.0), np.where(present, q, 1.0), pa)
    bulge_n = col("bulge_n", 4.0)
    if (has_b & ~((bulge_n >= 0.5) & (bulge_n <= 10))).any():
        raise InputError("bulge_n (Sersic index) must lie in [0.5, 10]", source)
    kind = np.where(is_star, POINT, BULGE_DISK).astype(np.int8)
    (ba, bq, bpa), (da, dq, dpa) = comp["bulge"], comp["disk"]
    if cfg.galaxy_model == "gaussian":
        # one Gaussian per galaxy, exp(-x'^2/a^2 - y'^2/b^2), with the scale,
        # axis ratio and angle of the dominant component
        kind = np.where(is_star, POINT, GAUSSIAN).astype(np.int8)
        use_b = bt >= 0.5
        da, dq, dpa = (np.where(use_b, ba, da), np.where(use_b, bq, dq),
                       np.where(use_b, bpa, dpa))
    flux = 10.0 ** (0.4 * (cfg.magzp - mag))
    m = cfg.margin
    src = Sources(x=x - 1 + m, y=y - 1 + m, flux=flux, kind=kind, bt=bt, bulge_n=bulge_n,
                  bulge_a=ba, bulge_q=bq, bulge_pa=bpa, disk_a=da, disk_q=dq, disk_pa=dpa)
    return src, ids, is_star, mag


# -- the simulation ------------------------------------------------------------------

@dataclass
class Simulation:
    """What :func:`simulate` returns.

    Attributes
    ----------
    image : ndarray float32 (ny, nx)
        The image (ADU); with an aureole, a view of the start of the
        simulation's margined buffer (the rest of it is scratch).
    truth : structured ndarray
        ``truth`` table of :mod:`ksb.schema`: every rendered object.
    psf_image : ndarray (49, 49)
        PSF at the field centre, unit sum, pixel (and aureole) included,
        centred on pixel (25, 25) (1-based).
    psf : PSFModel
    sky : float
        Sky level (ADU per pixel).
    sigma : float
        Sky noise sigma (ADU per pixel).
    nstars, ngals : int
    """

    image: np.ndarray
    truth: np.ndarray
    psf_image: np.ndarray
    psf: PSFModel
    sky: float
    sigma: float
    nstars: int
    ngals: int


def simulate(table, cfg, seed=0, source="catalogue", progress=None):
    """Simulate one image (see the module docstring).

    Parameters
    ----------
    table : structured ndarray or None
        The catalogue (see :func:`sources_from_table`); None = stars only.
    cfg : SkyConfig
    seed : int
    source : str
        Catalogue name for error messages.
    progress : callable(int, int), optional
        Called with (objects drawn in the batch, objects to draw).

    Returns
    -------
    Simulation
    """
    seq = np.random.SeedSequence(int(seed))
    rng_stars, rng_noise = (np.random.default_rng(s) for s in seq.spawn(2))
    m = cfg.margin
    H, W = cfg.ny + 2 * m, cfg.nx + 2 * m
    psf = PSFModel(cfg.psf, cfg.pixscale, (cfg.ny, cfg.nx))

    if table is not None and len(table):
        cat, ids, is_star, mags = sources_from_table(table, cfg, source)
    else:
        cat = Sources(x=np.zeros(0), y=np.zeros(0), flux=np.zeros(0), kind=np.zeros(0))
        ids, is_star, mags = np.zeros(0, np.int64), np.zeros(0, bool), np.zeros(0)
    # internal stars over the image and its margin
    sx, sy, smag = star_field(rng_stars, (-0.5, W - 0.5, -0.5, H - 0.5), cfg.pixscale,
                              cfg.star_density, cfg.star_slope, cfg.star_bright,
                              cfg.star_faint)
    stars = Sources(x=sx, y=sy, flux=10.0 ** (0.4 * (cfg.magzp - smag)),
                    kind=np.full(len(sx), POINT))
    first = int(ids.max()) + 1 if len(ids) else 1
    src = Sources.concat([cat, stars])
    del cat, stars
    ids = np.concatenate([ids, first + np.arange(len(sx))])
    is_star = np.concatenate([is_star, np.ones(len(sx), bool)])
    mags = np.concatenate([mags, smag])

    sigma = cfg.sigma
    renderer = Renderer(psf, cfg.trunc * sigma, keep=cfg.trunc_keep)
    # the plan first: it builds the PSF and profile tables, whose scratch
    # memory is free again before the image exists (so are the truth table's
    # and the PSF image's)
    plan = renderer.plan(src)
    kernel = aureole_kernel(m, cfg.aureole_sb) if m > 0 else None
    # rendered = its stamp touches the image
    h = plan["size"] // 2
    ix, iy = np.rint(src.x).astype(int), np.rint(src.y).astype(int)
    drawn = ((ix + h >= m) & (ix - h < m + cfg.nx) & (iy + h >= m) & (iy - h < m + cfg.ny))
    truth = schema.empty("truth", int(drawn.sum()))
    truth["id"] = ids[drawn]
    truth["x"] = src.x[drawn] - m + 1
    truth["y"] = src.y[drawn] - m + 1
    truth["mag"] = mags[drawn]
    truth["flux"] = src.flux[drawn]
    truth["is_star"] = is_star[drawn]
    del h, ix, iy, ids, mags
    psf_img = psf_image(psf, kernel)
    memory.release()

    # the margined float64 image, in a buffer that also holds its own FFT
    # (the aureole convolution in place: Erben et al. 2001, appendix)
    canvas = FFTCanvas(H, W) if kernel is not None else None
    buf = canvas.image if canvas is not None else np.zeros((H, W))
    total = len(src)
    tick = None if progress is None else (lambda k: progress(k, total))
    renderer.render(src, buf, origin=(-m, -m), plan=plan, progress=tick)
    del src, plan
    memory.release()
    if canvas is not None:
        canvas.convolve(kernel, rows=(m, m + cfg.ny))
    img = buf[m:m + cfg.ny, m:m + cfg.nx]

    # sky, noise, clip, float32, in blocks of rows; the float32 image is
    # written over the rows of the margined buffer already used
    out = canvas.scratch((cfg.ny, cfg.nx), np.float32) if canvas is not None else None
    image = noisy_image(img, cfg.sky, cfg.gain, cfg.ron, rng_noise, cfg.noise,
                        sigma=cfg.noise_sigma, add_sky=cfg.add_sky, saturate=cfg.saturate,
                        out=out)
    del img, buf, canvas, out
    return Simulation(image=image, truth=truth, psf_image=psf_img, psf=psf, sky=cfg.sky,
                      sigma=sigma, nstars=int((is_star & drawn).sum()),
                      ngals=int((~is_star & drawn).sum()))


def psf_image(psf, kernel=None, n=49):
    """The PSF at the field centre on n x n pixels, unit sum, pixel included.

    Drawn on a larger stamp (so that no wing wraps around), convolved with
    the aureole kernel when there is one, cut and normalised.
    """
    r = 0 if kernel is None else kernel.shape[0] // 2
    big = max(255, n + 2 * r) | 1
    img = psf.image(big)
    if kernel is not None:
        img = apply_aureole(img, kernel)
        # apply_aureole centres the kernel on (0, 0): the PSF stays at big // 2
    c = big // 2
    cut = img[c - n // 2:c + n // 2 + 1, c - n // 2:c + n // 2 + 1]
    return cut / cut.sum()


def psf_fwhm(img, pixscale, up=8):
    """FWHM (arcsec) of a pixelised PSF image: the diameter of the circle with
    the area of its half-maximum isophote, on an ``up``-times Fourier-upsampled
    copy (so the pixel grid does not quantise it)."""
    n = img.shape[0]
    spec = np.fft.fftshift(np.fft.fft2(img))
    m = n * up
    pad = np.zeros((m, m), complex)
    o = m // 2 - n // 2  # zero frequency at m // 2, as fftshift puts it
    pad[o:o + n, o:o + n] = spec
    fine = np.fft.ifft2(np.fft.ifftshift(pad)).real
    area = (fine > 0.5 * fine.max()).sum() / up ** 2
    return float(2 * np.sqrt(area / np.pi) * pixscale)


def wcs_cards(cfg):
    """The image's TAN WCS (:func:`ksb.wcs.tan_cards`): ``wcs.*`` at the centre."""
    return skywcs.tan_cards(cfg.nx, cfg.ny, cfg.pixscale, cfg.wcs_ra, cfg.wcs_dec,
                            cfg.wcs_rotation)


def header_cards(cfg, sim):
    """FITS header cards of the image: detector, sky and PSF parameters."""
    p = cfg.psf
    cards = [
        ("GAIN", cfg.gain, "equivalent conversion factor [e-/ADU]"),
        ("SATURATE", cfg.saturate, "saturation level [ADU]"),
        ("MAGZP", cfg.magzp, "magnitude zero-point (mag of 1 ADU)"),
        ("PIXSCALE", cfg.pixscale, "pixel scale [arcsec/pixel]"),
        ("SEEING", p.seeing if p.model == "optical" else
         2 * np.sqrt(np.log(2)) * np.sqrt(p.gauss_a * p.gauss_b) * cfg.pixscale,
         "atmospheric FWHM [arcsec]"),
        ("EXPTIME", cfg.exptime, "exposure time [s]"),
        ("RDNOISE", cfg.ron, "read-out noise [e-]"),
        ("SKYMAG", cfg.sky_mag, "sky surface brightness [mag/arcsec2]"),
        ("SKYLEVEL", sim.sky, "sky level [ADU/pixel]"),
        ("SKYSUB", not cfg.add_sky, "sky subtracted from the image"),
        ("SIGSKY", sim.sigma, "sky noise sigma [ADU/pixel]"),
        ("NOISE", cfg.noise, "noise model"),
        ("NSTARS", sim.nstars, "stars rendered (touching the image)"),
        ("NGALS", sim.ngals, "galaxies rendered (touching the image)"),
        ("GALMODEL", cfg.galaxy_model, "galaxy profiles"),
        ("PSFMODEL", p.model, "PSF model"),
        ("PSFFWHM", round(psf_fwhm(sim.psf_image, cfg.pixscale), 4),
         "FWHM of the pixelised PSF at the centre [arcsec]"),
        ("AURSB", cfg.aureole_sb if cfg.margin else 0.0,
         "aureole SB at 1' from a 0-mag star [mag/arcsec2]"),
        ("AURRAD", cfg.margin, "aureole radius [pixel] (0 = none)"),
    ]
    if p.model == "gaussian":
        cards += [("PSFGAUSA", p.gauss_a, "Gaussian PSF a* [pixel]"),
                  ("PSFGAUSB", p.gauss_b, "Gaussian PSF b* [pixel]"),
                  ("PSFGAUST", p.gauss_angle, "Gaussian PSF angle [deg]")]
    else:
        cards += [("LAMBDA", p.wavelength, "wavelength [micron]"),
                  ("M1DIAM", p.pupil.m1, "primary mirror diameter [m]"),
                  ("M2DIAM", p.pupil.m2, "central obstruction diameter [m]"),
                  ("NARMS", p.pupil.arms, "spider arms"),
                  ("ARMWIDTH", p.pupil.arm_width, "spider arm width [mm]"),
                  ("ARMANGLE", p.pupil.arm_angle, "first arm angle [deg, CCW from +x]"),
                  ("DRIFT", p.drift, "tracking drift, full length [arcsec]"),
                  ("DRIFTANG", p.drift_angle, "drift direction [deg, CCW from +x]"),
                  ("JITTER", p.jitter, "tracking jitter rms [arcsec]"),
                  ("JITTAXIS", p.jitter_axis, "jitter axis")]
        for t in TERMS:
            c = tuple(p.aberrations.get(t, (0.0,))) + (0.0, 0.0)
            code = HEADER_CODE[t]
            cards.append((f"D80{code}", c[0], f"{t} d80 at the field centre [arcsec]"))
            if c[1] or c[2]:
                cards.append((f"DX{code}", c[1], f"{t} d80 change across x [arcsec]"))
                cards.append((f"DY{code}", c[2], f"{t} d80 change across y [arcsec]"))
    return cards
