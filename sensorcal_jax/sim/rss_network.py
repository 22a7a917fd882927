"""RSS network simulator (thesis Ch.6; Patwari et al. 2003, log-normal shadowing).

Reading k of the directed link i -> j (transmitter i, receiver j), in dB::

    y_k = P0 + t_i + r_j - 10 n log10(d_ij / 1 m) + sqrt(lambda_ij) (S_ij + e_k)

- ``S_ij = S_ji`` ~ N(0, rho sigma^2): shadowing shared by every reading of the undirected pair (both
  directions and all repeats);
- ``e_k`` ~ N(0, (1 - rho) sigma^2): per-reading noise, so a reading's total sd is sigma and two readings of
  the same pair (either direction) have correlation rho;
- ``t_i``, ``r_j``: the radios' transmit and receive gain offsets (``gain_sd``, 0 by default);
- heavy tails (``nu``): lambda_ij ~ InvGamma(nu/2, nu/2) per undirected pair scales the pair's whole residual
  vector (a multivariate Student-t with nu degrees of freedom per pair; sigma is then its scale, and the
  readings' variance is sigma^2 nu / (nu - 2) for nu > 2).

On the real Utah44 network the channel fitted on the true positions is about n = 2.4, sigma = 5.4 dB,
rho = 0.6 (the defaults).  :func:`sample_rss` is the arrays-level sampler; :func:`simulate_rss_network` places
a network and returns an ``RSSProblem`` with its truth.
"""

from __future__ import annotations

import numpy as np

from ..io.rss import RSSProblem

__all__ = ["simulate_rss_network", "sample_rss", "place_nodes"]


def _pair_keys(tx, rx, n_nodes):
    """Undirected pair index per reading: (inverse into the unique pairs, number of pairs)."""
    lo, hi = np.minimum(tx, rx), np.maximum(tx, rx)
    _, inv = np.unique(lo * n_nodes + hi, return_inverse=True)
    return inv, int(inv.max()) + 1 if inv.size else 0


def _gain(g, n_nodes, what):
    if g is None:
        return np.zeros(n_nodes)
    g = np.asarray(g, float)
    if g.ndim == 0:
        return np.full(n_nodes, float(g))
    if g.shape != (n_nodes,):
        raise ValueError(f"{what} must be a scalar or ({n_nodes},), got shape {g.shape}")
    return g


def sample_rss(rng, positions, tx, rx, p0, n, sigma_db, rho, gain_t=None, gain_r=None, nu=None):
    """Readings (M,) in dB of the directed links ``tx[k] -> rx[k]`` (repeats: the same link listed again) under
    the module's channel; ``positions`` (N, 2) in metres, ``gain_t``/``gain_r`` per-node offsets (scalar,
    (N,) or None = 0), ``nu`` None (Gaussian) or the Student-t degrees of freedom per pair.  The random draws
    do not depend on the gains, so the same ``rng`` state with and without gains differs by t_i + r_j exactly."""
    rng = np.random.default_rng(rng)
    pos = np.asarray(positions, float)
    tx, rx = np.asarray(tx, np.int64), np.asarray(rx, np.int64)
    n_nodes = pos.shape[0]
    if pos.ndim != 2 or pos.shape[1] != 2:
        raise ValueError(f"positions must be (N, 2), got shape {pos.shape}")
    if tx.shape != rx.shape or tx.ndim != 1:
        raise ValueError(f"tx and rx must be 1-D of one length, got {tx.shape} and {rx.shape}")
    if tx.size and (min(tx.min(), rx.min()) < 0 or max(tx.max(), rx.max()) >= n_nodes):
        raise ValueError(f"tx/rx must index the {n_nodes} nodes")
    if not (0.0 <= rho <= 1.0) or sigma_db < 0:
        raise ValueError(f"need 0 <= rho <= 1 and sigma_db >= 0, got rho={rho}, sigma_db={sigma_db}")
    if nu is not None and not nu > 0:
        raise ValueError(f"nu must be None or > 0, got {nu}")
    d = np.linalg.norm(pos[tx] - pos[rx], axis=1)
    if np.any(d <= 0):
        raise ValueError("a link joins two nodes at the same position (d = 0): the path loss is undefined")
    inv, n_pairs = _pair_keys(tx, rx, n_nodes)
    shadow = rng.normal(0.0, np.sqrt(rho) * sigma_db, n_pairs)
    noise = rng.normal(0.0, np.sqrt(1.0 - rho) * sigma_db, tx.size)
    resid = shadow[inv] + noise
    if nu is not None:
        lam = 1.0 / rng.gamma(nu / 2.0, 2.0 / nu, n_pairs)  # InvGamma(nu/2, rate nu/2)
        resid = np.sqrt(lam)[inv] * resid
    gt, gr = _gain(gain_t, n_nodes, "gain_t"), _gain(gain_r, n_nodes, "gain_r")
    return p0 + gt[tx] + gr[rx] - 10.0 * n * np.log10(d) + resid


def place_nodes(rng, n_points, area, fixed=None, min_separation=0.0, max_tries=100_000):
    """``n_points`` positions uniform over [0, W] x [0, H] (``area`` = (W, H)), each at least ``min_separation``
    from the others and from ``fixed`` (K, 2), by rejection; raises when the area is too crowded."""
    w, h = area
    placed = [np.asarray(p, float) for p in (np.zeros((0, 2)) if fixed is None else fixed)]
    out, tries = [], 0
    while len(out) < n_points:
        tries += 1
        if tries > max_tries:
            raise ValueError(
                f"placed {len(out)} of {n_points} nodes in {max_tries} tries: min_separation {min_separation} "
                f"is too large for an area {w} x {h}"
            )
        p = rng.uniform((0.0, 0.0), (w, h))
        if placed and min_separation > 0 and np.min(np.linalg.norm(np.array(placed) - p, axis=1)) < min_separation:
            continue
        placed.append(p)
        out.append(p)
    return np.array(out).reshape(-1, 2)


def _layout(rng, n_nodes, area, anchors, min_separation):
    """(positions (N, 2), anchor mask (N,)): corners = nodes 0..3 on the area's corners; k = k random nodes."""
    w, h = area
    mask = np.zeros(n_nodes, bool)
    if isinstance(anchors, str):
        if anchors != "corners":
            raise ValueError(f'anchors must be "corners" or an integer >= 3, got {anchors!r}')
        if n_nodes < 5:
            raise ValueError(f"corner anchors need at least 5 nodes (4 anchors, 1 unknown), got {n_nodes}")
        corners = np.array([[0.0, 0.0], [w, 0.0], [w, h], [0.0, h]])
        pos = np.vstack([corners, place_nodes(rng, n_nodes - 4, area, corners, min_separation)])
        mask[:4] = True
        return pos, mask
    if isinstance(anchors, bool) or not isinstance(anchors, (int, np.integer)) or not 3 <= anchors < n_nodes:
        raise ValueError(f'anchors must be "corners" or an integer k with 3 <= k < n_nodes, got {anchors!r}')
    pos = place_nodes(rng, n_nodes, area, None, min_separation)
    mask[rng.choice(n_nodes, int(anchors), replace=False)] = True
    return pos, mask


def _links(pos, sensing_range, repeats):
    """Directed links (tx, rx) of every ordered pair within ``sensing_range`` (None = all), each ``repeats``
    times, sorted by (tx, rx)."""
    n_nodes = pos.shape[0]
    i, j = np.nonzero(~np.eye(n_nodes, dtype=bool))
    if sensing_range is not None:
        keep = np.linalg.norm(pos[i] - pos[j], axis=1) <= float(sensing_range)
        i, j = i[keep], j[keep]
    return np.repeat(i, repeats), np.repeat(j, repeats)


def simulate_rss_network(
    seed: int = 0,
    n_nodes: int = 44,
    area=(14.0, 13.0),
    anchors="corners",
    p0: float = -37.0,
    n: float = 2.4,
    sigma_db: float = 5.4,
    rho: float = 0.6,
    gain_sd: float = 0.0,
    nu=None,
    repeats: int = 1,
    sensing_range=None,
    min_separation: float = 0.5,
) -> RSSProblem:
    """A simulated RSS network as an ``RSSProblem`` with its truth.

    The nodes are uniform over the W x H ``area`` (rejection keeps them ``min_separation`` apart);
    ``anchors="corners"``: 4 anchors (nodes 0..3) exactly on the area's corners, the rest uniform; an integer
    k >= 3: k nodes drawn at random are the anchors.  Every ordered pair within ``sensing_range`` (None = all)
    is a directed link read ``repeats`` times; the readings follow :func:`sample_rss` with per-node gain offsets
    t_i, r_j ~ N(0, gain_sd^2).  Seeded and deterministic.
    """
    if int(repeats) != repeats or repeats < 1:
        raise ValueError(f"repeats must be an integer >= 1, got {repeats!r}")
    area = (float(area[0]), float(area[1]))
    if min(area) <= 0:
        raise ValueError(f"area must be (W, H) with W, H > 0, got {area}")
    rng = np.random.default_rng(seed)
    pos, mask = _layout(rng, int(n_nodes), area, anchors, float(min_separation))
    gain_t = rng.normal(0.0, gain_sd, pos.shape[0]) if gain_sd > 0 else None
    gain_r = rng.normal(0.0, gain_sd, pos.shape[0]) if gain_sd > 0 else None
    tx, rx = _links(pos, sensing_range, int(repeats))
    y = sample_rss(rng, pos, tx, rx, p0, n, sigma_db, rho, gain_t, gain_r, nu)
    anchor_pos = np.where(mask[:, None], pos, np.nan)
    names = tuple(f"n{k:0{len(str(pos.shape[0] - 1))}d}" for k in range(pos.shape[0]))
    source = (
        f"simulate_rss_network(seed={seed}, n_nodes={n_nodes}, area={area}, anchors={anchors!r}, p0={p0}, n={n}, "
        f"sigma_db={sigma_db}, rho={rho}, gain_sd={gain_sd}, nu={nu}, repeats={repeats}, "
        f"sensing_range={sensing_range}, min_separation={min_separation})"
    )
    return RSSProblem.from_arrays(
        names,
        tx,
        rx,
        y,
        mask,
        anchor_pos,
        truth=pos,
        area=np.array([[0.0, 0.0], [area[0], area[1]]]),
        source=source,
    )
