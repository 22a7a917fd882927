# Thesis Fig. 6.3's setting (configs/pslp/fig6_3.yaml: 4 beacons + 40 sensors, unlimited range, the
# iterative sampler, 200 sweeps a stage) as a sweep: 3 particle counts x 20 networks, one network per
# point (trials: 1; the point's seed makes its network), the same 20 networks at every particle count
# (common_seeds), so the table pairs them.  No targets: Fig. 6.3's are over 50+ networks of one setting
# (configs/pslp/fig6_3.yaml checks them); here the table is the result (docs/sweeps.md).
#   python -m experiments.pslp configs/sweeps/fig6_3_particles.yaml --out runs/fig6_3_particles
#   python -m experiments.pslp configs/sweeps/fig6_3_particles.yaml --out runs/fig6_3_particles_dask --executor dask --workers 2
#   python -m experiments._store compare runs/fig6_3_particles/points.csv runs/fig6_3_particles_dask/points.csv
name: fig6_3_particles
seed: 63
trials: 1
data:
  n_sensors: 40
  n_beacons: 4
  sensing_range: null
  directional: true
measurement:
  kind: gaussian_sqrt
algorithm:
  name: iterative
  n_particles: 50
  sensors_per_iteration: 4
  sweeps_per_stage: 200
  final_sweeps: 200
  n_draws: 20
  thin: 5
output:
  plots: false
  ideal: true
sweep:
  grid: {algorithm.n_particles: [16, 32, 50]}
  seeds: 20
  common_seeds: true
