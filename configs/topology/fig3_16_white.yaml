# Thesis Fig. 3.16(c,d) / 3.17(b): 12 nodes / 48 directed edges / 4 agents / 4000 observations, 10% white
# noise (10% of the observations removed and replaced by spurious ones), the true N given.  ln SSL = -9,
# chosen on 8 OTHER graphs (seed 100, ln SSL in {-inf, -9, -7, -5}: mean Hamming/edge 0.010 / 0.010 /
# 0.023 / 0.070, worst 0.021 / 0.021 / 0.042 / 0.21; white noise is unbiased, so the SSL matters little
# until it is too high, as the thesis found).  20 graphs (the thesis averaged 10).
# Target: the graph is still recovered, Hamming per edge <= 0.1 on every graph.
name: fig3_16_white
seed: 0
trials: 20
data:
  n_nodes: 12
  edge_ratio: 2.0
  n_agents: 4
  n_observations: 4000
  white_noise: 0.1
  systematic_noise: 0.0
  speed: 1.0
inference:
  n_agents: 4
  ln_ssl: -9.0
  reference_ln_ssl: -.inf
  K: 20
  max_iter: 50
  n_swap: 4
targets:
  worst_hamming_max: 0.1
