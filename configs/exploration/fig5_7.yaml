# Thesis Fig. 5.7: fraction of graphs whose true map is kept after exploring until edge
# coverage, N = 100, 100 trials per density; a) 10 nodes, BFT / BFET / LBE (p = 0.99);
# b) 30 nodes, BFT and LBE (BFET's cover time is too poor on 30 nodes, as in the thesis).
# Thesis: >= 97% at ratio 1.2 and >= 92% at 1.4 for every strategy on 10 nodes; BFT at 1.4
# is reported as not reproduced (targets.not_reproduced; what holds: fig5_7_bft_1000.yaml).
#   python -m experiments.exploration configs/exploration/fig5_7.yaml [--workers 2]
name: fig5_7
seed: 57
trials: 100
experiment: sweep
run: {until: coverage, max_steps: 200000}
search: {method: beam, n: 100}
sweep:
  x: edge_ratio
  values: [1.2, 1.4, 1.6, 1.8, 2.0]
  panels:
    - n_nodes: 10
      strategies: [bft, bfet, {name: lbe, p: 0.99}]
    - n_nodes: 30
      strategies: [bft, {name: lbe, p: 0.99}]
targets:
  solved_min:
    - {n_nodes: 10, x: 1.2, min: 0.97}
    - {n_nodes: 10, x: 1.4, min: 0.92}
  # thesis figures we report as not reproduced: the check stays FAIL, with this reading
  not_reproduced:
    n10_BFT_x1.4: >-
      thesis >= 92%; BFT keeps the true map in 86.2% of 1000 worlds (Wilson 95% [83.9, 88.2]; checked
      >= 84% by fig5_7_bft_1000.yaml); neither the world generator nor tie-breaking closes the gap (docs/results_ch5.md, Fig. 5.7)
