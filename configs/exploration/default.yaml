# One random 10-node planar world (edge/node ratio 1.4), loop-based exploration (p = 0.99)
# until edge coverage, weighted (beam) search keeping the N = 100 simplest models.
# A few seconds on one core.
#   python -m experiments.exploration configs/exploration/default.yaml
name: exploration-default
seed: 0
trials: 1
experiment: single
world:
  n_nodes: 10
  edge_ratio: 1.4
  # file: configs/exploration/worlds/dudek_a.json   # instead of a random world
strategy:
  name: lbe          # bft | bfet | lbe
  p: 0.99
run:
  until: coverage    # coverage | steps
  steps: 1000        # with until: steps
  max_steps: 200000  # with until: coverage
search:
  method: beam       # beam | dst | unbounded | doubling
  n: 100
output:
  plots: true
  top_k: 3
