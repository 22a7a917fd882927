# Thesis Fig. 4.5b: greedy mean Hamming distance against the number of observations for the accurate
# N = 4 and the over-estimate N = 5, 10-node 12-edge graphs, 4 agents, 50 graphs.  The thesis: the
# over-estimate needs more observations for the same error (checked at 10000: N = 4 below N = 5).
name: fig4_5b
seed: 0
trials: 50
data:
  n_nodes: 10
  n_edges: 12
  n_agents: 4
inference:
  methods: [greedy]
sweep:
  inference.n_agents: [4, 5]
  data.n_observations: [1000, 2000, 3000, 4000, 5000, 6000, 7000, 8000, 9000, 10000]
targets:
  - {method: greedy, metric: mean_hamming, less: {inference.n_agents: 4, data.n_observations: 10000},
     than: {inference.n_agents: 5, data.n_observations: 10000}}
