"""Where does the RSS model fail on a real network?  Checks with the truth (they diagnose, they fit nothing).

    python -m experiments.rss_oracle configs/pslp/utah44.yaml [--out DIR] [--variant NAME ...]

For the config's first network (which must know the truth), ``localization.range.rss_oracle``'s two checks:

* the correlation of two links' shadowing residuals from one node at the true positions, by the angle between
  the links (every variant assumes 0 given the gains: a correlation that falls with the angle is spatially
  correlated shadowing, which pulls the positions);
* per variant, twice the log posterior's drop from its mode to the truth, beside the chi-square (2U degrees
  of freedom) it would follow were the model right.

Writes ``oracle.json`` to DIR (default ``runs/<config name>_oracle``).
"""

from __future__ import annotations

import json
import os
import sys

import yaml

from experiments import _pslp_rss, pslp
from experiments._scripts import script_parser


def main(argv=None) -> int:
    from sensorcal_jax.localization.range import rss_oracle
    from sensorcal_jax.localization.range.rss_localize import RSSSettings, search_starts
    from sensorcal_jax.models import rss

    ap = script_parser("rss_oracle", __doc__)
    ap.add_argument("config")
    ap.add_argument("--out", help="output directory (default runs/<config name>_oracle)")
    ap.add_argument("--variant", nargs="+", default=["shared+gaussian", "shared+gains+student"])
    args = ap.parse_args(argv)
    with open(args.config) as f:
        cfg = pslp.resolve_config(yaml.safe_load(f) or {})
    if _pslp_rss.source(cfg) is None:
        ap.error(f"{args.config} names no RSS data (data.rss, data.utah44 or data.rss_sim)")
    problem = _pslp_rss.problems(cfg)[0]
    if problem.truth is None:
        ap.error(f"{args.config}: the network has no truth to check against")
    _, _, starts = search_starts(problem, RSSSettings().map_jitter, cfg["seed"])
    out = {"config": args.config, "angular_correlation": rss_oracle.angular_correlation(problem), "variants": []}
    for name in args.variant:
        out["variants"].append(rss_oracle.truth_vs_mode(problem, rss.RSSVariant.from_name(name), starts))
    d = args.out or os.path.join("runs", f"{cfg['name'] or 'rss'}_oracle")
    os.makedirs(d, exist_ok=True)
    with open(os.path.join(d, "oracle.json"), "w") as f:
        json.dump(out, f, indent=1)
    for row in out["angular_correlation"]:
        lo, hi = row["angle_deg"]
        print(
            f"  links {lo:>5.0f}-{hi:<5.0f} deg apart: residual correlation {row['correlation']:+.3f} "
            f"(se >= {row['se']:.3f}, {row['pairs']} pairs)"
        )
    for v in out["variants"]:
        print(
            f"  {v['variant']}: 2 x (log posterior at mode - at truth) = {v['twice_difference']:.1f}; "
            f"a right model gives chi2({v['chi2_dof']}): {v['chi2_mean']} +- {v['chi2_sd']:.1f} (z = {v['z']:.1f})"
        )
    print(f"wrote {os.path.join(d, 'oracle.json')}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
