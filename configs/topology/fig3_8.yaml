# Thesis Fig. 3.8 cell: 12 nodes / 4 directed edges per node (edge_ratio 2.0) / 4 agents,
# 8000 noise-free observations, the true N given, ln SSL = -10 (as experiments/bench_topology.py),
# K = 20, 100 random planar graphs; target: >= 95% of the graphs with zero Hamming error.
# The other Fig. 3.8 cells: fig3_8_20n_4a.yaml, fig3_8_12n_10a.yaml, fig3_8_20n_10a.yaml.
name: fig3_8
seed: 0
trials: 100
data:
  n_nodes: 12
  edge_ratio: 2.0
  n_agents: 4
  n_observations: 8000
  white_noise: 0.0
  systematic_noise: 0.0
  speed: 1.0
inference:
  n_agents: 4
  ln_ssl: -10.0
  K: 20
  max_iter: 50
  # n_swap: 4 adds four tail-swap steps per sweep (our addition, exact: tests/test_topology_sampler.py) to
  # the thesis' observation exchanges.  Measured here (seed 0, 2 CPU cores): n_swap 4 -> 97/100 graphs with
  # zero Hamming error (~103 s, PASS); n_swap 0 (the thesis sampler alone) -> 91/100 (~81 s, would FAIL the
  # 0.95 check; all 100 runs converged, the 9 misses are 1-4 edges of 48).
  n_swap: 4
targets:
  perfect_fraction_min: 0.95
