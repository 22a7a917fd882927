# Thesis Fig. 6.2: sensing range 30 (about ten readings per sensor), 20 trials; error
# as a function of proposals for the iterative algorithm, the standard MCMC of §2.1
# and the random-order variant, all at equal numbers of proposals.
#   python -m experiments.pslp configs/pslp/fig6_2.yaml
name: fig6_2
seed: 62
trials: 20
data:
  n_sensors: 40
  n_beacons: 4
  sensing_range: 30.0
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
  # At range 30 some of the 20 networks have a sensor with no reading, or a group linked to no beacon (the
  # thesis' set-up includes them: "some networks are not identifiable"); they are sampled from the prior
  # box, as they were before the data checks refused such networks, and listed in unconnected_nodes.
  allow_unconnected: true
compare: [iterative, standard, random_order]
targets:
  iterative_beats_others: true
