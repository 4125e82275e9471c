# PSF_4 of Erben et al. (2001), fig. 13: tracking error
# (0.02", 34.0 deg, 0.02"), defocusing d80 0.1", spherical aberration d80 0.3".
# Directions: defocus and spherical aberration are round; the tracking is
# too small to matter.  (The paper's isotropic PSF.)
# Table 2: (0.00, 0.00).  Measured: (0.000, 0.000).
skymaker:
  psf:
    drift: 0.02
    drift_angle: 34.0
    jitter: 0.02
    jitter_axis: isotropic
    defocus: [0.1]
    spherical: [0.3]
