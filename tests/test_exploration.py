"""Ch.5 topological mapping: worlds, delta, embedded isomorphism, strategies, hypothesis expansion, search."""

import json

import networkx as nx
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from sensorcal_jax.exploration import (
    BFET,
    BFT,
    LBE,
    EmbeddedGraph,
    WorldMatcher,
    beam_search,
    build_model,
    canonical_form,
    dart_digraph,
    doubling_search,
    dst_search,
    evaluate,
    explore,
    infer_map,
    is_isomorphic,
    load_world,
    make_strategy,
    mcnemar_worse_p,
    random_world,
    replays,
    rooted_code,
    run_search,
    save_world,
    unbounded_search,
)
from sensorcal_jax.exploration.hypotheses import expand, initial_model
from sensorcal_jax.sim.planar_graphs import delaunay_edges, random_planar_graph


# ---- planar generator -------------------------------------------------------------------------------
@pytest.mark.parametrize("n, ratio", [(10, 1.2), (10, 2.0), (30, 1.6), (50, 1.2), (3, 1.0)])
def test_random_planar_graph_is_a_connected_delaunay_subgraph(n, ratio):
    pos, e = random_planar_graph(n, edge_ratio=ratio, rng=np.random.default_rng(7))
    m = int(round(ratio * n))
    assert pos.shape == (n, 2) and e.shape == (m, 2)
    assert np.all(e[:, 0] < e[:, 1])
    assert len({tuple(x) for x in e.tolist()}) == m
    dt = {tuple(x) for x in delaunay_edges(pos).tolist()}
    assert {tuple(x) for x in e.tolist()} <= dt
    g = nx.Graph(e.tolist())
    g.add_nodes_from(range(n))
    assert nx.is_connected(g)
    w = EmbeddedGraph.from_positions(pos, e)
    assert w.genus() == 0  # straight-line drawing of a planar graph: planar rotation system
    pos2, e2 = random_planar_graph(n, edge_ratio=ratio, rng=np.random.default_rng(7))
    assert np.array_equal(pos, pos2) and np.array_equal(e, e2)


def test_random_planar_graph_rejects_bad_arguments():
    rng = np.random.default_rng(0)
    with pytest.raises(ValueError, match="n_edges"):
        random_planar_graph(10, 8, rng=rng)  # cannot be connected
    with pytest.raises(ValueError, match="planar maximum"):
        random_planar_graph(10, 25, rng=rng)
    with pytest.raises(ValueError, match="exactly one"):
        random_planar_graph(10, rng=rng)
    with pytest.raises(ValueError, match="rng"):
        random_planar_graph(10, edge_ratio=1.2)
    with pytest.raises(ValueError, match="edge_ratio"):
        random_planar_graph(10, edge_ratio=-1.0, rng=rng)


# ---- worlds -----------------------------------------------------------------------------------------------
SQUARE = {
    "nodes": {"a": [0, 0], "b": [1, 0], "c": [1, 1], "d": [0, 1]},
    "edges": [["a", "b"], ["b", "c"], ["c", "d"], ["d", "a"], ["a", "c"]],
}


def test_rotation_from_coordinates_is_counter_clockwise():
    w = EmbeddedGraph.from_positions([[0, 0], [1, 0], [0, 1], [-1, 0], [0, -1]], [[0, 1], [0, 2], [0, 3], [0, 4]])
    assert w.rotation[0] == (1, 2, 3, 4)
    assert w.delta(0, 0, 1) == (2, 0) and w.delta(0, 0, -1) == (4, 0) and w.delta(0, 2, 3) == (2, 0)


@pytest.mark.parametrize(
    "d, msg",
    [
        ({"nodes": {"a": [0, 0], "b": [1, 0], "c": [5, 5]}, "edges": [["a", "b"]]}, "not connected"),
        ({"nodes": {"a": [0, 0], "b": [1, 0]}, "edges": [["a", "b"], ["b", "a"]]}, "not simple"),
        ({"nodes": {"a": [0, 0], "b": [1, 0]}, "edges": [["a", "a"], ["a", "b"]]}, "not simple"),
        ({"nodes": {"a": [0, 0], "b": [1, 0], "c": [2, 0]}, "edges": [["a", "b"], ["a", "c"]]}, "same direction"),
        ({"nodes": {"a": [0, 0], "b": [0, 0]}, "edges": [["a", "b"]]}, "same position"),
        ({"nodes": {"a": [0, 0], "b": [1, 0]}, "edges": [["a", "z"]]}, "unknown node"),
        ({"nodes": {"a": [0, "x"], "b": [1, 0]}, "edges": [["a", "b"]]}, r"nodes\['a'\]"),
        ({"nodes": {"a": [0, 0], "b": [1, 0]}, "edges": [["a", "b"]], "rot": 1}, "unknown key"),
        ({"nodes": {"a": [0, 0]}}, "missing key 'edges'"),
    ],
)
def test_bad_worlds_are_refused(tmp_path, d, msg):
    p = tmp_path / "w.json"
    p.write_text(json.dumps(d))
    with pytest.raises(ValueError, match=msg):
        load_world(p)


def test_world_json_round_trip(tmp_path):
    p = tmp_path / "w.json"
    p.write_text(json.dumps(SQUARE))
    w = load_world(p)
    assert (w.n, w.m, w.genus()) == (4, 5, 0)
    save_world(tmp_path / "w2.json", w)
    w2 = load_world(tmp_path / "w2.json")
    assert w2.rotation == w.rotation and w2.labels == w.labels
    with pytest.raises(ValueError, match="does not exist"):
        load_world(tmp_path / "missing.json")


@settings(max_examples=30, deadline=None)
@given(seed=st.integers(0, 10_000), ratio=st.sampled_from([1.0, 1.3, 1.8]))
def test_delta_inverse_property(seed, ratio):
    """Thesis §2: if delta(v_i, e_li, r) = v_j and delta(v_j, e_ij, s) = v_k then delta(v_j, e_jk, -s) = v_i."""
    w = random_world(12, ratio, seed=seed)
    rng = np.random.default_rng(seed)
    for _ in range(50):
        v = int(rng.integers(w.n))
        ref = int(rng.integers(w.deg[v]))
        r, s = (int(x) for x in rng.integers(-5, 6, size=2))
        j, a = w.delta(v, ref, r)
        k, b = w.delta(j, a, s)
        assert w.rotation[j][a] == v and w.rotation[k][b] == j
        # at v_j with the edge to v_k as reference, -s leads back to v_i (entered by its edge to v_j)
        assert w.delta(j, w.rotation[j].index(k), -s) == (v, w.rotation[v].index(j))


# ---- embedded isomorphism ------------------------------------------------------------------------------------
def _random_rotation_system(rng, n, m):
    """A random connected simple graph with a random (generally non-planar) rotation system."""
    while True:
        g = nx.gnm_random_graph(n, m, seed=int(rng.integers(1 << 30)))
        if nx.is_connected(g):
            break
    rot = []
    for v in range(n):
        nb = list(g.neighbors(v))
        rng.shuffle(nb)
        rot.append(tuple(nb))
    return EmbeddedGraph.from_rotation(rot)


def _relabel_and_rotate(w, rng):
    """Random vertex relabelling, and each rotation re-started at a random slot (same rotation system)."""
    perm = rng.permutation(w.n)
    g = w.relabel(perm)
    rot = [r[k:] + r[:k] for r, k in zip(g.rotation, (int(rng.integers(len(r))) for r in g.rotation))]
    return EmbeddedGraph.from_rotation(rot)


def _nx_embedded_iso(a, b):
    em = nx.algorithms.isomorphism.categorical_edge_match("kind", None)
    return nx.is_isomorphic(dart_digraph(a), dart_digraph(b), edge_match=em)


@settings(max_examples=40, deadline=None)
@given(seed=st.integers(0, 100_000))
def test_isomorphism_on_random_relabellings_agrees_with_networkx(seed):
    rng = np.random.default_rng(seed)
    n = int(rng.integers(4, 10))
    m = int(rng.integers(n - 1, min(n * (n - 1) // 2, 2 * n) + 1))
    a = _random_rotation_system(rng, n, m)
    b = _relabel_and_rotate(a, rng)
    assert is_isomorphic(a, b)
    assert nx.is_isomorphic(a.to_networkx(), b.to_networkx())
    assert _nx_embedded_iso(a, b)
    assert canonical_form(a) == canonical_form(b)
    assert WorldMatcher(a).codes == WorldMatcher(b).codes
    # a local change of the embedding: swap two neighbours in one rotation (same abstract graph)
    v = next((v for v in range(n) if a.deg[v] >= 3), None)
    if v is not None:
        rot = [list(r) for r in b.rotation]
        vb = int(np.flatnonzero([len(r) >= 3 for r in rot])[0])
        rot[vb][0], rot[vb][1] = rot[vb][1], rot[vb][0]
        c = EmbeddedGraph.from_rotation(rot)
        assert nx.is_isomorphic(a.to_networkx(), c.to_networkx())
        expect = _nx_embedded_iso(a, c)
        assert is_isomorphic(a, c) == expect
        assert (canonical_form(a) == canonical_form(c)) == expect


@settings(max_examples=40, deadline=None)
@given(seed=st.integers(0, 100_000))
def test_isomorphism_between_unrelated_graphs_agrees_with_networkx(seed):
    rng = np.random.default_rng(seed)
    n = int(rng.integers(3, 7))
    m = int(rng.integers(n - 1, min(n * (n - 1) // 2, n + 3) + 1))
    a = _random_rotation_system(rng, n, m)
    b = _random_rotation_system(rng, n, m)
    expect = _nx_embedded_iso(a, b)
    assert is_isomorphic(a, b) == expect
    assert (canonical_form(a) == canonical_form(b)) == expect
    assert WorldMatcher(a).matches(b) == expect


def test_mirror_image_needs_reflection():
    # an asymmetric planar map: not isomorphic to its mirror image unless reflections are allowed
    w = random_world(9, 1.6, seed=4)
    mw = w.mirror()
    assert w.genus() == mw.genus() == 0
    assert _nx_embedded_iso(w, mw) is False
    assert is_isomorphic(w, mw) is False
    assert is_isomorphic(w, mw, reflection=True)
    assert is_isomorphic(w, w.relabel(np.random.default_rng(1).permutation(w.n)))


# ---- strategies --------------------------------------------------------------------------------------------
def _star_with_tails():
    # centre 0 with neighbours 1 (leaf), 2 (which continues to 3)
    return EmbeddedGraph.from_positions([[0, 0], [1, 0], [0, 1], [0, 2]], [[0, 1], [0, 2], [2, 3]])


def test_bft_levels():
    w = _star_with_tails()
    ex = explore(w, BFT(), rng=np.random.default_rng(0), until="steps", steps=10, start=(0, 0))
    # level 1: out along slot 0 (to 1) and back, out along slot 1 (to 2) and back;
    # level 2: to 1 (leaf: nothing beyond), back; to 2, on to 3, back to 2, back to 0
    assert ex.vertices == [0, 1, 0, 2, 0, 1, 0, 2, 3, 2, 0]
    assert ex.coverage_step == 8


def test_lbe_traces_faces_and_validates_p():
    # on a cycle LBE walks round and round; p is checked
    w = EmbeddedGraph.from_positions([[0, 0], [1, 0], [1, 1], [0, 1]], [[0, 1], [1, 2], [2, 3], [3, 0]])
    ex = explore(w, LBE(0.5), rng=np.random.default_rng(0), until="steps", steps=8, start=(0, 0))
    assert set(ex.actions) == {1} and ex.vertices[4] == ex.vertices[0] and ex.coverage_step == 4
    for p in (0.0, 1.0, 1.5, -0.1):
        with pytest.raises(ValueError, match="strategy.p"):
            LBE(p)
    with pytest.raises(ValueError, match="strategy.name"):
        make_strategy("dfs")


def test_bfet_ear_subexploration_finds_the_triangle():
    # a triangle with a tail: from the degree-3 vertex the first ear is the triangle
    w = EmbeddedGraph.from_positions([[0, 0], [1, 0], [0.5, 1], [-1, 0]], [[0, 1], [1, 2], [2, 0], [0, 3]])
    ex = explore(w, BFET(), rng=np.random.default_rng(0), until="steps", steps=30, start=(0, 0))
    # vertex 0 has rotation (1, 2, 3); ear from slot 0 turning +1: 0 -> 1 -> 2 -> 0 (k = 3, degree 3 reached)
    assert ex.vertices[:4] == [0, 1, 2, 0]
    # back 3 steps, then the opposite ear from slot -1 = 2 (vertex 3, degree 1): 0 -> 3 -> 0 -> 3 ...
    assert ex.vertices[4:7] == [2, 1, 0]
    assert ex.vertices[7] == 3


@pytest.mark.parametrize("name", ["bft", "bfet", "lbe"])
def test_strategies_reach_edge_coverage(name):
    for seed in range(5):
        w = random_world(10, 1.6, seed=seed)
        ex = explore(w, make_strategy(name), rng=np.random.default_rng(seed), max_steps=50_000)
        assert ex.coverage_step == ex.n_steps
        assert {w.edge_id(w.off[v] + a) for v, a in zip(ex.vertices[1:], ex.arrivals[1:])} == set(range(w.m))


# ---- hypotheses and search ---------------------------------------------------------------------------------
def _lift_world(w, rng):
    cross = {e: bool(rng.integers(2)) for e in w.edges()}
    rot = [
        tuple(u + w.n * (layer ^ cross[(min(u, v), max(u, v))]) for u in w.rotation[v])
        for layer in (0, 1)
        for v in range(w.n)
    ]
    # keep the component of vertex 0 (the lift may be disconnected)
    g = nx.Graph([(v, u) for v, r in enumerate(rot) for u in r])
    comp = sorted(nx.node_connected_component(g, 0))
    idx = {v: k for k, v in enumerate(comp)}
    return EmbeddedGraph.from_rotation([tuple(idx[u] for u in rot[v]) for v in comp]), comp


def _same_model(a, b):
    return a.alpha == b.alpha and a.deg == b.deg and a.cur == b.cur


@pytest.mark.parametrize(
    "name, ratio, seed",
    [("bft", 1.2, 0), ("bft", 1.4, 1), ("lbe", 1.2, 2), ("bfet", 1.2, 3), ("lbe", 1.4, 4), ("bft", 1.0, 5)],
)
def test_unbounded_tree_is_complete_and_sound(name, ratio, seed):
    """With unbounded N: the true map is kept, so is the map of a different world with the same trace (a 2-lift),
    every kept model reproduces the trace, and no two models are the same rooted map."""
    w = random_world(6, ratio, seed=seed)
    rng = np.random.default_rng(seed)
    ex = explore(w, make_strategy(name), rng=rng, max_steps=400)
    T = min(ex.n_steps, 25 if name == "lbe" else ex.n_steps)  # the full LBE tree explodes (10^6 models by move 400)
    deg, act = ex.degrees[: T + 1], ex.actions[:T]
    res = unbounded_search(deg, act, max_models=300_000, truth=ex.true_decisions()[:T])
    assert res.ok and res.true_lost_step is None
    models = res.models
    true_model = build_model(deg, act, ex.true_decisions()[:T])
    assert sum(_same_model(m, true_model) for m in models) == 1
    if T == ex.n_steps:  # covered: a kept model is the world
        assert any(WorldMatcher(w).matches(m) for m in models)
    assert all(replays(m, deg, act) for m in models)
    # no duplicates: a rooted map plus the trace fixes the walk, so distinct models have distinct rooted codes
    assert len({rooted_code(m, 0) for m in models}) == len(models)
    # the lifted world sees the same trace from the lifted start; its walked map is a kept model too
    lift, comp = _lift_world(w, np.random.default_rng(seed + 99))
    v0 = comp.index(ex.vertices[0]) if ex.vertices[0] in comp else comp.index(ex.vertices[0] + w.n)
    exl = (
        explore(
            lift, make_strategy(name), rng=np.random.default_rng(0), until="steps", steps=T, start=(v0, ex.arrivals[0])
        )
        if name != "lbe"
        else None
    )
    if exl is None:  # LBE draws its own choices: replay the same actions on the lift by hand
        v, a = v0, ex.arrivals[0]
        verts, arrs = [v], [a]
        for r in act:
            v, a = lift.delta(v, a, r)
            verts.append(v)
            arrs.append(a)
        from sensorcal_jax.exploration.strategies import Exploration

        exl = Exploration(lift, None, [lift.deg[x] for x in verts], list(act), verts, arrs, None, None)
    assert exl.degrees == deg and exl.actions == act
    lifted_model = build_model(deg, act, exl.true_decisions())
    assert sum(_same_model(m, lifted_model) for m in models) == 1


def test_expand_enumerates_old_and_new():
    # at a degree-3 vertex, leave by slot 1; the trace so far: start (deg 3) -> deg 3 -> deg 3
    m = initial_model(3)
    (m1,) = expand(m, 0, 3)  # first move: necessarily a new vertex
    assert m1.nv == 2 and m1.nd == 4
    kids = expand(m1, 1, 3)  # vertex 0 is a neighbour already (simple graph): only new
    assert [k.nv for k in kids] == [3]
    kids2 = expand(kids[0], 1, 3)  # vertex 0 (2 dangling slots) is now a candidate, or new
    assert sorted(k.key for k in kids2) == [(3, 3), (3, 3), (4, 6)]  # 12 slots - 2 x 3 edges
    assert all(replays(k, [3, 3, 3, 3], [0, 1, 1]) for k in kids2)
    assert expand(kids2[0], 0, 2) == []  # going back along a known edge must see degree 3


def test_beam_keeps_the_n_simplest_and_equals_unbounded_when_wide():
    w = random_world(8, 1.5, seed=11)
    ex = explore(w, BFT(), rng=np.random.default_rng(1))
    un = unbounded_search(*ex.trace)
    wide = beam_search(*ex.trace, 10**9)
    assert [(m.alpha, m.cur) for m in wide.models] == [(m.alpha, m.cur) for m in un.models]
    keys = [m.key for m in un.models]
    assert keys == sorted(keys)
    b = beam_search(*ex.trace, 5)
    assert len(b.models) <= 5 and b.max_models <= 5
    assert all(replays(m, *ex.trace) for m in b.models)
    # after the first move that branches beyond N, the beam holds the N best keys of the full level
    t = next(t for t, k in enumerate(un.n_models) if k > 5)
    un_t = unbounded_search(ex.degrees[: t + 1], ex.actions[:t])
    b_t = beam_search(ex.degrees[: t + 1], ex.actions[:t], 5)
    assert [m.key for m in b_t.models] == [m.key for m in un_t.models[:5]]


def test_dst_threshold():
    w = random_world(10, 1.4, seed=5)
    ex = explore(w, BFT(), rng=np.random.default_rng(5))
    res = dst_search(*ex.trace, 1.05, 2)
    inc = [m.nv for m in res.models if m.nd > 0]
    s = min(inc) if inc else min(m.nv for m in res.models)
    assert all(m.nv <= 1.05 * s + 2 for m in res.models)
    assert dst_search(*ex.trace, 1.05, 2, max_models=2).aborted_step is not None
    with pytest.raises(ValueError, match="gamma"):
        dst_search(*ex.trace, 0.5, 2)


def test_doubling_finds_the_smallest_power_of_two():
    w = random_world(10, 1.6, seed=2)
    ex = explore(w, BFT(), rng=np.random.default_rng(2))
    m = WorldMatcher(w)

    def solved(r):
        return evaluate(r.models, m)[1] is not None

    res, att = doubling_search(*ex.trace, solved, n_max=4096)
    ns = [a["n"] for a in att]
    assert ns == [2**k for k in range(len(ns))]
    assert all(not a["solved"] for a in att[:-1])
    if att[-1]["solved"]:
        assert solved(beam_search(*ex.trace, att[-1]["n"])) and (
            len(ns) == 1 or not solved(beam_search(*ex.trace, att[-1]["n"] // 2))
        )


def test_run_search_doubling_is_the_doubling_search():
    """One dispatch: run_search(method='doubling') and infer_map(method='doubling') give doubling_search's
    attempts and final models on the same trace; runtime_s sums the attempts."""
    w = random_world(10, 1.6, seed=2)
    ex = explore(w, BFT(), rng=np.random.default_rng(2))
    m = WorldMatcher(w)
    solved = lambda r: evaluate(r.models, m)[1] is not None
    ref, att = doubling_search(*ex.trace, solved, n_max=4096)
    res = run_search(*ex.trace, "doubling", solved=solved, n_max=4096)
    strip = lambda a: [{k: v for k, v in x.items() if k != "runtime_s"} for x in a]
    assert strip(res.extra["doubling_attempts"]) == strip(att) and len(att) > 1
    assert [x.alpha for x in res.models] == [x.alpha for x in ref.models]
    assert res.runtime_s == pytest.approx(sum(a["runtime_s"] for a in res.extra["doubling_attempts"]))
    assert res.extra["n_used"] == (att[-1]["n"] if att[-1]["solved"] else None)
    mr = infer_map(w, BFT(), method="doubling", n_max=4096, rng=np.random.default_rng(2))
    assert strip(mr.summary()["doubling_attempts"]) == strip(att) and mr.solved == att[-1]["solved"]
    with pytest.raises(ValueError, match="solved"):
        run_search(*ex.trace, "doubling")
    with pytest.raises(ValueError, match="n_start"):
        run_search(*ex.trace, "doubling", solved=solved, n_start=8, n_max=4)


def test_mcnemar_worse_p_is_the_binomial_tail():
    from math import comb

    for b, c in [(0, 0), (4, 3), (3, 4), (0, 8), (8, 0), (5, 1), (12, 30)]:
        n = b + c
        want = 1.0 if n == 0 else sum(comb(n, k) for k in range(b, n + 1)) / 2**n
        assert mcnemar_worse_p(b, c) == pytest.approx(want, rel=1e-12), (b, c)
    assert mcnemar_worse_p(8, 0) < 0.05 <= mcnemar_worse_p(5, 1)
    with pytest.raises(ValueError, match="b must be"):
        mcnemar_worse_p(-1, 2)
    with pytest.raises(ValueError, match="c must be"):
        mcnemar_worse_p(1, 2.5)


def test_infer_map_result_object(tmp_path):
    w = random_world(10, 1.2, seed=0)
    res = infer_map(w, "lbe", p=0.99, n=50, seed=0)
    s = res.summary()
    assert s["coverage_step"] == s["n_steps"] and s["max_models"] <= 50
    assert s["solved"] == (s["true_rank"] is not None)
    # the success test and the truth bookkeeping agree: the true correspondence kept <=> solved here
    assert res.solved == (res.search.true_lost_step is None)
    if res.solved:
        assert res.hypotheses()[res.true_position]["isomorphic_to_world"]
        assert res.hypotheses()[res.true_position]["n_wrong_edges"] == 0
    res.to_json(tmp_path / "h.json")
    d = json.loads((tmp_path / "h.json").read_text())
    assert len(d["hypotheses"]) == len(res.models) and d["summary"]["solved"] == res.solved
    res.plot(tmp_path / "top.png", top=3)
    assert (tmp_path / "top.png").stat().st_size > 1000
    with pytest.raises(ValueError, match="seed"):
        infer_map(w, "bft")
    with pytest.raises(ValueError, match="search.method"):
        infer_map(w, "bft", method="astar", seed=0)


def _model_genus(m):
    """Independent genus of a partial model: delete the dangling stubs (genus unchanged), Euler's formula."""
    rot = [tuple(x for x in r if x is not None) for r in m.rotation()]
    if sum(map(len, rot)) == 0:
        return 0
    return EmbeddedGraph.from_rotation(rot).genus()


def test_planar_option_keeps_exactly_the_planar_models():
    n_nonplanar = 0
    for name, seed, T in [("bft", 0, 24), ("bfet", 1, 24), ("lbe", 2, 12), ("bft", 3, 24), ("bfet", 5, 24)]:
        w = random_world(7, 1.5, seed=seed)
        ex = explore(w, make_strategy(name), rng=np.random.default_rng(seed), max_steps=300)
        T = min(ex.n_steps, T)
        deg, act = ex.degrees[: T + 1], ex.actions[:T]
        full = unbounded_search(deg, act, max_models=500_000)
        # the true model is planar: the truth bookkeeping raises if the planar search fails to generate it
        pl = unbounded_search(deg, act, max_models=500_000, planar=True, truth=ex.true_decisions()[:T])
        assert pl.ok and pl.true_lost_step is None
        expect = {rooted_code(m, 0) for m in full.models if _model_genus(m) == 0}
        assert {rooted_code(m, 0) for m in pl.models} == expect
        n_nonplanar += len(full.models) - len(expect)
    assert n_nonplanar > 0


def test_unranked_tree_is_the_same_set_in_generation_order():
    w = random_world(8, 1.5, seed=11)
    ex = explore(w, BFT(), rng=np.random.default_rng(1))
    a = unbounded_search(*ex.trace)
    b = unbounded_search(*ex.trace, ranked=False)
    assert a.ok and len(a.models) > 10 and max(a.n_models) > 50
    assert [m.key for m in b.models] != sorted(m.key for m in b.models)  # generation order is not rank order
    assert sorted(m.alpha for m in a.models) == sorted(m.alpha for m in b.models)
    assert [m.key for m in a.models] == sorted(m.key for m in b.models)


def test_rooted_code_against_a_short_or_long_target_is_false_not_an_error():
    """Matching stops at the end of ``target`` (a shorter code) and at a code that ends early (a longer one)."""
    from sensorcal_jax.exploration.isomorphism import rooted_code

    w = random_world(8, edge_ratio=1.4, seed=3)
    code = rooted_code(w, 0)
    assert rooted_code(w, 0, code) is True
    assert rooted_code(w, 0, code[:-1]) is False
    assert rooted_code(w, 0, code[: len(code) // 2]) is False
    assert rooted_code(w, 0, code + (0,)) is False
