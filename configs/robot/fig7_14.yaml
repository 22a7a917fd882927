# Fig. 7.14: PSRF against computational effort for the four MCMC variants (odometry blocking x
# Rao-Blackwellization), 4-sensor networks, 12-step paths, 4 restarts (thesis §5.3).  The thesis names no noise
# level for this figure: moderate (Table 7.1), the level of its other Ch.7 experiments; its relative-pose
# sightings.  Sampler: the thesis' (block_moves = 0, forced by the driver), library defaults for tuning (10
# windows x 5 sweeps), burn-in (20 sweeps), over-dispersed starts (2x Laplace) and threshold (PSRF 1.2); the
# stop rule is checked every 10 draws (fine granularity: 120-160 proposals per check), at most 3000 draws.
# Cost = proposals per restart at the first check below 1.2, tuning and burn-in included (censored at 3000
# draws).  Target: median(blocked + RB) <= 1/3 median(single-component, no RB).
# Chosen before any result was looked at: trials from the timing only (~37 s per trial of 4 variants after
# compilation, on 2 shared cores).
trials: 10
seed: 0
variants: [blocked_rb, blocked, single_rb, single]
data:
  simulate: {n_sensors: 4, n_steps: 12, noise: moderate, kind: relative_pose}
algorithm: {n_restarts: 4, chunk_draws: 10, max_draws: 3000}
output: {plots: true, full_traces: true, trace_trial: 0}
targets: {ratio_max: 0.3333333333}
