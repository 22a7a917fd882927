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
# Ellis et al. tuned for this problem on 8 OTHER graphs per size (12 and 20 nodes, 10 agents, seeds 500-507):
# window_factor in {0.5..48} x bins in {25..150} x weight in {1..5}; mean Hamming/edge 0.141 (12 nodes) and
# 0.191 (20 nodes) at the values below, vs 0.49 with the library defaults (window_factor 4, 50 bins, weight 3,
# picked on 8-node 1-3 agent traffic).  Window = window_factor * M * (t_n - t_1) / n, about 32 mean delays.
ellis: {window_factor: 32, bins: 150, weight: 4.0}
targets:
  worst_hamming_max: 0.15
  ellis_mean_ratio_max: 0.25
  ellis_never_better: true
