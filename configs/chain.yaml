# The analysis chain of Erben et al. (2001), sect. 5, for the Makefile
# experiments: one section per tool.  Every value here is the tool's own
# default, spelled out so that a run's configuration is visible in one
# place (and a change here re-runs exactly the steps that depend on it).
findpeaks:
  nu_min: 4.0          # step 1: peaks with nu_max < 4 are rejected
  rf_min: 0.5          # IMCAT hfindpeaks' filter radii, pix
  rf_max: 20.0
  dlnr: 0.2
measure:
  box_factor: 3.0      # step 2: integration box |dx|, |dy| <= 3 rg
psffit:
  order: 2             # step 5: second-order polynomials for q*
  clip_nsigma: 1.0     # stars deviating by more than 1 sigma_q are rejected
  scales: [1, 2, 3, 4, 5, 6, 7, 8, 9]   # step 6: filter scales rg = 1..9
shear:
  knn: 20              # step 8: N = 20 nearest neighbours in (rg, S/N)
  nboot: 200           # bootstrap resamplings
  max_dpos: 0.1        # step 3 (4): peak-to-centroid offset above 0.1 px
