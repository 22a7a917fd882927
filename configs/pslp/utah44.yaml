# Ch.6 on a real radio network: the Utah / Patwari et al. 2003 44-node campaign (shared/data/utah44),
# 4 corner anchors, the channel (P0, n, sigma, and the evidence's choice of shadowing variant) self-calibrated.
name: utah44
data:
  utah44: {path: ../shared/data/utah44, anchors: corners}
