# PSF_5 of Erben et al. (2001), fig. 13: tracking error
# (0.3", 31.0 deg, 0.2"), defocusing d80 0.3", astigmatism d80 0.72".
# Directions: with the defocus, astigmatism at theta_a elongates the core
# along theta_a (chi at 2 theta_a, |chi| = 0.12 at the stars' rg); the
# tracking adds ~0.01 along 62 deg.  The table's (0.10, 0.07) is at
# 2 theta = 35 deg: theta_a = 15 deg, i.e. ast_0 = 0.72 cos 30 deg and
# ast_45 = 0.72 sin 30 deg.
# Table 2: (0.10, 0.07).  Measured: (0.106, 0.068).
skymaker:
  psf:
    drift: 0.3
    drift_angle: 31.0
    jitter: 0.2
    jitter_axis: isotropic
    defocus: [0.3]
    ast_0: [0.62354]
    ast_45: [0.36]
