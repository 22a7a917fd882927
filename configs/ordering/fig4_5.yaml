# Thesis Fig. 4.5a: greedy Hamming distance against the assumed number of agents, 10-node 12-edge graphs,
# 10000 observations from 4 agents, 10 graphs.  Theorem 3: over-estimating N hurts less than
# under-estimating it -- checked at equal distances from the truth (5 vs 3, 6 vs 2).
# (Fig. 4.5b, the curve over observations for N = 4 and 5 on 50 graphs: fig4_5b.yaml.)
name: fig4_5
seed: 0
trials: 10
data:
  n_nodes: 10
  n_edges: 12
  n_agents: 4
  n_observations: 10000
inference:
  methods: [greedy]
sweep:
  inference.n_agents: [1, 2, 3, 4, 5, 6, 7, 8]
targets:
  - {method: greedy, metric: mean_hamming, less: {inference.n_agents: 5}, than: {inference.n_agents: 3}}
  - {method: greedy, metric: mean_hamming, less: {inference.n_agents: 6}, than: {inference.n_agents: 2}}
