# PSF_7 of Erben et al. (2001), fig. 13: tracking error
# (0.5", -20.0 deg, 0.11"), defocusing d80 0.07", triangular aberration d80
# 0.122".
# Tracking: a uniform drift of full length 0.5" along -20 deg (the
# appendix's "sinc(d f)"; read as an rms, |chi| would be ~0.5) and a 0.11"
# Gaussian jitter.  The caption says the jitter is "in the orthogonal
# direction"; that gives (0.018, -0.015), while an isotropic jitter (what
# SkyMaker's DRIFT mode does) gives the table's value: we use isotropic
# jitter for every PSF.  The triangular term (3-fold) adds no spin-2
# ellipticity; it is put at 0 deg.
# Table 2: (0.04, -0.03).  Measured: (0.039, -0.032).
skymaker:
  psf:
    drift: 0.5
    drift_angle: -20.0
    jitter: 0.11
    jitter_axis: isotropic
    defocus: [0.07]
    tri_0: [0.122]
