# Smoke run (tests/test_ordering_driver.py): 2 small graphs, a short observation sweep, every method.
name: ordering-quick
seed: 1
trials: 2
data:
  n_nodes: 6
  n_edges: 8
  n_agents: 2
inference:
  methods: [greedy, threshold, nico, exact, greedy_prune]
  n_agents: true
sweep:
  data.n_observations: [500, 2000]
needed:
  hamming_max: 2
targets:
  - {method: greedy, metric: mean_hamming, cell: {data.n_observations: 2000}, max: 100.0}
