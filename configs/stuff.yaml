# ksb-stuff: the field of Erben et al. (2001), sects. 3 and 6.1:
# 2048 x 2048 pixels of 0.206", an I band, H0 = 65, Omega_m = 0.3,
# Omega_Lambda = 0.7.  Everything else is Stuff's default model (see
# `ksb-stuff --help`); a constant shear is given on the command line
# (--g1 --g2) or here.
stuff:
  nx: 2048
  ny: 2048
  pixscale: 0.206          # arcsec / pixel
  band: ACS_wfc_F814W      # GalSim's HST F814W: the closest shipped band to Cousins/Mould I
  magsys: vega
  mag_limits: [16.0, 28.0] # observed band
  h0: 65.0
  omega_m: 0.3
  omega_l: 0.7
  g1: 0.0
  g2: 0.0
  rotate: 0.0
  # The paper calls its luminosity functions "non-evolving"; today's Stuff
  # (and this default) evolves phi* and M* with z.  For no evolution:
  # lf:
  #   phistar_evol: [0, 0, 0, 0, 0, 0]
  #   mstar_evol: [0, 0, 0, 0, 0, 0]
