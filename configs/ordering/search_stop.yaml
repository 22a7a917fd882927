# The search over N, rule stop (the thesis': the first N whose graph is no larger than N + 1's):
# how often it picks the true number of agents, 10-node 12-edge graphs, 10000 observations, 50 graphs,
# 2 / 4 / 6 true agents, N searched over 1..10.  Measured, no target.
name: search_stop
seed: 0
trials: 50
data:
  n_nodes: 10
  n_edges: 12
  n_observations: 10000
inference:
  methods: [greedy]
  n_agents: null
  n_max: 10
  rule: stop
sweep:
  data.n_agents: [2, 4, 6]
