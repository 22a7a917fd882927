# Thesis Fig. 3.18-3.19 / §4.4 (Level Two): 12 nodes / 48 directed edges / 4 agents / 4000 noise-free
# observations, N and ln SSL unknown: Level One on every cell of N in 2..7 x ln SSL in -7..-2 (36 cells),
# each scored by Q_simp (Table 3.2 shaping), the argmax selected.  20 graphs (as Fig. 3.18).
# Targets: the selected N is the true 4 on >= 80% of the graphs; the selected cell's Err_A ranks within
# the best 20% of the grid (mean over graphs of (1 + #cells with a smaller Err_A) / 36 <= 0.2; the
# per-graph fraction within the best 20% is reported beside it).  The summary also reports what the
# other reading of A_simp (sensors_only flipped) would have selected on the same runs.
# Measured (seed 0, 2 CPU cores, 1233 s): true N selected on 20/20 graphs, all with zero Hamming error,
# mean Err_A rank 0.036 (PASS both); the full-A reading on the same runs: 17/20, mean rank 0.12.
name: fig3_18
seed: 0
trials: 20
data:
  n_nodes: 12
  edge_ratio: 2.0
  n_agents: 4
  n_observations: 4000
  white_noise: 0.0
  systematic_noise: 0.0
  speed: 1.0
inference:
  n_agents: null
  ln_ssl: null
  n_agents_grid: [2, 3, 4, 5, 6, 7]
  ln_ssl_grid: [-7, -6, -5, -4, -3, -2]
  K: 20
  max_iter: 50
  n_swap: 4
  sensors_only: true    # the library default; false = A_simp over the full A incl. the source/sink
targets:
  n_agents_correct_min: 0.8
  selected_err_a_rank_max: 0.2
