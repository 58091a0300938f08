"""`demspec calibrate`: its options and its command (registered by demspec.cli with a line each).

One key, one target, one seed: scipy's brentq (demspec.calibration), as it always was. Otherwise (N keys, M <= N
targets, --seeds K, a target of another test kind): the least-squares response surface of demspec.calibrate_multi.
"""
from __future__ import annotations

import argparse

from demspec.errors import UsageError

METHODS = ("auto", "brentq", "gauss-seidel", "least-squares")


def add_parser(sub, add_scenario_args, add_stage_store) -> argparse.ArgumentParser:
    p = sub.add_parser("calibrate", help="find the key values that give target metrics (brentq for one key; "
                                         "least squares for several keys, targets and seeds)",
                       description="Solve METRIC(KEYS) = VALUE for N keys on their intervals and M <= N targets; "
                                   "every evaluation is a variant run (DIR/<key=value,...>/, stages shared). One "
                                   "key, one target and one seed: brentq; otherwise a least-squares response "
                                   "surface over a space-filling design with trust-region steps, K seeds per "
                                   "point, the answer's uncertainty, a sensitivity table and a verification on "
                                   "new seeds. Writes DIR/calibration.csv and DIR/calibration.json (and for the "
                                   "least-squares method DIR/plots/ and DIR/report.html); the last line printed "
                                   "is the answer. -o default: runs/<scenario name>-calibrate/. A directory holds "
                                   "one calibration: another question (keys, intervals, targets, --tol, --set, "
                                   "seeds) into it is refused unless --force.")
    add_scenario_args(p, writes=True, default_dir="runs/<scenario name>-calibrate/", metavar="DIR")
    add_stage_store(p, "default: DIR/.stages")
    p.add_argument("--vary", required=True, action="append", metavar="KEY=LO:HI",
                   help="a key and the interval to search (repeatable: N keys)")
    p.add_argument("--target", required=True, action="append", metavar="[KIND:]METRIC=VALUE",
                   help="a scalar of summary.json and its target, e.g. E_macro_Pa=3.7e9; measured by the "
                        "scenario's own test, or by the test KIND: direct_tension:strength_Pa=2e6 (repeatable: "
                        "M <= N targets)")
    p.add_argument("--tol", type=float, default=0.02, metavar="REL",
                   help="a target is met when |METRIC - VALUE| <= REL |VALUE| (default 0.02)")
    p.add_argument("--seeds", type=int, default=1, metavar="K",
                   help="packing seeds per evaluation point: the metric is their mean with its standard error "
                        "(default 1)")
    p.add_argument("--budget", type=int, default=None, metavar="P",
                   help="least squares: at most P evaluation points (each K seeds of every test; default 6N + 4)")
    p.add_argument("--max-evaluations", type=int, default=12, metavar="N",
                   help="brentq and gauss-seidel: at most N runs (default 12)")
    p.add_argument("--jobs", type=int, default=None, metavar="J",
                   help="least squares: variant stages at a time (default: cores // engine.ranks)")
    p.add_argument("--no-verify", action="store_true",
                   help="least squares: skip the verification run of the answer on K new seeds")
    p.add_argument("--dry-run", action="store_true",
                   help="least squares: validate the question and print the plan (tests, stages, seeds, the most "
                        "specimen runs), run and write nothing")
    p.add_argument("--method", choices=METHODS, default="auto",
                   help="auto (default): brentq for one key, one target of the scenario's own test and one seed, "
                        "least-squares otherwise; gauss-seidel: the earlier two-key solver (one target per key)")
    return p


def method_of(method: str, n_keys: int, targets: list, seeds: int) -> str:
    """The solver `auto` picks: brentq for N = M = 1, one seed and a bare metric; least squares otherwise."""
    from demspec.calibrate_multi import parse_target

    if method != "auto":
        return method
    bare = all(parse_target(t).kind is None for t in targets)
    return "brentq" if n_keys == 1 and len(targets) == 1 and seeds == 1 and bare else "least-squares"


def calibrate(scenario, keys, targets, *, method="auto", tol=0.02, out=None, base_overrides=(), seeds=1,
              budget=None, max_evaluations=12, jobs=None, verify=True, stage_store=None, force=False, log=print):
    """The one dispatch of the command and the API: keys [(key, lo, hi)], targets ["[KIND:]METRIC=VALUE"]."""
    from demspec import calibration
    from demspec.calibrate_multi import calibrate_multi, parse_target

    chosen = method_of(method, len(keys), targets, seeds)
    if chosen in ("brentq", "gauss-seidel"):
        parsed = [parse_target(t) for t in targets]
        if any(t.kind for t in parsed) or seeds != 1:
            raise UsageError("--method", chosen, "takes one seed and targets of the scenario's own test: use "
                                                 "--method least-squares")
        if chosen == "brentq" and len(keys) != 1:
            raise UsageError("--method", chosen, f"solves one key for one target (got {len(keys)} keys): use "
                                                 "--method least-squares")
        if max_evaluations < 2:
            raise UsageError("--max-evaluations", max_evaluations, "must be an integer >= 2 (the two ends)")
        return calibration.calibrate_keys(scenario, keys, [(t.metric, t.value) for t in parsed], tol=tol, out=out,
                                          base_overrides=base_overrides, max_evaluations=max_evaluations,
                                          stage_store=stage_store, force=force, log=log)
    return calibrate_multi(scenario, keys, targets, tol=tol, out=out, base_overrides=base_overrides,
                           budget=budget, n_seeds=seeds, jobs=jobs, verify=verify, stage_store=stage_store,
                           force=force, log=log)


def cmd_calibrate(args) -> int:
    from demspec import calibration
    from demspec.cli import check_creatable_dir
    from demspec.runner import vary

    if args.output is not None:
        check_creatable_dir(args.output)
    keys = [vary.parse_range(v) for v in args.vary]
    if args.dry_run:
        from demspec.calibrate_multi import plan_text

        print(plan_text(args.scenario, keys, args.target, args.overrides, args.seeds, args.budget, not args.no_verify))
        return 0
    record = calibrate(args.scenario, keys, args.target, method=args.method, tol=args.tol, out=args.output,
                       base_overrides=args.overrides, seeds=args.seeds, budget=args.budget,
                       max_evaluations=args.max_evaluations, jobs=args.jobs, verify=not args.no_verify,
                       stage_store=args.stage_store, force=args.force)
    print(calibration.calibration_answer(record))
    return 0 if record["converged"] else 1
