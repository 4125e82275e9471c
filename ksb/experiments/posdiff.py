"""The paper's fig. 10 from a SkyMaker grid (``make posdiff``).

Erben et al. 2001, sect. 5, step 3 (4): objects whose hfindpeaks position
and centroid of eq. (16) differ by more than 0.1 pixel are cut, the
figure showing "a clear peak below 0.1 pixel".  What that difference is
depends on three choices, each of which the chain offers as an option, and
this experiment measures them side by side on the same images and peaks:

* the offset itself (ksb-measure ``--centroid``): IMCAT getshapes' d =
  sum W I (x - x0) / flux at the peak position x0, with the unweighted
  aperture flux (``imcat``, the default), or the distance from x0 of the
  weighted centroid iterated to convergence (``iterate``).  d is about
  sum W I / flux (0.3-0.5 for faint galaxies) times one plain centroid step,
  which is itself short of the converged shift: the iterated centroid's
  distance is three times d at magnitude 25;
* the weight scale rg (ksb-findpeaks ``--rg-scale``): 1.2032 rf, the KSB
  r_g = 1.107 a of a Gaussian (sect. 4; the default), or IMCAT
  hfindpeaks' 0.66 rf;
* the sub-pixel peak (ksb-findpeaks ``--newton``): the full 2-D step on
  ln I (the default) or the paper's per-axis step -I_x/I_xx on the
  smoothed image (IMCAT getpeaks).

:data:`VARIANTS` lists the combinations measured; the first is the chain's.
Each variant measures every object of the field's PEAKS table without
detection flags (the peak positions re-found for the ``newton`` variant),
with ksb-measure's defaults otherwise.

:func:`build` returns the dpos of every object and variant with its
magnitude (of the chain's measurement); :func:`write` writes, beside the
Markdown table:

* posdiff.md, posdiff.csv: per variant and magnitude bin the count, the
  quartiles of dpos and the fraction below the cut;
* posdiff.png: the dpos histograms per magnitude bin, one panel per variant.
"""

import csv
import itertools
import os
from dataclasses import dataclass, replace

import fitsio
import numpy as np

from ..detect import FindConfig, detect
from ..errors import ConfigError, InputError
from ..fits import atomic_output, read_science_image
from ..measure import MeasureConfig, measure
from ..plots import pyplot, save_figure
from ..scalespace import IMCAT_RG_PER_RF
from .grid import field_dir

#: (name, description, rg / rf or None for the PEAKS rg, ksb-measure centroid,
#: ksb-findpeaks newton or None for the PEAKS positions)
VARIANTS = (
    ("imcat-d", "IMCAT d, rg 1.2032 rf (the chain)", None, "imcat", None),
    ("iterate", "iterated centroid, rg 1.2032 rf", None, "iterate", None),
    ("imcat-d-0.66", f"IMCAT d, rg {IMCAT_RG_PER_RF:g} rf", IMCAT_RG_PER_RF, "imcat", None),
    ("iterate-0.66", f"iterated centroid, rg {IMCAT_RG_PER_RF:g} rf", IMCAT_RG_PER_RF,
     "iterate", None),
    ("imcat-d-axis", "IMCAT d, per-axis Newton step", None, "imcat", "imcat"),
)

#: magnitude bins (lower edges; the last bin is open)
MAG_EDGES = (20.0, 22.0, 23.0, 24.0, 25.0, 26.0)

#: the paper's cut (step 3 (4)), pix
MAX_DPOS = 0.1


@dataclass
class PosDiff:
    """dpos of every variant, and the magnitudes.

    Attributes
    ----------
    fields : list of str
        The field directories measured.
    mag : ndarray
        Magnitude of each object (the chain's measurement, first variant).
    dpos : dict name -> ndarray
        dpos of the same objects per variant (NaN where it failed).
    """

    fields: list
    mag: np.ndarray
    dpos: dict


def field_dpos(image, peaks, find_cfg=None, measure_cfg=None, variants=VARIANTS):
    """dpos of the unflagged objects of ``peaks`` under every variant.

    Parameters
    ----------
    image : ndarray
    peaks : structured ndarray
        ksb-findpeaks' table of ``image`` (made with ``find_cfg``).
    find_cfg : ksb.detect.FindConfig
        For the variants that find the peaks again.
    measure_cfg : ksb.measure.MeasureConfig
        Base of every variant's measurement.

    Returns
    -------
    mag : ndarray
    dpos : dict name -> ndarray
    """
    find_cfg = find_cfg or FindConfig()
    measure_cfg = measure_cfg or MeasureConfig()
    pk = peaks[peaks["flags"] == 0]
    mag, out = None, {}
    for name, _, rg_per_rf, centroid, newton in variants:
        x, y, rf, rg = pk["x"], pk["y"], pk["rf"], pk["rg"]
        if newton is not None:
            # the same objects, positions from the other Newton step: match by
            # the integer peak pixel at the same best level (xpeak, ypeak)
            other = detect(image, replace(find_cfg, newton=newton)).peaks
            k, found = _match(other, pk)
            x = np.where(found, other["x"][k], np.nan)
            y = np.where(found, other["y"][k], np.nan)
        if rg_per_rf is not None:
            rg = rg_per_rf * rf
        res = measure(image, x, y, rg, replace(measure_cfg, centroid=centroid))
        out[name] = np.asarray(res["dpos"], dtype=float)
        if mag is None:
            mag = np.asarray(res["mag"], dtype=float)
    return mag, out


def _match(table, rows):
    """Index into ``table`` of the object with each row's (xpeak, ypeak), and whether found."""
    width = int(max(table["xpeak"].max(initial=0), rows["xpeak"].max(initial=0))) + 1
    key = table["ypeak"].astype(np.int64) * width + table["xpeak"]
    want = rows["ypeak"].astype(np.int64) * width + rows["xpeak"]
    order = np.argsort(key, kind="stable")
    pos = np.clip(np.searchsorted(key[order], want), 0, max(len(key) - 1, 0))
    k = order[pos] if len(key) else np.zeros(len(want), dtype=int)
    return k, (key[k] == want) if len(key) else np.zeros(len(want), dtype=bool)


def build(grid, psfs, shears, reals, log=None):
    """Measure the fields ``psfs`` x ``shears`` x ``reals`` of a grid.

    The fields' own peaks (image.fits, peaks.fits) are remeasured; their
    findpeaks configuration is the tool default (the chain's).
    """
    fields, mags, dpos = [], [], {v[0]: [] for v in VARIANTS}
    for p in psfs:
        for k in shears:
            for i in reals:
                d = field_dir(grid, p, k, i)
                paths = [os.path.join(d, f) for f in ("image.fits", "peaks.fits")]
                for path in paths:
                    if not os.path.exists(path):
                        raise InputError("no such file (is the grid complete? make grid)", path)
                image, header = read_science_image(paths[0])
                peaks = fitsio.read(paths[1])
                cfg = MeasureConfig(saturate=header.get("SATURATE"), magzp=header.get("MAGZP"))
                mag, dp = field_dpos(image.astype(np.float32), peaks,
                                     FindConfig(saturate=header.get("SATURATE")), cfg)
                fields.append(d)
                mags.append(mag)
                for name, v in dp.items():
                    dpos[name].append(v)
                if log:
                    log(f"{d}: {len(mag)} objects")
    return PosDiff(fields, np.concatenate(mags),
                   {k: np.concatenate(v) for k, v in dpos.items()})


def bins(mag):
    """[(label, bool mask)] of :data:`MAG_EDGES`, and all objects."""
    out = [(f"< {MAG_EDGES[0]:g}", mag < MAG_EDGES[0])]
    for lo, hi in itertools.pairwise(MAG_EDGES):
        out.append((f"{lo:g}-{hi:g}", (mag >= lo) & (mag < hi)))
    out.append((f">= {MAG_EDGES[-1]:g}", mag >= MAG_EDGES[-1]))
    out.append(("all", np.isfinite(mag)))
    return out


def summary(t):
    """Rows (variant, bin, n, q25, median, q75, fraction < MAX_DPOS)."""
    rows = []
    for name, *_ in VARIANTS:
        d = t.dpos[name]
        for label, sel in bins(t.mag):
            v = d[sel & np.isfinite(d)]
            if len(v) == 0:
                rows.append((name, label, 0, np.nan, np.nan, np.nan, np.nan))
                continue
            q = np.percentile(v, [25, 50, 75])
            rows.append((name, label, len(v), *q, float(np.mean(v <= MAX_DPOS))))
    return rows


def write(t, md_path, log=None):
    """posdiff.md (at ``md_path``), posdiff.csv and posdiff.png beside it.

    Returns
    -------
    list of str
        The Markdown lines.
    """
    outdir = os.path.dirname(os.path.abspath(md_path))
    rows = summary(t)
    head = ["variant", "mag", "n", "dpos q25", "median", "q75", f"fraction <= {MAX_DPOS:g}"]
    with atomic_output(os.path.join(outdir, "posdiff.csv")) as tmp, \
            open(tmp, "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(head)
        w.writerows([r[:3] + tuple(f"{v:.4f}" for v in r[3:]) for r in rows])
    desc = {v[0]: v[1] for v in VARIANTS}
    md = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    md += [f"| {desc[r[0]]} | {r[1]} | {r[2]} | " + " | ".join(f"{v:.3f}" for v in r[3:6])
           + f" | {r[6]:.2f} |" for r in rows]
    note = (f"\ndpos (pix) of the objects without detection flags of {len(t.fields)} "
            f"field(s), per magnitude bin (the chain's magnitude); the paper cuts at "
            f"{MAX_DPOS:g} px (Erben et al. 2001, sect. 5, step 3 (4), fig. 10).\n")
    with atomic_output(md_path) as tmp:
        with open(tmp, "w") as fh:
            fh.write("\n".join(md) + "\n" + note)
        try:
            figure(t, os.path.join(outdir, "posdiff.png"))
        except ConfigError:
            if log:
                log("matplotlib not installed, no figure")
    return md


def figure(t, path):
    """posdiff.png: histograms of dpos per magnitude bin, a panel per variant.

    Raises
    ------
    ConfigError
        Without matplotlib.
    """
    plt = pyplot()
    n = len(VARIANTS)
    fig, axes = plt.subplots(1, n, figsize=(3.2 * n, 3.2), sharey=True, squeeze=False)
    edges = np.linspace(0.0, 1.0, 51)
    for ax, (name, text, *_) in zip(axes[0], VARIANTS):
        d = t.dpos[name]
        for j, (label, sel) in enumerate(bins(t.mag)[:-1]):
            v = d[sel & np.isfinite(d)]
            if len(v):
                ax.hist(np.clip(v, 0, edges[-1]), edges, histtype="step", color=f"C{j}",
                        label=f"m {label}")
        ax.axvline(MAX_DPOS, color="k", lw=0.6, ls="--")
        ax.set_title(text, fontsize=8)
        ax.set_xlabel("dpos [pix] (last bin: >= 1)")
    axes[0][0].set_ylabel("objects per 0.02 px")
    axes[0][0].legend(fontsize=6)
    fig.tight_layout()
    save_figure(fig, path)
    plt.close(fig)
