"""Does the noise model fit the data?  The Laplace log evidence log p(z, u | noise) of each trial's log for the
config's noise model scaled by a grid of factors (odometry sds x k_odo, sighting sds x k_meas); no truth needed.

    python -m experiments.robot_evidence configs/robot/mrclam.yaml [--out DIR] [--odometry 0.5 1 2 3]
                                        [--measurement 1 2] [--odometry-bias 0,0 1,0.9 2,0.97]
                                        [--odometry-slip 0.05,5 0.1,10]

Reads the same configs as ``experiments.robot`` (its data and noise sections); writes ``evidence.json`` with,
per trial, the log evidence of every grid point and the best one.  A best factor far from 1 says the noise
model is over- (> 1) or under-confident (< 1), and every method's credible regions built on it with it.
With ``--odometry-slip`` the slip-aware mixture (``models.odometry_slip``) at each ``p,k`` is compared with the
white model and each bias (keys ``k_odo,k_meas,bias_sd,bias_corr,slip_p,slip_k``).
"""

from __future__ import annotations

import json
import os
import sys
import time

from experiments import robot as driver
from experiments._scripts import script_parser
from sensorcal_jax.localization.robot.compare import check_bias_pairs, check_slip_pairs, noise_evidence_grid
from sensorcal_jax.runs.config import ConfigError, enable_compile_cache, load_config


def main(argv=None) -> int:
    ap = script_parser("robot_evidence", __doc__)
    ap.add_argument("config")
    ap.add_argument("--out", help="output directory (default runs/<config name>_evidence)")
    ap.add_argument("--odometry", type=float, nargs="+", default=[0.5, 1.0, 2.0, 3.0])
    ap.add_argument("--measurement", type=float, nargs="+", default=[1.0, 2.0])
    ap.add_argument(
        "--odometry-slip",
        nargs="+",
        metavar="P,K",
        help="also compare the slip-aware odometry mixture (models.odometry_slip) at these p,k pairs",
    )
    ap.add_argument(
        "--odometry-bias",
        nargs="+",
        metavar="SD,CORR",
        help="also cross the correlated odometry bias (models.odometry_bias) at these sd,corr pairs "
        "(0,0: the white model)",
    )
    a = ap.parse_args(argv)
    if any(k <= 0 for k in a.odometry + a.measurement):
        print("error: every factor must be > 0", file=sys.stderr)
        return 2
    try:
        bias = _pairs(a.odometry_bias, check_bias_pairs)
    except ValueError:
        print(
            f"error: --odometry-bias takes SD,CORR pairs with SD >= 0 and 0 <= CORR < 1, got {a.odometry_bias}",
            file=sys.stderr,
        )
        return 2
    try:
        slip = _pairs(a.odometry_slip, check_slip_pairs)
    except ValueError:
        print(
            f"error: --odometry-slip takes P,K pairs with 0 <= P < 1 and K >= 1, got {a.odometry_slip}", file=sys.stderr
        )
        return 2
    try:
        cfg = driver.resolve_config(load_config(a.config))
    except (ConfigError, ValueError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    from sensorcal_jax.models.robot import NoiseModel

    enable_compile_cache()
    out = a.out or os.path.join("runs", os.path.splitext(os.path.basename(a.config))[0] + "_evidence")
    os.makedirs(out, exist_ok=True)
    rows = []
    for trial in range(cfg["trials"]):
        t0 = time.perf_counter()
        log = driver.load_data(cfg, trial)
        noise = driver.noise_of(cfg) or log.noise or NoiseModel()
        row = {
            "trial": trial,
            "source": log.source,
            **noise_evidence_grid(log, noise, a.odometry, a.measurement, bias=bias, slip=slip),
            "runtime_s": time.perf_counter() - t0,
        }
        rows.append(row)
        names = "k_odo, k_meas" + (", bias sd, corr, slip p, k" if slip else ", bias sd, corr" if bias else "")
        print(
            f"trial {trial}: best ({names}) = {tuple(row['best'])}, "
            f"{row['best_minus_given']:.1f} nats over the given noise model",
            flush=True,
        )
    with open(os.path.join(out, "evidence.json"), "w") as f:
        json.dump(
            {
                "config": a.config,
                "k_odometry": a.odometry,
                "k_measurement": a.measurement,
                "odometry_bias": bias,
                "odometry_slip": slip,
                "trials": rows,
            },
            f,
            indent=1,
        )
    print(f"wrote {out}/evidence.json")
    return 0


def _pairs(args, check):
    """'A,B' strings -> [(a, b), ...] checked by ``check`` (ValueError if malformed); None when not given."""
    if not args:
        return None
    pairs = [tuple(float(x) for x in p.split(",")) for p in args]
    if not all(len(p) == 2 for p in pairs):
        raise ValueError(f"not pairs: {args}")
    check(pairs)
    return pairs


if __name__ == "__main__":
    sys.exit(main())
