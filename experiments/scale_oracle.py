"""The oracle of the large-network runs: one network of a pslp config sampled with every particle started at
the simulated truth (``algorithm.start: truth``), every other setting as the config's.  If that run is
calibrated (RMSE near the CRLB, 90% ellipses covering ~90%) where the config's own start is not, the model and
the CRLB are right and the miss is the sampler's mixing from its start.

    python -m experiments.scale_oracle configs/pslp/scale_1k.yaml --trial 3 [--out FILE.json]

Prints (and writes) JSON: the network's rmse, crlb_rmse, rmse_over_crlb, coverage_90, coverage_50,
max_split_rhat, mean_error and the wall time.  The network is trial ``--trial`` of the config (its seed
``seed * 100003 + trial``), the sampler's key ``seed + trial`` (trial-by-trial, as the driver with a
batch_size of 1 would seed it).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
import time


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m experiments.scale_oracle", description=__doc__.split("\n")[0])
    ap.add_argument("config")
    ap.add_argument("--trial", type=int, default=0)
    ap.add_argument("--out")
    args = ap.parse_args(argv)
    import experiments.pslp as D
    from sensorcal_jax.localization import localize_batch
    from sensorcal_jax.runs.config import ConfigError, enable_compile_cache, load_config

    try:
        raw = load_config(args.config)
        if not 0 <= args.trial < int(raw.get("trials", 1)):
            raise ConfigError(f"--trial {args.trial}: the config has trials 0..{int(raw.get('trials', 1)) - 1}")
        raw["trials"] = args.trial + 1
        cfg = D.resolve_config(raw)
        settings = dataclasses.replace(D._settings(cfg), start="truth")
        prob = D._problems(cfg, settings.frame)[args.trial]
    except ValueError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    enable_compile_cache()
    t0 = time.perf_counter()
    post = localize_batch([prob], D._model(cfg), settings, seed=cfg["seed"] + args.trial, progress=False)[0]
    s = post.summary()
    out = {k: s.get(k) for k in ("rmse", "crlb_rmse", "coverage_90", "coverage_50", "max_split_rhat", "mean_error")}
    out["rmse_over_crlb"] = s["rmse"] / s["crlb_rmse"] if s.get("crlb_rmse") else None
    out.update(config=args.config, trial=args.trial, start="truth", wall_s=time.perf_counter() - t0)
    text = json.dumps(out, indent=1)
    print(text)
    if args.out:
        with open(args.out, "w") as f:
            f.write(text + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
