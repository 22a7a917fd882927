"""The ordering driver's sweep figure: mean Hamming distance against the swept key, one panel per value of the
other, and the observations needed to reach ``needed.hamming_max`` (Figs. 4.4-4.6)."""

from __future__ import annotations

__all__ = ["plot_sweep"]


def plot_sweep(cfg, summary, path):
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
            ax.errorbar(xs, ys, yerr=es, marker="o", ms=3, capsize=2, label=m)
        ax.set_xlabel(x.split(".")[1] + (" (assumed N)" if x == "inference.n_agents" else ""))
        ax.set_ylabel(f"mean Hamming distance ({cfg['trials']} graphs, +- 1 sd)")
        title = ", ".join(
            [f"{k.split('.')[1]} = {v}" for k, v in fix.items()]
            + ([f"{other[0].split('.')[1]} = {pv}"] if pv is not None else [])
        )
        ax.set_title(title)
        ax.legend(fontsize=8)
    if has_needed:
        ax = axes[0][-1]
        for m in cfg["inference"]["methods"]:
            pts = sorted(
                (e["cell"][needed_key[0]], e["methods"][m]["needed_mean"], e["methods"][m]["needed_sd"])
                for e in summary["needed"]
            )
            xs, ys, es = zip(*pts)
            ax.errorbar(xs, ys, yerr=es, marker="o", ms=3, capsize=2, label=m)
        ax.set_xlabel(needed_key[0].split(".")[1])
        ax.set_ylabel(f"observations to Hamming <= {cfg['needed']['hamming_max']}")
        ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
