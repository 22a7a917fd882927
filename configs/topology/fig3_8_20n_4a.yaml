# Thesis Fig. 3.8 cell: 20 nodes / 4 directed edges per node (edge_ratio 2.0) / 4 agents,
# 8000 noise-free observations, the true N given, ln SSL = -10, K = 20, 100 random planar graphs.
# Target (thesis §4.2): >= 50% of the graphs with zero Hamming error.
name: fig3_8_20n_4a
seed: 0
trials: 100
data:
  n_nodes: 20
  edge_ratio: 2.0
  n_agents: 4
  n_observations: 8000
  white_noise: 0.0
  systematic_noise: 0.0
  speed: 1.0
inference:
  n_agents: 4
  ln_ssl: -10.0
  K: 20
  max_iter: 50
  n_swap: 4             # as fig3_8.yaml
targets:
  perfect_fraction_min: 0.5
