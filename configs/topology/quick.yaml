# Smoke run (used by tests/test_topology_driver.py): 2 trials of a tiny simulated network,
# 6 sensors / 2 agents / 1500 observations, true N and ln SSL given (Level One only), few EM iterations.
name: topology-quick
seed: 1
trials: 2
data:
  n_nodes: 6
  edge_ratio: 1.5
  n_agents: 2
  n_observations: 1500
inference:
  n_agents: 2
  ln_ssl: -10.0
  K: 10
  max_iter: 6
