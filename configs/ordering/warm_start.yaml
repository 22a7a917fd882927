# Thesis Ch.8 §2: the Ch.3 MCEM started from the Ch.4 ordering-only estimate (greedy at the given N; each
# sensor row 0.8 on its inferred out-edges, 1/(M+1) on the source/sink, the rest spread) against the uniform
# start, on the Fig. 3.8 sets (12 nodes, 4 agents, 8000 observations, 100 graphs, N = 4, ln SSL = -10,
# K = 20, n_swap = 4: configs/topology/fig3_8.yaml) and on the Level Two grid of the first Fig. 3.18 set
# (N 2..7 x ln SSL -7..-2: configs/topology/fig3_18.yaml).  Measured, no target: iterations, proposals, wall
# time and the final Hamming error, paired per set.
name: warm_start
warm_start:
  level_one_config: configs/topology/fig3_8.yaml
  level_two_config: configs/topology/fig3_18.yaml
  level_two_trials: 1
