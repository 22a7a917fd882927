# Smoke run (seconds): a small sweep, 5 trials per cell.
name: exploration-quick
seed: 1
trials: 5
experiment: sweep
run: {until: coverage}
search: {method: beam, n: 20}
sweep:
  x: edge_ratio
  values: [1.2, 1.6]
  panels:
    - {n_nodes: 8, strategies: [bft, bfet, lbe]}
