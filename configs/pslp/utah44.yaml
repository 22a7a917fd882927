# Ch.6 on a real radio network: the Utah / Patwari et al. 2003 44-node campaign (shared/data/utah44),
# 4 corner anchors, the channel (P0, n, sigma, and the evidence's choice of shadowing variant) self-calibrated.
# The targets are issue 24's; nothing here is tuned on the truth.
name: utah44
data:
  utah44: {path: ../shared/data/utah44, anchors: corners}
targets:
  - {name: rmse_at_most_ml_peer, metric: rmse, max: {metric: peers.ml.rmse}}
  - {name: coverage_90, metric: coverage_90, between: [0.80, 0.97]}
  - {name: channel_n_covers_oracle, metric: channel_covers_oracle.n, equals: true}
  - {name: channel_sigma_covers_oracle, metric: channel_covers_oracle.sigma, equals: true}
  - {name: under_2_minutes, metric: wall_time_s, max: 120}
