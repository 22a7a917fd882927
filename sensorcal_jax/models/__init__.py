"""Models: ``measurement`` (range measurement kinds, JAX-free), ``range`` (the Ch.6 network-pose
log density), ``ownership`` (the Ch.3 traffic model).  Import the submodule you need."""
