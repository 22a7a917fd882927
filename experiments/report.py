"""The reproduction report: thesis figures and tables beside ours, from committed summary files.

    python -m experiments.report [RESULTS ...] [--out REPRODUCTION.md]
    python -m experiments.report --collect RUN_DIR --name NAME [--command CMD] [--results-dir DIR]

The first form reads the results files (``experiments/results/*.json`` by default; folders or files) and
writes the markdown report (default ``REPRODUCTION.md``; ``--out -`` prints it).  The second condenses a
run folder a driver wrote (``summary.json``, ``config.resolved.yaml``, the provenance of a sweep point's
``point.json`` or a ``provenance.json``; a sweep's ``points.csv``) into ``DIR/NAME.json`` (default
``experiments/results/``), using the catalog entry ``NAME`` in ``experiments/results/_catalog.json`` for the
thesis' numbers and which summary fields become rows.  Exit status 2 with one ``error:`` line naming the
file and key for a bad results file or run folder.
"""

from __future__ import annotations

import os
import sys

from experiments import _report as R
from experiments import _report_collect as C
from experiments._scripts import script_parser


def main(argv=None) -> int:
    ap = script_parser("report", __doc__)
    ap.add_argument("results", nargs="*", help="results files or folders (default: experiments/results)")
    ap.add_argument("--out", default=os.path.join(R.ROOT, "REPRODUCTION.md"), help="report path, '-' = stdout")
    ap.add_argument("--collect", metavar="RUN_DIR", help="condense this run folder into a results file")
    ap.add_argument("--name", help="with --collect: the experiment's name (a catalog entry)")
    ap.add_argument("--command", help="with --collect: the command that made the run (else its provenance)")
    ap.add_argument("--results-dir", default=R.RESULTS_DIR, help="with --collect: where NAME.json goes")
    ap.add_argument("--catalog", default=R.CATALOG, help="with --collect: the catalog file")
    args = ap.parse_args(argv)
    try:
        if args.collect:
            if not args.name:
                ap.error("--collect needs --name")
            if args.results:
                ap.error("--collect takes no results files")
            obj = C.collect(args.collect, args.name, C.load_catalog(args.catalog), command=args.command)
            os.makedirs(args.results_dir, exist_ok=True)
            path = os.path.join(args.results_dir, f"{args.name}.json")
            C.write_json(path, obj)
            ok, n = R._outcome(obj)
            print(f"wrote {path} ({len(obj['rows'])} rows, {ok}/{n} targets met)")
            return 0
        if args.name or args.command:
            ap.error("--name and --command go with --collect")
        entries = R.load_results(args.results or [R.RESULTS_DIR])
        text = R.render(entries)
    except R.ReportError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    if args.out == "-":
        sys.stdout.write(text)
    else:
        with open(args.out, "w") as f:
            f.write(text)
        print(f"wrote {args.out} ({len(entries)} experiments)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
