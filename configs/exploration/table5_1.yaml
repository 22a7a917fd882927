# Thesis Table 5.1: BFT until edge coverage on 100 random 10-node graphs per density.
# Per trial the Dudek size threshold (DST, gamma = 1.05, C = 2) runs first and its memory
# (the most models kept at any level) is measured; the weighted search then runs on the
# same trace with N = that memory.  Thesis: weighted >= DST at 1.2, 1.4, 1.6; checked as "not worse"
# by McNemar's exact test at p = 0.05 (the literal ">=" is a tie at 1.4: targets.not_reproduced).
#   python -m experiments.exploration configs/exploration/table5_1.yaml
name: table5_1
seed: 51
trials: 100
experiment: dst_vs_beam
world: {n_nodes: 10}
strategy: {name: bft}
run: {until: coverage}
search: {gamma: 1.05, c: 2.0, max_models: 500000}
sweep:
  x: edge_ratio
  values: [1.2, 1.4, 1.6]
targets:
  weighted_ge_dst: true          # the thesis' literal reading, per ratio
  weighted_not_worse_p: 0.05     # decided target: weighted not worse than DST, one-sided exact McNemar
  not_reproduced:
    weighted_ge_dst_x1.4: >-
      a tie, not a loss: DST 94, weighted 93 of 100 with 4 / 3 discordant trials (one-sided McNemar p = 0.5);
      pooled over four sets of worlds at 1.4 both solve 381 of 400 (docs/results_ch5.md, Table 5.1)
