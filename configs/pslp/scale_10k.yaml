# Issue 16, target 2: 10,000 sensors at the issue's density (side 200 sqrt(10000 / 200) = 1414.2), sensing
# range 50, 2% of the sensors as anchors on a grid (200), sparse data end to end (format auto -> COO).
#   nice -n 10 python -m experiments.pslp configs/pslp/scale_10k.yaml --out runs/scale_10k
# Settings chosen from the budget before any run (30 minutes on 2 cores, < 8 GiB): a sweep of 10 particles
# costs ~0.5 s at this size (experiments.bench_scale measured ~1.0-1.2 s for 20 particles, coloured ~
# sequential on this CPU), the patch moves (1% of the sensors per sweep) ~ +40%, so ~2,000 sweeps leave
# room for the landmark MDS + L-BFGS start: 1,200 burn-in + 30 draws x 10.  10 particles, not 20: the
# split R-hat and the ellipses need several chains, the budget pays for sweeps first (mixing of the
# low-frequency modes).  posterior.nc keeps 10 thinned draws per particle; the summary uses all.
name: scale_10k
seed: 1610
trials: 1
data:
  n_sensors: 10000
  area: 1414.2
  sensing_range: 50.0
  directional: true
  anchor_layout: grid
  anchor_fraction: 0.02
  format: auto
measurement:
  kind: gaussian_sqrt
algorithm:
  name: standard
  start: map
  n_particles: 10
  final_sweeps: 1200
  n_draws: 30
  thin: 10
  sweep: coloured
  patch_moves: 0.01
  patch_radius: 1
output:
  plots: false
  ideal: false
  posterior_draws: 10
targets:
  rmse_over_crlb_max: 1.2
  coverage_90_min: 0.85
  coverage_90_max: 0.95
