# Thesis Fig. 3.8 cell: 12 nodes / 4 directed edges per node (edge_ratio 2.0) / 10 agents,
# 8000 noise-free observations, the true N given, ln SSL = -10, K = 20, 100 random planar graphs.
# Also thesis Fig. 3.14 (ours vs the Ellis et al. threshold method on the same events; the
# Martin-Pryer-Zanetti estimator with k = 10 reported beside them).  Targets: worst Hamming per edge
# <= 0.15 (Fig. 3.8), our mean Hamming <= 1/4 of Ellis', and Ellis better than ours on no trial.
name: fig3_8_12n_10a
seed: 0
trials: 100
data:
  n_nodes: 12
  edge_ratio: 2.0
  n_agents: 10
  n_observations: 8000
  white_noise: 0.0
  systematic_noise: 0.0
  speed: 1.0
inference:
  n_agents: 10
  ln_ssl: -10.0
  K: 20
  max_iter: 50
  n_swap: 4             # as fig3_8.yaml
baselines: [ellis, mpz]
targets:
  worst_hamming_max: 0.15
  ellis_mean_ratio_max: 0.25
  ellis_never_better: true
