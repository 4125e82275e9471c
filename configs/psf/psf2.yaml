# PSF_2 of Erben et al. (2001), fig. 13: tracking error
# (0.0", 97.0 deg, 0.05"), defocusing d80 0.05", coma d80 0.26".
# Directions: the caption gives none for the coma.  Coma along theta_c makes
# the core elongated along theta_c (chi at 2 theta_c); the table's pure chi2
# (0, 0.01) needs theta_c = 45 deg: coma_x = coma_y = 0.26 / sqrt(2).
# Tracking: no drift; the 0.05" jitter is isotropic (SkyMaker's DRIFT mode,
# see psf7.yaml), so the 97 deg direction has no effect.
# Table 2: (0.00, 0.01).  Measured: (-0.000, 0.012).
skymaker:
  psf:
    drift: 0.0
    drift_angle: 97.0
    jitter: 0.05
    jitter_axis: isotropic
    defocus: [0.05]
    coma_x: [0.18385]
    coma_y: [0.18385]
