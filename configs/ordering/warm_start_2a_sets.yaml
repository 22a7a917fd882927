# A Ch.3 (experiments.topology-format) config read by warm_start_2a.yaml: 30 sets of 10 nodes / 12
# connections (as Fig. 4.4a) / 2 agents / 4000 observations, N = 2, ln SSL = -10, K = 20, n_swap = 4 --
# where the ordering estimate is near right (Fig. 4.6: Hamming 0.2 at 2 agents).
name: warm_start_2a_sets
seed: 0
trials: 30
data:
  n_nodes: 10
  edge_ratio: 1.2
  n_agents: 2
  n_observations: 4000
inference:
  n_agents: 2
  ln_ssl: -10.0
  K: 20
  max_iter: 50
  n_swap: 4
