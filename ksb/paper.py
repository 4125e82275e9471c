"""The numbers of Erben et al. (2001) that the experiments and benchmarks set against ours.

One place for the paper's tables (the LaTeX label of each in brackets, for
readers of the LaTeX source; :data:`NUMBERING` maps every label to the number
the printed paper shows):

* :data:`SHEARS_GAUSSIAN` -- table 1 (``summarytable``), the shears of the
  Gaussian experiment (sect. 4, ``make gauss``);
* :data:`PSF_ANISOTROPY` -- table 2 (``psfanisotab``), the raw KSB
  anisotropy of the eight SkyMaker PSFs (``configs/psf/psfN.yaml``);
* :data:`SHEARS_SKYMAKER` -- table 3 (``summary2table``), the shears of the
  SkyMaker experiment (sect. 6, ``make grid`` / ``make table``);
* :data:`SKY_RELERR`, :data:`SKY_DENSITY`, :data:`SKY_RH_STAR` -- table 4
  (``skysummarytable``), the results of the SkyMaker experiment: relative
  errors of the scalar and tensor estimates, galaxies used per arcmin^2 and
  the stars' r_h;
* :data:`SKY_PIXSCALE`, :data:`SKY_NPIX` -- sect. 6.1: the images' pixel
  scale and size.

``python -m ksb.paper shear K`` prints "g1 g2" of shear K (1-7) of table 3:
the Makefile passes it to ksb-stuff, which writes it into the catalogue's
header (G1, G2), where the table and the report read it back.
"""

import math
import sys
from collections import namedtuple

#: Erben et al. 2001, table 1 (summarytable): (g1, g2) of the Gaussian experiment
SHEARS_GAUSSIAN = ((0.01, 0.007), (0.03, 0.05), (0.15, 0.1), (0.25, 0.2), (0.08, 0.27),
                   (0.2, 0.14), (0.14, 0.2))

#: Erben et al. 2001, table 2 (psfanisotab): raw KSB (chi1, chi2) of the stars of
#: PSF_N at their own rg
PSF_ANISOTROPY = {1: (0.00, 0.00), 2: (0.00, 0.01), 3: (0.00, 0.00), 4: (0.00, 0.00),
                  5: (0.10, 0.07), 6: (0.06, 0.03), 7: (0.04, -0.03), 8: (0.00, 0.00)}

#: Erben et al. 2001, table 3 (summary2table): (g1, g2) of the SkyMaker experiment,
#: shear K = 1..7 at index K - 1
SHEARS_SKYMAKER = ((0.01, 0.007), (0.03, 0.05), (0.25, 0.2), (0.08, 0.14), (0.2, 0.27),
                   (0.2, 0.14), (0.14, 0.2))


#: Erben et al. 2001, sect. 6.1: arcsec per pixel and pixels per side of the images
SKY_PIXSCALE = 0.206
SKY_NPIX = 2048

#: Erben et al. 2001, table 4 (skysummarytable): relative error (g - g_true) / g_true in
#: per cent, (psf, estimator) -> (g1, g2 of shear 1, g1, g2 of shear 2, ... shear 7) of
#: table 3's shears
SKY_RELERR = {
    (1, "scalar"): (-52.93, 7.41, -26.20, -20.56, -13.79, -17.44, -12.03, -15.82, -14.31,
                    -15.92, -15.66, -13.41, -13.78, -16.01),
    (1, "tensor"): (-68.73, 47.70, -13.98, -16.13, -0.67, 0.70, -0.97, -9.03, 5.72, -1.69,
                    -5.75, -0.51, -2.61, -6.56),
    (2, "scalar"): (11.39, -46.60, -18.62, -14.96, -14.01, -14.08, -13.10, -16.95, -13.77,
                    -15.09, -12.50, -14.68, -15.36, -16.98),
    (2, "tensor"): (33.70, 8.63, -26.04, -9.70, 4.09, 5.94, -2.51, -2.47, 7.09, 7.23, 1.36,
                    1.08, -4.08, 0.65),
    (3, "scalar"): (-20.31, -18.57, -16.40, -10.96, -20.50, -24.39, -22.80, -24.55, -22.43,
                    -23.62, -19.42, -22.81, -18.19, -23.21),
    (3, "tensor"): (-21.30, -10.27, -18.62, 2.43, -10.20, -12.95, -15.13, -13.14, -11.52,
                    -9.69, -11.01, -11.09, -9.80, -10.78),
    (4, "scalar"): (-16.54, 3.09, -32.02, -25.30, -22.12, -23.36, -18.46, -22.62, -20.34,
                    -23.12, -22.56, -22.94, -22.48, -23.59),
    (4, "tensor"): (-18.59, -18.81, -22.81, -18.60, -9.97, -10.03, -14.99, -13.55, -8.63,
                    -10.18, -15.84, -11.43, -17.88, -14.02),
    (5, "scalar"): (-121.00, -55.93, -13.59, -20.69, -20.11, -24.76, -23.08, -21.41, -17.98,
                    -21.92, -17.73, -23.75, -21.24, -22.06),
    (5, "tensor"): (21.60, 25.20, 14.79, -5.56, 1.54, -1.89, 1.95, -10.15, 11.45, 2.29, 6.21,
                    6.18, 3.36, -5.98),
    (6, "scalar"): (0.20, -35.93, -1.00, -16.40, -27.17, -25.75, -27.62, -24.74, -27.76,
                    -23.07, -23.80, -29.63, -21.22, -28.54),
    (6, "tensor"): (68.21, -37.49, 19.49, -15.74, -9.36, -9.60, -0.57, -10.46, -7.10, -14.53,
                    -8.41, -14.44, -3.47, -13.71),
    (7, "scalar"): (-31.28, -20.51, -11.07, -19.00, -24.77, -23.41, -20.16, -25.42, -25.79,
                    -26.21, -23.81, -24.70, -22.89, -22.43),
    (7, "tensor"): (-2.78, -47.23, 2.29, -15.14, -12.80, -13.94, -6.62, -20.22, -12.74,
                    -17.98, -14.60, -18.66, -10.03, -15.06),
    (8, "scalar"): (-17.09, -33.79, -19.97, -30.31, -23.48, -26.78, -27.67, -27.56, -24.14,
                    -27.00, -23.77, -25.73, -26.45, -27.02),
    (8, "tensor"): (-24.40, -33.53, -14.92, -25.71, -10.36, -16.04, -20.36, -22.62, -13.71,
                    -17.06, -13.57, -14.93, -16.15, -19.44),
}

#: Erben et al. 2001, table 4: galaxies used per arcmin^2 (shear 1's images), per PSF
SKY_DENSITY = {1: 40, 2: 28, 3: 35, 4: 33, 5: 21, 6: 20, 7: 32, 8: 30}

#: Erben et al. 2001, table 4: the stars' r_h (pix, "approx."), per PSF
SKY_RH_STAR = {1: 1.95, 2: 2.15, 3: 1.95, 4: 2.05, 5: 2.75, 6: 3.05, 7: 2.25, 8: 2.25}


def strong_median(values):
    """Median of table-4 relative errors over the six strong shears (2-7: all but the first).

    ``values`` are the 14 numbers of one row (g1, g2 of shears 1..7), as in
    :data:`SKY_RELERR`; the median is over the 12 of shears 2-7, the
    "fairly constant fraction" the paper notes for all but the very weak shear.
    """
    v = [float(x) for x in list(values)[2:]]
    v = sorted(x for x in v if not math.isnan(x))
    if not v:
        return float("nan")
    mid = len(v) // 2
    return v[mid] if len(v) % 2 else 0.5 * (v[mid - 1] + v[mid])


#: One numbered item of the printed paper: ``kind`` is "eq", "sect", "table",
#: "fig" or "step" (an item of the numbered list of sect. 5), ``number`` the
#: printed number ("16", "2.1", "Appendix" ...), ``label`` its LaTeX label (""
#: when the source gives none), ``what`` a few words on it.
Numbered = namedtuple("Numbered", "kind number label what")

#: Every numbered equation, section, table, figure and step of Erben et al.
#: (2001) in the order of the paper, with the number the printed paper shows.
#: Derived from the LaTeX source (docs/paper-labels.md says how); the docs
#: page's table is generated from this tuple (``python -m ksb.cli.docs``).
NUMBERING = (
    Numbered("sect", "1", "", "Introduction"),
    Numbered("sect", "2", "shearestsec", "Shear estimates: the KSB formulae"),
    Numbered("eq", "1", "", "chi_1 = (Q11 - Q22)/(Q11 + Q22), chi_2 = 2 Q12/(Q11 + Q22)"),
    Numbered("eq", "2", "", "Q_ij, the weighted second moments"),
    Numbered("eq", "3", "", "the centre: the weighted first moment vanishes"),
    Numbered("eq", "4", "correctionformula",
             "chi - chi^0 = P^g g - P^sm q*; P^g = P^sh - P^sm (P*sm)^-1 P*sh"),
    Numbered("eq", "5", "", "q* = (P*sm)^-1 chi*"),
    Numbered("eq", "6", "anisotropycorrection", "chi^aniso = chi + P^sm q* (as printed)"),
    Numbered("eq", "7", "shearestimategood", "<g> = <P^g>^-1 <chi^aniso>"),
    Numbered("eq", "8", "shearestimatebad", "g = (P^g)^-1 chi^aniso per galaxy, then averaged"),
    Numbered("sect", "2.1", "applicationref", "Practical application of the KSB formulae"),
    Numbered("fig", "1", "rhmagfig", "r_h vs magnitude: the stellar locus"),
    Numbered("eq", "9", "", "distance d in the parameter space of the kNN weights"),
    Numbered("eq", "10", "weightmean", "weighted mean <x> = sum x U / sum U and its error"),
    Numbered("eq", "11", "tensorpgamma", "tensor estimate g = <(P^g)^-1 chi^aniso>"),
    Numbered("eq", "12", "scalarpgamma", "P^g_s = tr(P^g)/2 and the scalar estimate"),
    Numbered("sect", "3", "stuffsec", "Catalog generation (the Stuff program)"),
    Numbered("eq", "13", "", "bulge (de Vaucouleurs) surface brightness mu_b(r)"),
    Numbered("eq", "14", "", "disk (exponential) surface brightness mu_d(r)"),
    Numbered("sect", "4", "numericsection", "Semi-analytical calculations with Gaussian profiles"),
    Numbered("eq", "15", "", "Gaussian profile I = A exp(-x'^2/a^2 - y'^2/b^2)"),
    Numbered("eq", "16", "goodposeq", "the weighted centroid theta_0, iterated"),
    Numbered("eq", "17", "SNratio", "S/N with the weight function"),
    Numbered("table", "1", "summarytable", "the seven shears of the Gaussian experiment"),
    Numbered("sect", "4.1", "", "Estimation of P^g (P^g_smooth)"),
    Numbered("fig", "2", "Pgammadifffig", "true minus smoothed P^g"),
    Numbered("fig", "3", "e1isodifffig", "shear estimates with raw and smoothed P^g"),
    Numbered("sect", "4.2", "", "Weighting scheme"),
    Numbered("fig", "4", "weightbestfig", "g_1 vs object size for the weight spaces pi_U"),
    Numbered("sect", "4.3", "", "Accuracy of shear estimates"),
    Numbered("fig", "5", "truevalues", "Gaussian experiment: noise-free shear estimates"),
    Numbered("fig", "6", "measuredvalues", "Gaussian experiment: noisy shear estimates"),
    Numbered("fig", "7", "noisevalues", "Gaussian experiment: noise amplitude of the estimators"),
    Numbered("fig", "8", "rganisofig", "round objects under an anisotropic PSF vs size"),
    Numbered("fig", "9", "gaussresfig", "Gaussian objects detected and analysed on images"),
    Numbered("sect", "4.4", "", "Summary (of sect. 4)"),
    Numbered("sect", "5", "selectionsec", "Object detection and selection (steps 1-8)"),
    Numbered("fig", "10", "posdifffig", "hfindpeaks position minus the centroid of eq. (16)"),
    Numbered("step", "1", "", "detection with hfindpeaks"),
    Numbered("eq", "18", "", "the Mexican-hat filter W_d"),
    Numbered("eq", "19", "", "sigma_d, the noise of the smoothed image"),
    Numbered("fig", "11", "snrnufig", "hfindpeaks nu vs the S/N of eq. (17)"),
    Numbered("eq", "20", "", "Newton-Raphson step delta = -I'/I''"),
    Numbered("step", "2", "", "shape measurement on the unsmoothed image"),
    Numbered("step", "3", "sortoutstep", "cuts: border, eigenvalues, flux, position difference"),
    Numbered("eq", "21", "ellipseparameq", "eigenvalues A^2, B^2 of Q_ij"),
    Numbered("step", "4", "", "cut: a neighbour within 3 r_g"),
    Numbered("step", "5", "", "star preselection and the q* polynomials"),
    Numbered("eq", "22", "", "chi^2_j of the q*_j polynomial fit"),
    Numbered("eq", "23", "", "sigma_q*_j, the clipping scale"),
    Numbered("step", "6", "", "stars remeasured at r_g = 1..9: <tr P*sh / tr P*sm>"),
    Numbered("step", "7", "", "shear estimates of the galaxies (r_h above the locus)"),
    Numbered("step", "8", "", "the weights of both estimators"),
    Numbered("sect", "6", "skymakersimulsec", "The SkyMaker simulations"),
    Numbered("fig", "12", "skyrealcompfig", "a SkyMaker image compared with CFHT data"),
    Numbered("sect", "6.1", "skysimulsec", "The image characteristics of the SkyMaker images"),
    Numbered("sect", "6.2", "", "Results of the SkyMaker simulations"),
    Numbered("table", "2", "psfanisotab", "raw KSB anisotropy (chi_1, chi_2) of PSF_1..PSF_8"),
    Numbered("table", "3", "summary2table", "the seven shears of the SkyMaker experiment"),
    Numbered("sect", "7", "", "Conclusions and Outlook"),
    Numbered("fig", "13", "psfsfig", "the eight PSFs and their defects (caption)"),
    Numbered("fig", "14", "skymakerres1fig", "SkyMaker results, PSF_1..PSF_4"),
    Numbered("fig", "15", "skymakerres2fig", "SkyMaker results, PSF_5..PSF_8"),
    Numbered("fig", "16", "anglesfig", "recovered minus input position angle"),
    Numbered("table", "4", "skysummarytable", "SkyMaker results: relative errors in per cent"),
    Numbered("sect", "Appendix", "", "The SkyMaker program (unnumbered, no equations)"),
    Numbered("fig", "17", "fig:pupil", "the input pupil (appendix)"),
)

#: LaTeX label -> its :class:`Numbered` item (labelled items only)
LABELS = {n.label: n for n in NUMBERING if n.label}

_CITE = {"eq": "eq. ({})", "sect": "sect. {}", "table": "table {}", "fig": "fig. {}",
         "step": "step {}"}


def printed(item):
    """How a reader of the printed paper finds the :class:`Numbered` ``item``:
    "eq. (16)", "sect. 2.1", "table 3", "fig. 13", "step 3" (of sect. 5),
    "Appendix"."""
    if item.kind == "sect" and not item.number[0].isdigit():
        return item.number
    return _CITE[item.kind].format(item.number)


def cite(label):
    """:func:`printed` of the item with LaTeX label ``label``."""
    return printed(LABELS[label])


def skymaker_shear(k):
    """(g1, g2) of shear ``k`` (1-based, as the grid's ``s<K>``) of table 3."""
    k = int(k)
    if not 1 <= k <= len(SHEARS_SKYMAKER):
        raise IndexError(f"shear {k}: table 3 has shears 1-{len(SHEARS_SKYMAKER)}")
    return SHEARS_SKYMAKER[k - 1]


def main(argv=None):
    """``python -m ksb.paper shear K``: print "g1 g2"; returns the exit status."""
    argv = sys.argv[1:] if argv is None else list(argv)
    if len(argv) != 2 or argv[0] != "shear":
        print("usage: python -m ksb.paper shear K", file=sys.stderr)
        return 2
    try:
        g1, g2 = skymaker_shear(argv[1])
    except (ValueError, IndexError) as exc:
        print(f"ksb.paper: error: {exc}", file=sys.stderr)
        return 2
    print(f"{g1!r} {g2!r}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
