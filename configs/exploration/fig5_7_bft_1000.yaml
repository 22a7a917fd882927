# Fig. 5.7a, BFT at edge/node ratio 1.4 on 1000 random 10-node graphs (N = 100, until edge
# coverage): what holds of the thesis' >= 92% (reported as not reproduced in fig5_7.yaml).
# Measured 86.2% (Wilson 95% [83.9, 88.2]); the target 84% is 2 sd (1.1 points each) below it,
# so a fresh set of 1000 worlds from the same 86.2% falls below it about 2% of the time.  ~10 s.
#   python -m experiments.exploration configs/exploration/fig5_7_bft_1000.yaml
name: fig5_7_bft_1000
seed: 7
trials: 1000
experiment: sweep
run: {until: coverage, max_steps: 200000}
search: {method: beam, n: 100}
sweep:
  x: edge_ratio
  values: [1.4]
  panels:
    - n_nodes: 10
      strategies: [bft]
targets:
  solved_min:
    - {n_nodes: 10, x: 1.4, min: 0.84}
