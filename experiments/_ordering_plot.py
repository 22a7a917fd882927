"""The ordering driver's sweep figure: mean Hamming distance against the swept key, one panel per value of the
other, and the observations needed to reach ``needed.hamming_max`` (Figs. 4.4-4.6)."""

from __future__ import annotations

from sensorcal_jax.figstyle import legend_below, save_figure

__all__ = ["plot_sweep"]


def _key_label(key: str) -> str:
    """A plain axis label for a swept config key, with its unit."""
    name = key.split(".")[1]
    unit = {"n_observations": "observations", "n_agents": "agents"}.get(name)
    return f"{name} ({unit})" if unit else f"{name} (config value)"


def plot_sweep(cfg, summary, path):
    """The sweep figure saved at ``path`` (one legend below the panels: the methods); returns the figure."""
    import matplotlib.pyplot as plt

    keys = list(cfg["sweep"])
    fix = cfg["output"]["fix"] or {}
    x = cfg["output"]["x"] or ("data.n_observations" if "data.n_observations" in keys else keys[-1])
    other = [k for k in keys if k != x and k not in fix]
    cells = [e for e in summary["cells"] if all(e["cell"].get(k) == v for k, v in fix.items())]
    panels = cfg["sweep"][other[0]] if other else [None]
    needed_key = [k for k in keys if k != "data.n_observations"]
    has_needed = bool(summary.get("needed")) and bool(needed_key)
    ncols = len(panels) + (1 if has_needed else 0)
    fig, axes = plt.subplots(1, ncols, figsize=(4.6 * ncols, 3.8), squeeze=False)
    for ax, pv in zip(axes[0], panels):
        for m in cfg["inference"]["methods"]:
            pts = [
                (e["cell"][x], e["methods"][m]["mean_hamming"], e["methods"][m]["sd_hamming"])
                for e in cells
                if pv is None or e["cell"][other[0]] == pv
            ]
            pts.sort()
            xs, ys, es = zip(*pts)
            ax.errorbar(xs, ys, yerr=es, marker="o", ms=3, capsize=2, label=f"{m} (mean +- 1 sd)")
        ax.set_xlabel(_key_label(x) + (", assumed N" if x == "inference.n_agents" else ""))
        ax.set_ylabel(f"mean Hamming distance over {cfg['trials']} graphs (edges)")
        title = ", ".join(
            [f"{k.split('.')[1]} = {v}" for k, v in fix.items()]
            + ([f"{other[0].split('.')[1]} = {pv}"] if pv is not None else [])
        )
        ax.set_title(title or "edges wrong against the swept value", fontsize=9)
    if has_needed:
        ax = axes[0][-1]
        for m in cfg["inference"]["methods"]:
            pts = sorted(
                (e["cell"][needed_key[0]], e["methods"][m]["needed_mean"], e["methods"][m]["needed_sd"])
                for e in summary["needed"]
            )
            xs, ys, es = zip(*pts)
            ax.errorbar(xs, ys, yerr=es, marker="o", ms=3, capsize=2, label=f"{m} (mean +- 1 sd)")
        ax.set_xlabel(_key_label(needed_key[0]))
        ax.set_ylabel(f"observations to Hamming <= {cfg['needed']['hamming_max']} (observations)")
        ax.set_title("observations needed", fontsize=9)
    fig.tight_layout()
    legend_below(fig)
    save_figure(fig, path, dpi=120, close=True)
    return fig
