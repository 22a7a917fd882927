# Ch.6 RSS, the sampler checked on its own model: 20 simulated 44-node networks like Utah44 (14 m x 13 m,
# 4 corner anchors, n 2.4, sigma 5.4 dB, rho 0.6), the same default settings as utah44.yaml.
name: rss_sim
trials: 20
data:
  rss_sim: {n_nodes: 44}
targets:
  - {name: rmse_over_crlb, metric: rmse_over_crlb, max: 1.1}
  - {name: coverage_90, metric: coverage_90, between: [0.88, 0.92]}
