# One simulated 12-node network (4 directed edges per node: edge_ratio 2.0), 4 agents,
# 8000 noise-free observations; N and ln SSL unknown: Level Two over the grid below.
name: topology-default
seed: 0
trials: 1
data:
  n_nodes: 12
  edge_ratio: 2.0
  n_agents: 4
  n_observations: 8000
  white_noise: 0.0
  systematic_noise: 0.0
  speed: 1.0
inference:
  n_agents: null          # null: Level Two over n_agents_grid
  ln_ssl: null            # null: Level Two over ln_ssl_grid
  n_agents_grid: [2, 3, 4, 5, 6, 7]
  ln_ssl_grid: [-7, -5, -3]
  K: 20
  max_iter: 30
  n_swap: 0
  # A_simp over the sensor block (the library default; see topology.level2 and fig3_18.yaml: true N on
  # 20/20 graphs there, 17/20 with the full-A reading sensors_only: false)
  sensors_only: true
