"""Diagnostic plots of ksb-psffit (matplotlib, an optional extra: ``pip install 'ksb[plot]'``).

* ``PREFIX_rhmag.png``: the r_h - magnitude diagram (Erben et al. 2001,
  fig. 1) with the stellar locus box, the stars used, the stars rejected
  by the q* clipping and the saturated ones;
* ``PREFIX_whiskers.png``: star ellipticities across the field before and
  after the anisotropy correction chi - P*sm q*(x, y);
* ``PREFIX_psfpix.png``: the pixel PSF model at the field centre, the mean
  model - star residual of the fitted stars, and the model - star
  ellipticity and size residuals of the reserved stars across the field.
"""

import numpy as np

from . import flags as F
from .errors import ConfigError
from .fits import atomic_output


def pyplot():
    """matplotlib.pyplot on the Agg backend, or a one-line error naming the extra."""
    try:
        import matplotlib
    except ImportError:
        raise ConfigError("needs matplotlib: pip install 'ksb[plot]'", "--plot") from None
    matplotlib.use("Agg", force=True)
    import matplotlib.pyplot as plt
    return plt


def save_figure(fig, path):
    """Write ``fig`` as a PNG, atomically (temporary file + rename)."""
    with atomic_output(path) as tmp:
        fig.savefig(tmp, format="png", dpi=110)


def _whiskers(ax, x, y, e1, e2, scale, **kw):
    mod = np.hypot(e1, e2)
    ang = 0.5 * np.arctan2(e2, e1)
    dx = 0.5 * scale * mod * np.cos(ang)
    dy = 0.5 * scale * mod * np.sin(ang)
    segs = np.stack([np.column_stack([x - dx, y - dy]), np.column_stack([x + dx, y + dy])], 1)
    from matplotlib.collections import LineCollection
    ax.add_collection(LineCollection(segs, **kw))


def psffit_plots(prefix, shapes, stars, locus, model):
    """Write ``PREFIX_rhmag.png`` and ``PREFIX_whiskers.png``.

    Parameters
    ----------
    prefix : str
    shapes : structured ndarray (SHAPES)
    stars : structured ndarray (STARS)
    locus : ksb.psf.stars.Locus
    model : ksb.psf.model.PSFModel
    """
    plt = pyplot()
    used = stars["used"] == 1
    clipped = (stars["flags"] & F.PSF_CLIPPED) != 0
    sat = (stars["flags"] & F.STAR_SATURATED) != 0

    fig, ax = plt.subplots(figsize=(7, 5))
    ax.scatter(shapes["mag"], shapes["rh"], s=3, c="0.6", label="all objects")
    ax.scatter(stars["mag"][used], stars["rh"][used], s=12, c="C3", label="stars used")
    ax.scatter(stars["mag"][clipped], stars["rh"][clipped], s=16, c="C1", marker="x",
               label="clipped in the q* fit")
    ax.scatter(stars["mag"][sat], stars["rh"][sat], s=16, c="C0", marker="^",
               label="saturated")
    ax.add_patch(plt.Rectangle((locus.mag_bright, locus.rh_min),
                               locus.mag_faint - locus.mag_bright, locus.rh_max - locus.rh_min,
                               fill=False, ec="C3", lw=0.8))
    rh = shapes["rh"][np.isfinite(shapes["rh"])]
    if rh.size:
        ax.set_ylim(0, min(np.nanpercentile(rh, 99) * 1.2, 5 * locus.rh_max))
    ax.set_xlabel("mag")
    ax.set_ylabel("r_h [pix]")
    ax.set_title(f"stellar locus: r_h {locus.rh_min:.2f}-{locus.rh_max:.2f} px, "
                 f"mag {locus.mag_bright:.1f}-{locus.mag_faint:.1f}")
    ax.legend(fontsize=8, loc="upper left")
    save_figure(fig, f"{prefix}_rhmag.png")
    plt.close(fig)

    ny, nx = model.image_shape
    scale = 0.08 * max(nx, ny) / 0.1  # an ellipticity of 0.1 is 8 % of the field
    fig, axes = plt.subplots(1, 2, figsize=(11, 5.5), sharey=True)
    for ax, (c1, c2, title) in zip(axes, [("e1", "e2", "chi* before correction"),
                                          ("e1cor", "e2cor", "after: chi* - P*sm q*(x, y)")]):
        _whiskers(ax, stars["x"][used], stars["y"][used], stars[c1][used], stars[c2][used],
                  scale, colors="k", linewidths=1.2)
        _whiskers(ax, stars["x"][~used], stars["y"][~used], stars[c1][~used],
                  stars[c2][~used], scale, colors="0.6", linewidths=0.8)
        _whiskers(ax, np.array([0.1 * nx]), np.array([-0.04 * ny]), np.array([0.1]),
                  np.array([0.0]), scale, colors="C3", linewidths=2)
        ax.text(0.1 * nx, -0.07 * ny, "0.1", ha="center", va="top", color="C3")
        ax.set_xlim(0.5, nx + 0.5)
        ax.set_ylim(-0.1 * ny, ny + 0.5)
        ax.set_aspect("equal")
        ax.set_title(title)
        ax.set_xlabel("x [pix]")
    axes[0].set_ylabel("y [pix]")
    save_figure(fig, f"{prefix}_whiskers.png")
    plt.close(fig)


def _wing_panel(ax, pix):
    """The model's radial profile, the stars' wings beyond it and the laws that continue it."""
    from .psf.pixel import radial_profile, wing_fit

    img = pix.centre_image()
    m = img.shape[0]
    rr, prof, count = radial_profile(img, 0.5, m // 2)
    keep = (count > 0) & (prof > 0)
    ax.loglog(rr[keep], prof[keep], "k-", label="model (centre)")
    rings = pix.meta.get("wing_rings")
    if rings is not None and len(rings[0]):
        rr, q, err = rings
        det = np.isfinite(q) & (q > 0)
        ax.errorbar(rr[det], q[det], yerr=err[det], fmt="o", color="C0", ms=4,
                    label="stars, stacked")
    grid = np.geomspace(m / 2.0, 3.0 * m, 30)
    a0, al0 = wing_fit(img)
    if a0 > 0:
        ax.loglog(grid, a0 * grid ** -al0, "--", color="0.5",
                  label=f"extrapolated, r^-{al0:.2f}")
    if pix.wing_law is not None:
        a, al = pix.wing_law
        ax.loglog(grid, a * grid ** -al, "-", color="C3", label=f"fitted, r^-{al:.2f} (used)")
    ax.set_xlabel("r [pix]")
    ax.set_ylabel("PSF per unit flux [pix^-2]")
    ax.set_title("wings beyond the model", fontsize=9)
    ax.legend(fontsize=8)


def psfpix_plots(prefix, model, pixstars):
    """Write ``PREFIX_psfpix.png`` (the pixel PSF model, its residuals, its wings).

    Parameters
    ----------
    prefix : str
    model : ksb.psf.model.PSFModel (with ``pixel``)
    pixstars : structured ndarray (PIXSTARS)
    """
    from .psf.pixel import FITTED, RESERVED

    plt = pyplot()
    pix = model.pixel
    ny, nx = model.image_shape
    centre = pix.image([0.5 * (nx + 1)], [0.5 * (ny + 1)])[0]
    fig, axes = plt.subplots(2, 3, figsize=(15, 9))
    ax = axes[0, 0]
    im = ax.imshow(np.log10(np.clip(centre, centre.max() * 1e-5, None)), origin="lower",
                   cmap="viridis")
    fig.colorbar(im, ax=ax, shrink=0.8, label="log10 PSF")
    ax.set_title(f"pixel PSF at the field centre ({pix.side}^2, order {pix.order})")
    res = pix.meta.get("residual")
    ax = axes[0, 1]
    if res is not None:
        lim = np.abs(res).max() or 1.0
        im = ax.imshow(res / centre.max(), origin="lower", cmap="RdBu_r",
                       vmin=-lim / centre.max(), vmax=lim / centre.max())
        fig.colorbar(im, ax=ax, shrink=0.8, label="(star - model) / model peak")
    ax.set_title("mean normalised residual, fitted stars")
    role = pixstars["role"]
    de1 = pixstars["e1model"] - pixstars["e1star"]
    de2 = pixstars["e2model"] - pixstars["e2star"]
    dt = (pixstars["tmodel"] - pixstars["tstar"]) / pixstars["tstar"]
    ax = axes[1, 0]
    scale = 0.08 * max(nx, ny) / 0.01   # a residual of 0.01 is 8 % of the field
    for sel, colour in ((role == FITTED, "0.6"), (role == RESERVED, "C3")):
        _whiskers(ax, pixstars["x"][sel], pixstars["y"][sel], de1[sel], de2[sel], scale,
                  colors=colour, linewidths=1.0)
    _whiskers(ax, np.array([0.1 * nx]), np.array([-0.04 * ny]), np.array([0.01]),
              np.array([0.0]), scale, colors="k", linewidths=2)
    ax.text(0.1 * nx, -0.07 * ny, "0.01", ha="center", va="top")
    ax.set_xlim(0.5, nx + 0.5)
    ax.set_ylim(-0.1 * ny, ny + 0.5)
    ax.set_aspect("equal")
    m = pix.meta
    ax.set_title(f"e(model) - e(star); reserved (red): <de> = ({m['de1']:+.1e}, "
                 f"{m['de2']:+.1e})", fontsize=9)
    ax = axes[1, 1]
    for sel, colour, label in ((role == FITTED, "0.6", "fitted"),
                               (role == RESERVED, "C3", "reserved")):
        vals = dt[sel & np.isfinite(dt)]
        if vals.size:
            ax.hist(vals, bins=30, color=colour, alpha=0.7, label=label)
    ax.set_xlabel("(T(model) - T(star)) / T(star)")
    ax.set_title(f"size residuals; reserved: <dT/T> = {m['dt']:+.1e}", fontsize=9)
    ax.legend(fontsize=8)
    _wing_panel(axes[0, 2], pix)
    axes[1, 2].axis("off")
    fig.tight_layout()
    save_figure(fig, f"{prefix}_psfpix.png")
    plt.close(fig)
