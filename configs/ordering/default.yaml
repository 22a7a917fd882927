# Ch.4 topology from the order of detections alone.  As it is: one simulated network (the driver's
# defaults: 10 nodes, 12 connections walked both ways, 4 agents, 10000 observations).  On a file, add
#   data: {file: PATH}
# -- a time,sensor events CSV (times only order the rows) or a CSV with a sensor column alone, in arrival order.
# N is searched, the whole curve N = 1 .. n_max kept.  rule knee (ours): the N ending the curve's largest drop.
# The thesis' rule (stop: the first N whose graph is no larger than N + 1's) rarely stops on finite data: the
# greedy graph keeps shrinking past the true N (configs/ordering/search_stop.yaml vs search_knee.yaml).
name: ordering-default
seed: 0
trials: 1
inference:
  methods: [greedy, threshold]
  n_agents: null       # null: search N = 1 .. n_max
  n_max: 10
  rule: knee
  full_curve: true
