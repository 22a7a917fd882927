# 200 trivially small points (exploration of a 5- or 6-node world, 50 steps, a 20-model beam, ~10 ms each): the sweep
# engine's overhead per point, read from DIR/sweep.json (overhead_per_point_s = (wall - the points' own
# run time) / points).  docs/sweeps.md has the commands and the numbers measured.
#   python -m experiments.exploration configs/sweeps/overhead_200.yaml --out runs/overhead_local --quiet
#   python -m experiments.exploration configs/sweeps/overhead_200.yaml --out runs/overhead_dask --quiet --executor dask --workers 2
name: overhead_200
seed: 200
experiment: single
world: {n_nodes: 5, edge_ratio: 1.4}
run: {until: steps, steps: 50, max_steps: 1000}
search: {method: beam, n: 20}
output: {plots: false}
sweep:
  grid: {world.n_nodes: [5, 6]}
  seeds: 100
