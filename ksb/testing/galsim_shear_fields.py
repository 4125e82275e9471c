"""GalSim-rendered test fields: stars on a locus, galaxies in ring pairs.

The fields stand in for real data in the ksb-psffit / ksb-shear tests and
in :mod:`ksb.bench.shear`: sky *not* subtracted, Gaussian pixel noise, an
anisotropic (optionally spatially varying) ground-based PSF, stars over a
range of magnitudes (optionally saturated), and galaxies in 90-degree ring
pairs (the same intrinsic galaxy twice, the second rotated by 90 degrees,
both sheared by the same g) so that intrinsic shape noise cancels in the
mean.

Positions are on a jittered grid (one object per cell) so that objects are
isolated; ``truth`` holds the exact centres in 1-based FITS pixels.

``peaks_from_truth`` is the alternative position/scale source (the
end-to-end tests use ksb-findpeaks): truth positions and rg = 1.566 sigma from
GalSim's adaptive moments on the noisy image (the paper's relation between
rg and the scale of a circular Gaussian, Erben et al. 2001, sect. 4).
"""

from dataclasses import dataclass

import galsim
import numpy as np

from ..errors import ConfigError

RG_PER_SIGMA = 1.107 * np.sqrt(2.0)  # rg = 1.107 a, a = sqrt(2) sigma


def kolmogorov(fwhm=0.7, g1=0.0, g2=0.0, optics=None):
    """A ground-based PSF: Kolmogorov seeing, optionally sheared (anisotropy)
    and convolved with an OpticalPSF given as a dict of its keywords."""
    psf = galsim.Kolmogorov(fwhm=fwhm)
    if g1 or g2:
        psf = psf.shear(g1=g1, g2=g2)
    if optics:
        psf = galsim.Convolve(psf, galsim.OpticalPSF(**optics))
    return psf


@dataclass
class FieldSpec:
    """What to render (sizes in pixels unless stated)."""

    n: int = 640                      # image side
    pixscale: float = 0.2             # arcsec / pixel
    g1: float = 0.0                   # applied reduced shear
    g2: float = 0.0
    npairs: int = 80                  # ring pairs (2 galaxies each)
    nstars: int = 40
    psf: object = None                # galsim object, or callable(x, y) -> galsim object
    sky: float = 300.0                # ADU, not subtracted
    noise: float = 4.0                # ADU per pixel, Gaussian
    magzp: float = 30.0
    star_mag: tuple = (17.5, 21.5)
    gal_mag: tuple = (20.5, 23.0)
    gal_hlr: tuple = (0.35, 0.25)     # arcsec: lognormal median, sigma of ln
    gal_e_sigma: float = 0.25         # intrinsic |e| ~ Rayleigh-like, per component
    bulge_fraction: float = 0.0       # fraction of galaxies that are de Vaucouleurs
    saturate: float = None            # clip pixels at this (ADU)
    header_saturate: bool = True      # write SATURATE in the header
    cell: int = 26                    # grid cell size (one object per cell)
    jitter: float = None              # grid: offsets from the cell centres within +-jitter
                                      # (default cell / 2 - 6)
    nsat_stars: int = 0               # extra bright stars (star_mag[0] - 3 .. - 1.5)
    seed: int = 1
    layout: str = "grid"              # "grid": one object per cell; "random": uniform
                                      # positions, objects overlap (blends); "groups":
                                      # the galaxies in groups of group_size within
                                      # group_radius of a group centre on the grid
                                      # (blends sheared about their group centre)
    group_size: int = 3
    group_radius: float = 7.0         # pixels
    shear_positions: bool = False     # positions sheared about the image centre too
                                      # (the lensed sky: blends change with the shear)
    shear_stars: bool = False         # with shear_positions about the image centre, the
                                      # stars' positions too (the whole scene keeps its
                                      # layout: a galaxy's neighbours are the same
                                      # objects in the +g and -g fields)


def _psf_at(spec, x, y):
    psf = spec.psf if spec.psf is not None else kolmogorov()
    return psf(x, y) if callable(psf) and not isinstance(psf, galsim.GSObject) else psf


def render(spec):
    """Render one field.

    Returns
    -------
    image : ndarray (n, n) float32, image[iy, ix] at FITS (ix + 1, iy + 1)
    header : dict of FITS keywords (GAIN, MAGZP, PIXSCALE, SATURATE, G1, G2)
    truth : structured array id, x, y, mag, flux, is_star, pair, hlr
    """
    rng = np.random.default_rng(spec.seed)
    grng = galsim.BaseDeviate(spec.seed + 1000)
    n, ps = spec.n, spec.pixscale
    nstar_all = spec.nstars + spec.nsat_stars
    need = 2 * spec.npairs + nstar_all
    centres = None
    if spec.layout == "random":
        xy = rng.uniform(0.5 + 8.0, n + 0.5 - 8.0, size=(need, 2))
    elif spec.layout == "groups":
        ngal = 2 * spec.npairs
        ngroup = -(-ngal // spec.group_size)
        ncell = n // spec.cell
        cells = [(i, j) for i in range(1, ncell - 1) for j in range(1, ncell - 1)]
        if ngroup + nstar_all > len(cells):
            raise ConfigError(f"{ngroup} groups and {nstar_all} stars do not fit in "
                              f"{len(cells)} cells: raise n or lower cell")
        order = rng.permutation(len(cells))[:ngroup + nstar_all]
        base = np.array([cells[k] for k in order], dtype=float) * spec.cell + spec.cell / 2 + 0.5
        jit = max(spec.cell / 2 - spec.group_radius - 6, 0.0)
        base += rng.uniform(-jit, jit, size=base.shape)
        centres = np.repeat(base[:ngroup], spec.group_size, axis=0)[:ngal]
        ang = rng.uniform(0, 2 * np.pi, ngal)
        rad = spec.group_radius * np.sqrt(rng.uniform(0.15, 1.0, ngal))
        gxy = centres + np.column_stack([rad * np.cos(ang), rad * np.sin(ang)])
        xy = np.concatenate([gxy, base[ngroup:]])
    else:
        ncell = n // spec.cell
        margin = 1 if ncell > 4 else 0
        cells = [(i, j) for i in range(margin, ncell - margin)
                 for j in range(margin, ncell - margin)]
        if need > len(cells):
            raise ConfigError(f"{need} objects do not fit in {len(cells)} cells: raise n or "
                              "lower cell")
        order = rng.permutation(len(cells))[:need]
        jit = spec.cell / 2 - 6 if spec.jitter is None else spec.jitter
        xy = np.array([cells[k] for k in order], dtype=float) * spec.cell + spec.cell / 2 + 0.5
        xy += rng.uniform(-jit, jit, size=xy.shape)
    if spec.shear_positions and (spec.g1 or spec.g2):
        # the lensed sky: a constant shear maps positions about the centre
        # (1-based centre (n + 1) / 2) by GalSim's shear matrix; groups about
        # their own centre (each galaxy then keeps its pixels and its noise
        # between fields of opposite shear, and its blend is sheared)
        gg = spec.g1**2 + spec.g2**2
        smat = np.array([[1 + spec.g1, spec.g2], [spec.g2, 1 - spec.g1]]) / np.sqrt(1 - gg)
        c0 = 0.5 * (n + 1) if centres is None else centres
        xy[:2 * spec.npairs] = c0 + (xy[:2 * spec.npairs] - c0) @ smat.T
        if spec.shear_stars and centres is None:
            xy[2 * spec.npairs:] = c0 + (xy[2 * spec.npairs:] - c0) @ smat.T

    full = galsim.ImageF(n, n, scale=ps)
    # no object's stamp may end in a step above a tenth of the noise (see _draw)
    edge_max = 0.1 * spec.noise if spec.noise > 0 else None
    rows = []
    shear = galsim.Shear(g1=spec.g1, g2=spec.g2)
    k = 0
    for p in range(spec.npairs):
        mag = rng.uniform(*spec.gal_mag)
        flux = 10 ** (-0.4 * (mag - spec.magzp))
        hlr = spec.gal_hlr[0] * np.exp(spec.gal_hlr[1] * rng.standard_normal())
        e = rng.normal(0.0, spec.gal_e_sigma, 2)
        while np.hypot(*e) > 0.8:
            e = rng.normal(0.0, spec.gal_e_sigma, 2)
        bulge = rng.uniform() < spec.bulge_fraction
        for rot in (0.0, 90.0):
            x, y = xy[k]
            if bulge:
                gal = galsim.DeVaucouleurs(half_light_radius=hlr, flux=flux)
            else:
                gal = galsim.Exponential(half_light_radius=hlr, flux=flux)
            gal = gal.shear(e1=e[0], e2=e[1]).rotate(rot * galsim.degrees).shear(shear)
            obj = galsim.Convolve(gal, _psf_at(spec, x, y))
            _draw(full, obj, x, y, edge_max)
            rows.append((k + 1, x, y, mag, flux, False, p, hlr))
            k += 1
    for s in range(nstar_all):
        x, y = xy[k]
        if s < spec.nstars:
            mag = rng.uniform(*spec.star_mag)
        else:
            mag = rng.uniform(spec.star_mag[0] - 3.0, spec.star_mag[0] - 1.5)
        flux = 10 ** (-0.4 * (mag - spec.magzp))
        obj = _psf_at(spec, x, y).withFlux(flux)
        _draw(full, obj, x, y, edge_max)
        rows.append((k + 1, x, y, mag, flux, True, -1, 0.0))
        k += 1

    image = full.array.astype(np.float64) + spec.sky
    noise = galsim.ImageD(n, n)
    noise.addNoise(galsim.GaussianNoise(grng, sigma=spec.noise))
    image += noise.array
    if spec.saturate is not None:
        image = np.minimum(image, spec.saturate)
    header = {"GAIN": 1.0, "MAGZP": spec.magzp, "PIXSCALE": ps, "G1": spec.g1, "G2": spec.g2}
    if spec.saturate is not None and spec.header_saturate:
        header["SATURATE"] = spec.saturate
    truth = np.array(rows, dtype=[("id", "i8"), ("x", "f8"), ("y", "f8"), ("mag", "f8"),
                                  ("flux", "f8"), ("is_star", "?"), ("pair", "i4"),
                                  ("hlr", "f8")])
    return image.astype(np.float32), header, truth


def _draw(full, obj, x, y, edge_max=None):
    """Add ``obj`` centred at (x, y) to ``full``.

    GalSim's own stamp size holds all but ~0.5 % of the light and ends in a
    step: 3e-6 of the flux for a Kolmogorov star at its edge (21 pixels for
    0.7" seeing at 0.2"/pix), which on a field of little noise is a square
    ring that ksb-findpeaks detects as objects and that no real image has.
    With ``edge_max`` the stamp is widened until its border is below it
    (the wings fall at least as r^-3).
    """
    stamp = obj.drawImage(scale=full.scale, center=galsim.PositionD(x, y))
    if edge_max is not None:
        for _ in range(4):
            a = stamp.array
            edge = max(np.abs(a[0]).max(), np.abs(a[-1]).max(), np.abs(a[:, 0]).max(),
                       np.abs(a[:, -1]).max())
            if not edge > edge_max or a.shape[0] >= 2 * max(full.array.shape):
                break
            side = int(np.ceil(a.shape[0] * min((edge / edge_max) ** (1 / 3), 4.0)))
            side = min(side + side % 2, 2 * max(full.array.shape))
            stamp = obj.drawImage(scale=full.scale, center=galsim.PositionD(x, y), nx=side,
                                  ny=side)
    b = stamp.bounds & full.bounds
    if b.isDefined():
        full[b] += stamp[b]


def write_field(path, image, header):
    """Write the image with its header (fitsio, float32)."""
    import fitsio
    with fitsio.FITS(path, "rw", clobber=True) as f:
        f.write(image.astype(np.float32))
        for k, v in header.items():
            f[0].write_key(k, v)


def peaks_from_truth(image, truth, sky, half=16):
    """PEAKS for ksb-measure: GalSim's adaptive moments started at the truth.

    Positions are the adaptive-moments centroid (FindAdaptiveMom on the
    noisy, sky-subtracted stamp), so that, like a detector's position,
    they carry the same pixel noise as the weighted centroid of
    ksb-measure and the paper's dpos cut keeps its meaning; rg = 1.566
    sigma with sigma the Gaussian-equivalent size of the adaptive moments.
    Objects where HSM fails are dropped (as a detector would miss them).
    This is the function to swap for ksb-findpeaks.
    """
    img = np.asarray(image, dtype=float) - sky
    ny, nx = img.shape
    out = []
    for t in truth:
        ix, iy = round(t["x"]) - 1, round(t["y"]) - 1
        x0, x1 = max(ix - half, 0), min(ix + half + 1, nx)
        y0, y1 = max(iy - half, 0), min(iy + half + 1, ny)
        stamp = galsim.Image(np.ascontiguousarray(img[y0:y1, x0:x1]), xmin=x0 + 1, ymin=y0 + 1)
        res = galsim.hsm.FindAdaptiveMom(stamp, guess_centroid=galsim.PositionD(t["x"], t["y"]),
                                         strict=False)
        if res.moments_status != 0 or not res.moments_sigma > 0:
            continue
        c = res.moments_centroid
        out.append((t["id"], c.x, c.y, RG_PER_SIGMA * res.moments_sigma))
    return np.array(out, dtype=[("id", "i8"), ("x", "f8"), ("y", "f8"), ("rg", "f8")])
