# PSF_6 of Erben et al. (2001), fig. 13: tracking error
# (0.3", 62.0 deg, 0.3"), defocusing d80 0.3", coma d80 0.31", triangular
# aberration d80 0.72".
# Directions: the ellipticity comes from coma x triangular (spin 3 - 1 = 2;
# |chi| = 0.065 at the stars' rg) and rotates as 3 theta_t - theta_c.  With
# the coma along x (coma_x), the table's (0.06, 0.03) needs the triangle at
# theta_t = 7.5 deg: tri_0 = 0.72 cos 22.5 deg, tri_30 = 0.72 sin 22.5 deg.
# Table 2: (0.06, 0.03).  Measured: (0.061, 0.033).
skymaker:
  psf:
    drift: 0.3
    drift_angle: 62.0
    jitter: 0.3
    jitter_axis: isotropic
    defocus: [0.3]
    coma_x: [0.31]
    tri_0: [0.66519]
    tri_30: [0.27553]
