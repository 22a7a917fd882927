# Evidence for Fig. 4.4 beyond its 10000 observations (no thesis target): is the smallest consistent graph
# the true one (Lemma 2 / Corollary 1), and does the greedy find it?  The Fig. 4.4 graphs (10 nodes, 12 and
# 20 undirected connections, 4 agents, true N), 20 graphs, 10^4 to 2 x 10^5 observations; the greedy, the
# exact minimum cover (scipy milp) and the greedy less its redundant edges (ours).
name: fig4_4_long
seed: 0
trials: 20
data:
  n_nodes: 10
  n_agents: 4
inference:
  methods: [greedy, exact, greedy_prune]
  n_agents: true
sweep:
  data.n_edges: [12, 20]
  data.n_observations: [10000, 30000, 100000, 200000]
