"""Wall time per sweep against network size at fixed density: the sequential single-site sweep
beside the coloured (class-parallel) one, on the same networks (issue 16, target 3).

    python -m experiments.bench_scale [--sizes 250 1000 4000 10000] [--particles 20] [--out DIR]

Networks: ``n`` nodes at the issue's density (200 per 200 x 200, so the area side is
200 sqrt(n / 200)), 2% anchors on a grid (cell centres), sensors uniform, every pair within
the sensing range 50 measured both ways (directional, r ~ N(d, d), the thesis' noise; a
negative draw is reflected to |r| here instead of censored, so no censored terms: timing
only), built from a cKDTree into the model's padded neighbour lists (``RangeData``) without
an N x N matrix.  Chains (particles) start at the truth + N(0, 1).

Timed, per size, on the same data, chains and per-site scales (1.0):
* ``sequential``: ``mcmc.build_sweep`` (random site order, the PSLP default), one proposal per
  free sensor per sweep, a ``lax.scan`` over the N sites;
* ``coloured``: ``mcmc.coloured.build_coloured_sweep`` (classes from ``colour_classes`` of the
  reading graph, largest_first; random class order), one proposal per free sensor per sweep,
  a ``lax.scan`` over the colours.
Both with the PSLP proposal mixture (rotation, reflection, trilateration 10% each):
``ring_proposal`` (move type per site step) and ``ring_moves`` (the same mixture, move type per
colour class, one ``lax.switch`` branch per step).  Every timed
call is AOT-compiled first and ends in ``block_until_ready``; the two are timed interleaved
(seq, col, seq, col, ...) so load from other processes on the shared machine hits both, and the
median of the repeats is reported, with their ratio measured in the same run.

NumPy reference (``--numpy-size``, default 250): the plain NumPy kernel
(``localization.range.reference.NumpyRangeKernel``, dense, one chain) replaying the coloured sweep
site by site from the same random numbers (the loop tests/test_coloured.py checks), timed per
chain-sweep beside the JAX kernels' time per sweep / particles.

Writes ``DIR/bench_scale.json`` and ``DIR/bench_scale.png``.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import platform
import sys
import time

import numpy as np

from sensorcal_jax.figstyle import legend_right, save_figure

DENSITY = 200 / 200.0**2
RANGE = 50.0


def network(seed: int, n: int, anchor_fraction: float = 0.02, sensing_range: float = RANGE):
    """Positions, anchors and directional readings of one network, as pair lists (no N x N)."""
    from scipy.spatial import cKDTree

    rng = np.random.default_rng(seed)
    side = 200.0 * math.sqrt(n / 200.0)
    n_a = max(3, int(round(anchor_fraction * n)))
    g = int(math.ceil(math.sqrt(n_a)))
    cells = (np.arange(g) + 0.5) * side / g
    grid = np.stack(np.meshgrid(cells, cells, indexing="ij"), -1).reshape(-1, 2)
    anchors = grid[np.round(np.linspace(0, len(grid) - 1, n_a)).astype(int)]
    pos = np.vstack([anchors, rng.uniform(0, side, (n - n_a, 2))])
    pairs = cKDTree(pos).query_pairs(sensing_range, output_type="ndarray")
    d = np.linalg.norm(pos[pairs[:, 0]] - pos[pairs[:, 1]], axis=1)
    r = np.abs(d[:, None] + np.sqrt(d)[:, None] * rng.normal(size=(len(d), 2)))  # r_ij, r_ji
    return dict(positions=pos, n_anchors=n_a, side=side, pairs=pairs, readings=r)


def range_data(net):
    """``RangeData`` of a network from its pair lists (O(readings))."""
    import jax.numpy as jnp

    from sensorcal_jax.models.range import RangeData

    pos, pairs, r = net["positions"], net["pairs"], net["readings"]
    n = len(pos)
    rbar = r.mean(1)
    q = ((r - rbar[:, None]) ** 2).sum(1)
    rows = np.concatenate([pairs[:, 0], pairs[:, 1]])
    cols = np.concatenate([pairs[:, 1], pairs[:, 0]])
    stats = np.concatenate([np.stack([rbar, q], 1)] * 2)
    order = np.lexsort((cols, rows))
    rows, cols, stats = rows[order], cols[order], stats[order]
    deg = np.bincount(rows, minlength=n)
    k = int(max(deg.max(), 1))
    slot = np.arange(len(rows)) - np.repeat(np.cumsum(deg) - deg, deg)
    nbr = np.tile(np.arange(n)[:, None], (1, k))
    nbr[rows, slot] = cols
    w, rb, qq = np.zeros((n, k)), np.zeros((n, k)), np.zeros((n, k))
    w[rows, slot] = 2.0
    rb[rows, slot] = stats[:, 0]
    qq[rows, slot] = stats[:, 1]
    fixed = np.zeros(n, bool)
    fixed[: net["n_anchors"]] = True
    lower = np.where(fixed[:, None], pos, 0.0)
    upper = np.where(fixed[:, None], pos, net["side"])
    f = jnp.float32
    z = jnp.zeros((n, k), f)
    return RangeData(
        nbr=jnp.asarray(nbr, jnp.int32),
        w=jnp.asarray(w, f),
        rbar=jnp.asarray(rb, f),
        q=jnp.asarray(qq, f),
        lsum=z,
        neg=z,
        cnbr=jnp.asarray(np.arange(n)[:, None], jnp.int32),
        ccount=jnp.zeros((n, 1), f),
        lower=jnp.asarray(lower, f),
        upper=jnp.asarray(upper, f),
        coord_mask=jnp.ones((n, 2), f),
        fixed=jnp.asarray(fixed),
        max_range=jnp.asarray(np.inf, f),
        neg_width=jnp.asarray(1.0, f),
    )


def _kernels(data, model, classes, free):
    """Jitted runs of n sequential / coloured sweeps: f(key, state, n) -> state (n traced: one compile)."""
    import jax

    from sensorcal_jax.localization.range.proposals import ring_moves, ring_proposal
    from sensorcal_jax.mcmc.coloured import build_coloured_sweep
    from sensorcal_jax.mcmc.single_site import build_sweep
    from sensorcal_jax.models.range import local_delta

    terms = (False, False)
    delta = lambda x, i, new: local_delta(model, data, x, i, new, None, terms)
    prop = ring_proposal(data, None, 0.1, 0.1, 0.1, model)
    seq = build_sweep(delta, order="random", proposal=prop)
    col = build_coloured_sweep(delta, order="shuffle", proposal=ring_moves(data, None, 0.1, 0.1, 0.1, model))
    n = data.nbr.shape[0]
    scales = jax.numpy.ones((n, 1), jax.numpy.float32)

    def runner(sweep, sites):
        def run(key, state, n_sweeps):
            body = lambda t, st: sweep(jax.random.fold_in(key, t), st, scales, sites, data.coord_mask)[0]
            return jax.lax.fori_loop(0, n_sweeps, body, state)

        return jax.jit(run)

    return runner(seq, jax.numpy.asarray(free, jax.numpy.int32)), runner(col, jax.numpy.asarray(classes))


def time_size(n, particles, seed, repeats, target_s, log):
    import jax
    import jax.numpy as jnp

    from sensorcal_jax.mcmc.coloured import colour_classes
    from sensorcal_jax.mcmc.single_site import SingleSiteState
    from sensorcal_jax.models.range import MeasurementModel, logdensity

    t0 = time.perf_counter()
    net = network(seed, n)
    data = range_data(net)
    build_s = time.perf_counter() - t0
    free = np.arange(net["n_anchors"], n)
    t0 = time.perf_counter()
    classes = colour_classes(np.asarray(data.nbr), free)
    colour_s = time.perf_counter() - t0
    model = MeasurementModel("gaussian_sqrt")
    rng = np.random.default_rng(seed + 1)
    x0 = np.repeat(net["positions"][:, :, None], particles, 2)
    x0[free] += rng.normal(0, 1.0, (len(free), 2, particles))
    x0 = np.clip(x0, np.asarray(data.lower)[..., None], np.asarray(data.upper)[..., None])
    pos = jnp.asarray(x0, jnp.float32)
    state = SingleSiteState(pos, logdensity(model, data, pos, None, (False, False)))
    kern = dict(zip(("sequential", "coloured"), _kernels(data, model, classes, free)))
    comp, probe = {}, {}
    for name, f in kern.items():
        t = time.perf_counter()
        comp[name] = f.lower(jax.random.key(0), state, 1).compile()
        comp[name + "_compile_s"] = time.perf_counter() - t
        comp[name](jax.random.key(0), state, 1).position.block_until_ready()
        t = time.perf_counter()
        comp[name](jax.random.key(1), state, 1).position.block_until_ready()
        probe[name] = time.perf_counter() - t
    # sweeps per timed call: about target_s of the sequential kernel (from the 1-sweep probe)
    n_sweeps = int(max(1, min(200, round(target_s / max(probe["sequential"], 1e-4)))))
    times = {"sequential": [], "coloured": []}
    st = {"sequential": state, "coloured": state}
    for rep in range(repeats):
        for name in ("sequential", "coloured"):
            t = time.perf_counter()
            st[name] = comp[name](jax.random.key(10 + rep), st[name], n_sweeps)
            st[name].position.block_until_ready()
            times[name].append((time.perf_counter() - t) / n_sweeps)
    med = {k: float(np.median(v)) for k, v in times.items()}
    acc = {}
    for name in ("sequential", "coloured"):
        d = np.asarray(st[name].position) - net["positions"][:, :, None]
        acc[name] = float(np.sqrt(np.mean(np.sum(d[free] ** 2, 1))))
    deg = np.asarray(data.w > 0).sum(1)
    res = dict(
        n_nodes=n,
        n_anchors=int(net["n_anchors"]),
        area_side=net["side"],
        n_pairs=int(len(net["pairs"])),
        mean_degree=float(deg.mean()),
        max_degree=int(deg.max()),
        n_colours=int(classes.shape[0]),
        class_width=int(classes.shape[1]),
        particles=particles,
        sweeps_per_call=n_sweeps,
        repeats=repeats,
        build_s=build_s,
        colour_s=colour_s,
        compile_s={k: comp[k + "_compile_s"] for k in ("sequential", "coloured")},
        sweep_s=med,
        sweep_s_all=times,
        speedup_coloured_vs_sequential=med["sequential"] / med["coloured"],
        site_update_us={k: 1e6 * v / len(free) for k, v in med.items()},
        rms_from_truth_after=acc,
    )
    log(
        f"n={n}: {len(free)} free, degree {deg.mean():.1f}, {classes.shape[0]} colours (width {classes.shape[1]}); "
        f"per sweep: sequential {med['sequential'] * 1e3:.1f} ms, coloured {med['coloured'] * 1e3:.1f} ms "
        f"(x{res['speedup_coloured_vs_sequential']:.1f}); {n_sweeps} sweeps x {repeats}"
    )
    return res


def numpy_reference(n, particles, seed, n_sweeps, log):
    """Plain NumPy replay of the coloured sweep (one chain, dense) vs the JAX kernels, same network."""
    import jax
    import jax.numpy as jnp

    from sensorcal_jax.localization.range.reference import NumpyRangeKernel
    from sensorcal_jax.mcmc.coloured import colour_classes, coloured_randomness
    from sensorcal_jax.models.range import MeasurementModel

    net = network(seed, n)
    data = range_data(net)
    free = np.arange(net["n_anchors"], n)
    classes = colour_classes(np.asarray(data.nbr), free)
    model = MeasurementModel("gaussian_sqrt")
    ranges = np.full((n, n), np.nan)
    p = net["pairs"]
    ranges[p[:, 0], p[:, 1]] = net["readings"][:, 0]
    ranges[p[:, 1], p[:, 0]] = net["readings"][:, 1]
    kern = NumpyRangeKernel(
        model,
        ranges,
        np.asarray(data.lower),
        np.asarray(data.upper),
        directional=True,
        p_rotate=0.1,
        p_reflect=0.1,
        p_trilat=0.1,
    )
    X = net["positions"].astype(float).copy()
    X[free] += np.random.default_rng(seed + 1).normal(0, 1.0, (len(free), 2))
    X = np.clip(X, np.asarray(data.lower), np.asarray(data.upper))
    scales = np.ones(n)
    t_total = 0.0
    for s in range(n_sweeps):
        rnd = coloured_randomness(jax.random.key(s), classes.shape, 2, (1,), "shuffle", jnp.float32, 4, 1)
        colour, noise, aux, log_u = (np.asarray(v, np.float64) for v in rnd)
        t = time.perf_counter()
        for k in colour.astype(int):
            for j, i in enumerate(classes[k]):
                if i >= n:
                    continue
                new, _, log_h = kern.propose(X, int(i), noise[k, j, :, 0], aux[k, j, :, 0], scales[i])
                if log_u[k, j, 0] < kern.local_delta(X, int(i), new) + log_h:
                    X[i] = new
        t_total += time.perf_counter() - t
    per = t_total / n_sweeps
    log(f"numpy reference n={n}: {per * 1e3:.1f} ms per chain-sweep")
    return dict(n_nodes=n, sweeps=n_sweeps, numpy_chain_sweep_s=per)


def figure(results):
    """Wall time per sweep against the network size, sequential and coloured kernels, with a line linear in N."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    ns = [r["n_nodes"] for r in results]
    fig, ax = plt.subplots(figsize=(7, 4))
    for name, mk in (("sequential", "o-"), ("coloured", "s-")):
        ax.loglog(ns, [r["sweep_s"][name] for r in results], mk, label=f"{name} sweep")
    ref = results[0]["sweep_s"]["sequential"]
    ax.loglog(ns, [ref * n / ns[0] for n in ns], "k:", lw=0.8, label="linear in N (reference)")
    ax.set_xlabel("nodes, fixed density, 2% grid anchors (nodes)")
    ax.set_ylabel(f"wall time per sweep, {results[0]['particles']} particles (s)")
    ax.set_title("time per sweep against network size", fontsize=9)
    legend_right(ax, fontsize=8)
    ax.grid(True, which="both", alpha=0.3)
    fig.tight_layout()
    return fig


def plot(results, path):
    save_figure(figure(results), path, dpi=120, close=True)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m experiments.bench_scale", description=__doc__.split("\n")[0])
    ap.add_argument("--sizes", type=int, nargs="+", default=[250, 1000, 4000, 10000])
    ap.add_argument("--particles", type=int, default=20)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--target-s", type=float, default=3.0, help="seconds of sequential sweeps per timed call")
    ap.add_argument("--numpy-size", type=int, default=250, help="0: skip the NumPy reference")
    ap.add_argument("--numpy-sweeps", type=int, default=2)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--out", default="runs/bench_scale")
    a = ap.parse_args(argv)
    if any(n < 20 for n in a.sizes) or a.particles < 1 or a.repeats < 1:
        ap.error("sizes must be >= 20, particles and repeats >= 1")
    os.makedirs(a.out, exist_ok=True)
    log = lambda m: print(m, flush=True)
    t0 = time.perf_counter()
    results = [time_size(n, a.particles, a.seed + k, a.repeats, a.target_s, log) for k, n in enumerate(sorted(a.sizes))]
    out = dict(
        what=__doc__.split("\n\n")[0],
        density_per_unit2=DENSITY,
        sensing_range=RANGE,
        machine=dict(
            platform=platform.platform(),
            cpus=os.cpu_count(),
            python=sys.version.split()[0],
            note="2 cores shared with other agents",
        ),
        sizes=results,
    )
    if a.numpy_size:
        ref = numpy_reference(a.numpy_size, a.particles, a.seed + 100, a.numpy_sweeps, log)
        jx = time_size(a.numpy_size, a.particles, a.seed + 100, a.repeats, min(a.target_s, 1.0), log)
        for name in ("sequential", "coloured"):
            ref[f"jax_{name}_chain_sweep_s"] = jx["sweep_s"][name] / a.particles
            ref[f"speedup_jax_{name}_vs_numpy"] = ref["numpy_chain_sweep_s"] / ref[f"jax_{name}_chain_sweep_s"]
        out["numpy_reference"] = ref
        log(
            f"JAX vs NumPy per chain-sweep at n={a.numpy_size}: "
            f"sequential x{ref['speedup_jax_sequential_vs_numpy']:.0f}, "
            f"coloured x{ref['speedup_jax_coloured_vs_numpy']:.0f}"
        )
    if len(results) > 1:
        r0, r1 = results[0], results[-1]
        out["growth_exponent"] = {
            k: math.log(r1["sweep_s"][k] / r0["sweep_s"][k]) / math.log(r1["n_nodes"] / r0["n_nodes"])
            for k in ("sequential", "coloured")
        }
    out["wall_s"] = time.perf_counter() - t0
    with open(os.path.join(a.out, "bench_scale.json"), "w") as fh:
        json.dump(out, fh, indent=1)
    plot(results, os.path.join(a.out, "bench_scale.png"))
    log(f"wrote {a.out}/bench_scale.json and .png ({out['wall_s']:.0f} s)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
