# The analysis chain of Erben et al. (2001), sect. 5, for the Makefile
# experiments: one section per tool.  Every value here is the tool's own
# default, spelled out so that a run's configuration is visible in one
# place (and a change here re-runs exactly the steps that depend on it).
# configs/chain-iterate.yaml is the chain before the position-cut study
# (make posdiff): iterated centroid, rescaled weight space, P^g > 0 cut.
findpeaks:
  nu_min: 4.0          # step 1: peaks with nu_max < 4 are rejected
  rf_min: 0.5          # IMCAT hfindpeaks' filter radii, pix
  rf_max: 20.0
  dlnr: 0.2
  rg_scale: ksb        # rg = 1.107 a of a Gaussian (sect. 4), 1.2032 rf
  newton: hessian      # sub-pixel peak: 2-D step on ln I
  deblend: merge       # a trajectory that splits across levels: two objects
measure:
  box_factor: 3.0      # step 2: integration box |dx|, |dy| <= 3 rg
  centroid: imcat      # moments about the peak; dpos = IMCAT getshapes' |d|
psffit:
  order: 2             # step 5: second-order polynomials for q*
  clip_nsigma: 1.0     # stars deviating by more than 1 sigma_q are rejected
  scales: [1, 2, 3, 4, 5, 6, 7, 8, 9]   # step 6: filter scales rg = 1..9
shear:
  knn: 20              # step 8: N = 20 nearest neighbours in (rg, S/N)
  knn_scale: none      # the paper's distance on rg (pix) and S/N as they are
  snr_axis: linear
  nboot: 200           # bootstrap resamplings
  max_dpos: 0.1        # step 3 (4): peak-to-centroid offset above 0.1 px
