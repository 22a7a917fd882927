# Solver wall time (issue 12): the greedy on 10^6 observations, 20 nodes (40 undirected connections), N = 4,
# target under 10 s on 2 cores; the threshold and NICO beside it (NICO timed once).  The whole order_topology
# call (windows, lists, solver); the simulation is timed apart.
name: bench
bench:
  n_observations: 1000000
  n_nodes: 20
  n_edges: 40
  n_agents: 4
  methods: [greedy, threshold, nico]
  repeats: 3
  greedy_max_s: 10.0
