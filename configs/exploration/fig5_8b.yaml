# Thesis Fig. 5.8 (b): a graph of Dudek et al. solved with N = 1 by LBE (p = 0.99); reported as
# not reproduced on the stand-in (targets.not_reproduced; what holds: fig5_8b_doubling.yaml).
# The original figures are not in our copy of the thesis; worlds/dudek_b.json is a
# stand-in of comparable size and density (see docs/results_ch5.md).  20 trials = 20 random starts
# (start vertex, start reference edge and LBE's choices), each explored until edge coverage.
#   python -m experiments.exploration configs/exploration/fig5_8b.yaml
name: fig5_8b
seed: 58
trials: 20
experiment: single
world: {file: configs/exploration/worlds/dudek_b.json}
strategy: {name: lbe, p: 0.99}
run: {until: coverage}
search: {method: beam, n: 1}
targets:
  solved_min: 1.0
  # thesis figure we report as not reproduced: the check stays FAIL, with this reading
  not_reproduced:
    solved_fraction: >-
      thesis: the Dudek graph solved with N = 1; on this stand-in the single model merges a new vertex into an
      old one of the same degree (fewer vertices) and the merge is refuted a move later; every start is solved
      with doubling (N <= 32, fig5_8b_doubling.yaml); the thesis' graphs are not in our copy (docs/results_ch5.md, Fig. 5.8)
