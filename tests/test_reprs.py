"""Result objects print as one short line (issue 15 item 8), not every array."""

import numpy as np

from sensorcal_jax.localization.robot.ekf import ekf_localize
from sensorcal_jax.localization.robot.rbpf import rbpf_localize
from sensorcal_jax.sim.robot import simulate_robot
from sensorcal_jax.sim.traffic import graph_from_undirected, simulate_traffic
from sensorcal_jax.topology.baselines import ellis_topology, mpz_transition_matrix


def _short(obj, name):
    r = repr(obj)
    assert r.startswith(name + "(") and "\n" not in r and len(r) < 200 and "array" not in r, r


def test_filter_results():
    # tests/test_figures.py's robot log: the EKF programs compiled once serve both (about 2.5 s of CPU)
    log = simulate_robot(n_sensors=3, n_steps=6, noise="moderate", kind="relative_pose", seed=0)
    _short(ekf_localize(log), "EKFResult")
    _short(rbpf_localize(log, n_particles=20, seed=0), "RBPFResult")


def test_topology_baselines():
    pos = np.array([[0, 0], [30, 0], [30, 30], [0, 30]], float)
    g = graph_from_undirected(pos, [(0, 1), (1, 2), (2, 3), (3, 0)])
    tr = simulate_traffic(g, n_agents=2, n_observations=200, rng=0)
    _short(ellis_topology(tr), "EllisResult")
    _short(mpz_transition_matrix(tr, 2), "MPZResult")
