# PSF_3 of Erben et al. (2001), fig. 13: tracking error
# (0.05", 0.0 deg, 0.01"), defocusing d80 0.07", triangular aberration d80
# 0.015".
# Directions: the triangular term (3-fold) adds no spin-2 ellipticity and is
# tiny; we put it at 0 deg (tri_0).  The 0.05" drift (full length of a uniform
# drift) along x gives chi1 ~ 0.001.
# Table 2: (0.00, 0.00).  Measured: (0.001, 0.000).
skymaker:
  psf:
    drift: 0.05
    drift_angle: 0.0
    jitter: 0.01
    jitter_axis: isotropic
    defocus: [0.07]
    tri_0: [0.015]
