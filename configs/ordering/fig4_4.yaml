# Thesis Fig. 4.4: 10-node random planar graphs with a) 12 and b) 20 edges (undirected connections, both
# directions walked: 24 / 40 directed edges), 4 agents, the true N assumed, 1000 to 10000 observations,
# 50 graphs.  Greedy (§3.1) and threshold T = mu (§3.2, the definition K Q / |E|) as in the thesis; beside
# them the threshold at the printed closed form is not a method here (see docs/results_ch4.md), NICO
# (Rabbat et al. 2008) on the windows' node sets, the exact minimum cover (the oracle: is the smallest
# consistent graph the true one at this many observations?) and the greedy less its redundant edges (ours).
# Targets (thesis §4.2): greedy mean Hamming < 1 on 12-edge graphs and < 3 on 20-edge graphs at 10000.
name: fig4_4
seed: 0
trials: 50
data:
  n_nodes: 10
  n_agents: 4
inference:
  methods: [greedy, threshold, nico, exact, greedy_prune]
  n_agents: true
sweep:
  data.n_edges: [12, 20]
  data.n_observations: [1000, 2000, 3000, 4000, 5000, 6000, 7000, 8000, 9000, 10000]
targets:
  - {method: greedy, metric: mean_hamming, cell: {data.n_edges: 12, data.n_observations: 10000}, max: 1.0}
  - {method: greedy, metric: mean_hamming, cell: {data.n_edges: 20, data.n_observations: 10000}, max: 3.0}
