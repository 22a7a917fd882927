# Thesis Fig. 4.6: greedy with the assumed N = the true number of agents, 2 to 10 agents, 10-node 12-edge
# graphs, 10 graphs: a) Hamming distance at 10000 observations, b) observations needed for a Hamming
# distance of 2 or less (the smallest count of the grid below; censored at its largest).  The thesis:
# more agents, poorer results / more observations (checked: 2 agents below 8, 4 below 10).
name: fig4_6
seed: 0
trials: 10
data:
  n_nodes: 10
  n_edges: 12
inference:
  methods: [greedy]
  n_agents: true
sweep:
  data.n_agents: [2, 3, 4, 5, 6, 7, 8, 9, 10]
  data.n_observations: [500, 1000, 2000, 4000, 6000, 8000, 10000, 15000, 20000, 30000, 50000, 80000]
needed:
  hamming_max: 2
targets:
  - {method: greedy, metric: mean_hamming, less: {data.n_agents: 2, data.n_observations: 10000},
     than: {data.n_agents: 8, data.n_observations: 10000}}
  - {method: greedy, metric: needed_mean, less: {data.n_agents: 2}, than: {data.n_agents: 8}}
  - {method: greedy, metric: needed_mean, less: {data.n_agents: 4}, than: {data.n_agents: 10}}
output:
  x: data.n_agents
  fix: {data.n_observations: 10000}
