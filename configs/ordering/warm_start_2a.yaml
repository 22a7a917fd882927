# The Ch.8 §2 warm start where the ordering estimate is near right (2 agents; warm_start_2a_sets.yaml):
# does it save MCEM iterations there?  Measured, no target.
name: warm_start_2a
warm_start:
  level_one_config: configs/ordering/warm_start_2a_sets.yaml
