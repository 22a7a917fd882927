"""Plain-Python references of the Ch.4 kernels in ``ordering`` (loops over windows and sets; tests only)."""

from __future__ import annotations

import itertools

__all__ = ["reference_lists", "reference_tally", "reference_greedy", "reference_exact"]


def reference_lists(seq, n_agents: int, n_sensors: int, self_loops: bool = False) -> list[frozenset]:
    """One frozenset of edge ids ``i * V + j`` per full window, empty ones dropped, in window order."""
    seq = [int(x) for x in seq]
    W = n_agents + 1
    out = []
    for t in range(len(seq) - W + 1):
        w = seq[t : t + W]
        s = {w[a] * n_sensors + w[b] for a in range(W) for b in range(a + 1, W) if self_loops or w[a] != w[b]}
        if s:
            out.append(frozenset(s))
    return out


def reference_tally(lists, n_sensors: int) -> list[list[int]]:
    t = [[0] * n_sensors for _ in range(n_sensors)]
    for s in lists:
        for e in s:
            t[e // n_sensors][e % n_sensors] += 1
    return t


def reference_greedy(lists) -> list[int]:
    """§3.1 literally: take the edge in the most unexplained lists (ties: the smallest id) until none is left."""
    unexplained = list(lists)
    chosen = []
    while unexplained:
        count: dict[int, int] = {}
        for s in unexplained:
            for e in s:
                count[e] = count.get(e, 0) + 1
        best = max(count.values())
        e = min(k for k, v in count.items() if v == best)
        chosen.append(e)
        unexplained = [s for s in unexplained if e not in s]
    return chosen


def reference_exact(lists) -> int:
    """The size of a minimum cover, by exhaustive search over edge subsets (tiny instances only)."""
    sets = list(set(lists))
    universe = sorted(set().union(*sets)) if sets else []
    for k in range(len(universe) + 1):
        for comb in itertools.combinations(universe, k):
            c = set(comb)
            if all(s & c for s in sets):
                return k
    raise AssertionError("unreachable: the universe covers every list")
