# Issue 26 point 5: the shipped cover solver on Fig. 4.4's graphs at 10000 observations (10-node random planar
# graphs, 12 / 20 connections walked both ways, 4 agents, the true N, 50 graphs, the same graphs and
# sequences as configs/ordering/fig4_4.yaml: the world depends on the seed, trial and data keys only).
# min_cover (ours): the greedy cover less its redundant edges, replaced by the integer program's smaller cover
# (HiGHS) found within cover_time_limit seconds; beside it the thesis' greedy and the pruned greedy.
# Target (the issue's): min_cover mean Hamming < 1 on the 12-edge graphs; the 20-edge miss is the set-cover
# problem's own (the minimum cover is not the true graph there at this many observations: fig4_4, fig4_4_long).
name: fig4_4_min_cover
seed: 0
trials: 50
data:
  n_nodes: 10
  n_agents: 4
  n_observations: 10000
inference:
  methods: [greedy, greedy_prune, min_cover]
  n_agents: true
  cover_time_limit: 10.0
sweep:
  data.n_edges: [12, 20]
targets:
  - {method: min_cover, metric: mean_hamming, cell: {data.n_edges: 12}, max: 1.0}
