# Thesis Fig. 3.16(a,b) / 3.17(a): 12 nodes / 48 directed edges / 4 agents / 4000 observations, 10% of
# the transitions delayed by U(0, 20 x mean delay) (systematic noise), the true N given.  The main run
# uses ln SSL = -7, chosen on 8 OTHER graphs (seed 100, a scan over ln SSL in {-inf, -9, -7, -5, -3}:
# mean Hamming/edge 0.008 / 0.010 / 0 / 0.41 / -, delay MSE 839 / 15.8 / 0.70 / 193 / -; -5 is past the
# "phase transition" of thesis §4.4.1); each graph is also run with ln SSL = -inf (SSL = 0: no outlier
# handling), the reference for the delay error.  20 graphs (the thesis averaged 10).
# Targets: Hamming per edge <= 0.05 on every graph; delay MSE <= 0.1 x the SSL = 0 run's.
name: fig3_16_systematic
seed: 0
trials: 20
data:
  n_nodes: 12
  edge_ratio: 2.0
  n_agents: 4
  n_observations: 4000
  white_noise: 0.0
  systematic_noise: 0.1
  speed: 1.0
inference:
  n_agents: 4
  ln_ssl: -7.0
  reference_ln_ssl: -.inf
  K: 20
  max_iter: 50
  n_swap: 4
targets:
  worst_hamming_max: 0.05
  delay_mse_ratio_max: 0.1
