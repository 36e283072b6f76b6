"""The seed paper's study in one command: train its matrix of runs, measure its claims, write a table.

    python -m experiments.study --budget cpu --out studies/cpu            # the whole matrix
    python -m experiments.study --budget gpu --out studies/gpu --plan     # what it would run, how long
    python -m experiments.study --budget gpu --out studies/gpu --only halfcheetah --max-minutes 9

Every cell of the matrix is an ordinary run dir (`OUT/runs/<env>__<algo>/`, trained by
`python -m experiments.run` in a child process and reported by `jaxskills.report`), with its
seeds vmapped in one program (`--num-seeds`). Rerunning the same command continues: finished cells
are skipped, interrupted ones resume exactly from their checkpoints, failed ones are retried.
`--max-minutes M` stops the running cell cleanly (SIGINT: it writes a checkpoint) after M minutes.
A cell that fails (non-finite values, a crash) is marked failed with its reason; the others run.

The claims, their metrics and thresholds are `jaxskills.analysis.claims`; docs/STUDY.md explains
them and holds the measured tables. Output: OUT/study.md (the table, the budget and every
deviation from the paper's settings), OUT/study.html (one self-contained page), OUT/study.json
(every number, per seed), OUT/img/ (the training-dynamics figures, the skills' frames).

The command; the study itself (the matrix and its budgets, running and analysing the cells, the
table and its exports) is the library's `jaxskills.analysis.study`.
"""
from __future__ import annotations

import argparse
import os
import sys

from jaxskills.analysis.study import matrix, runner, tables
from jaxskills.analysis.study.matrix import BUDGETS, StudyError
from jaxskills.cli import Parser


def build_parser():
    p = Parser(description="Rerun the seed paper's study: train the matrix, measure every claim, write "
                           "study.md / study.html / study.json (docs/STUDY.md).",
               formatter_class=argparse.ArgumentDefaultsHelpFormatter, allow_abbrev=False)
    p.add_argument("--budget", choices=list(BUDGETS),
                   help="paper: the paper's settings and totals; gpu: the fast preset at the paper's "
                        "totals; cpu: a short matrix on a 2-core CPU; cpu-full: the cells that fit a CPU at the paper's totals; smoke: the tests' tiny cells")
    p.add_argument("--out", help="study dir (rerun the same command to continue it)")
    p.add_argument("--seeds", type=int, default=3, help="seeds per cell, vmapped in one program")
    p.add_argument("--only", default=None, help="comma-separated cells to run, e.g. hopper or "
                                                "halfcheetah/vic or 'maze*' (the table shows every cell)")
    p.add_argument("--plan", action="store_true", help="print the cells, env steps and a time estimate; run nothing")
    p.add_argument("--max-minutes", type=float, default=0.0,
                   help="stop cleanly (at a checkpoint) after this many minutes; 0: no limit")
    p.add_argument("--set", action="append", default=[], metavar="[PATTERN:]FIELD=VALUE",
                   help="override a Config field for every cell (or the cells matching PATTERN)")
    p.add_argument("--no-analysis", action="store_true", help="train only; the table is written next time")
    p.add_argument("--export", metavar="DIR", default=None,
                   help="copy the table (study.md, study.json) and its figures, shrunk to small PNGs, to DIR "
                        "(e.g. docs/study/cpu); trains nothing")
    p.add_argument("--export-trained", metavar="DIR", default=None,
                   help="copy each trained cell that is not analysed yet to DIR with its newest checkpoint, "
                        "less the replay buffer (~10 MB a seed at the gpu budget; not for committing): --continue-from DIR "
                        "analyses it on another machine; trains nothing")
    p.add_argument("--continue-from", metavar="DIR", action="append", default=[],
                   help="start from the analysed cells of an --export (e.g. docs/study/gpu, committed from "
                        "another machine) and the trained ones of an --export-trained: they are copied into "
                        "--out where it lacks them, the rest is trained (repeatable)")
    p.add_argument("--rejudge", metavar="DIR", default=None,
                   help="judge the claims of the table in DIR (a study dir or an export, e.g. docs/study/cpu) "
                        "again from its per-seed records under the current claims.py; trains nothing")
    p.add_argument("--quiet", action="store_true", help="no progress line")
    return p


def main(argv=None) -> int:
    from jaxskills import cli_setup; cli_setup()  # XLA GPU defaults, quiet third-party start-up: before JAX starts
    parser = build_parser()
    args = parser.parse_args(argv)
    if not args.rejudge and not (args.budget and args.out):
        parser.error("the following arguments are required: --budget, --out")
    log = lambda m: print(m, file=sys.stderr, flush=True)  # noqa: E731
    try:
        if args.rejudge:
            study = tables.rejudge(args.rejudge)
            log(f"judged {len(study['claims'])} claims again in {args.rejudge}: "
                + ", ".join(f"{r['claim']} {r['verdict']}" for r in study["claims"]))
            return 0
        if args.seeds < 1:
            raise StudyError(f"--seeds must be >= 1, got {args.seeds}")
        if args.max_minutes < 0:
            raise StudyError(f"--max-minutes must be >= 0, got {args.max_minutes}")
        budget = matrix.BUDGETS[args.budget]
        sets = matrix.parse_sets(args.set)
        spec = matrix.spec_of(budget, args.seeds, sets)
        matrix.check_out(args.out, spec, planning=args.plan)
        all_cells = matrix.make_cells(budget, args.out, args.seeds, None, sets)
        chosen = set(matrix.select(args.only))
        refused = [w for w in (matrix.inactive_part(budget, args.seeds, c.strip())
                               for c in (args.only or "").split(",")) if w]
        if refused:  # a seed part named where the budget trains that seed in its cell
            raise StudyError("; ".join(refused))
        if args.export or args.export_trained:
            if args.export:
                files = tables.export(args.out, args.export)
                log(f"exported {len(files)} files to {args.export}")
            if args.export_trained:
                ids = tables.export_trained(args.out, args.export_trained)
                log(f"exported {len(ids)} trained cell(s) with their checkpoints to {args.export_trained}"
                    + (f": {', '.join(ids)}" if ids else ""))
            return 0
        run_cells = [(c, cfg) for c, cfg in all_cells if c.id in chosen]
        if args.plan:  # what --continue-from would carry counts as such; nothing is written
            carried = {}  # cell id -> (export, the state it has there)
            for src in args.continue_from:
                for c in tables.carried_cells(src, spec, [c for c, _ in run_cells]):
                    carried.setdefault(c.id, (src, tables.carried_state(src, c)))
            rows, total = matrix.plan(budget, run_cells, {k: st for k, (_, st) in carried.items()})
            for r in rows:
                if r["cell"] in carried:
                    r["speed_from"] = f"carried from {carried[r['cell']][0]}"
            print_plan(budget, args, rows, total)
            return 0
        rows, total = matrix.plan(budget, run_cells)
        os.makedirs(args.out, exist_ok=True)
        matrix.write_json(os.path.join(args.out, "study_spec.json"), spec)
        for src in args.continue_from:
            carried = tables.continue_from(src, args.out, spec, [c for c, _ in all_cells])
            states = {c.id: matrix.cell_state(c) for c, _ in all_cells if c.id in carried}
            done = [k for k in carried if states[k] == "analysed"]
            todo = [k for k in carried if states[k] != "analysed"]
            if done:
                log(f"carried {len(done)} analysed cell(s) from {src}: {', '.join(done)}")
            if todo:
                log(f"carried {len(todo)} trained cell(s) from {src}, to analyse: {', '.join(todo)}")
            if carried:
                rows, total = matrix.plan(budget, run_cells)
    except StudyError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    return runner.run_study(budget, run_cells, all_cells, args.out, args.seeds, log, total, args.max_minutes,
                            args.quiet, analyse=not args.no_analysis)


def print_plan(budget, args, rows, total):
    print(f"budget {budget.name} (preset {budget.preset}), {args.seeds} seed(s) per cell, out {args.out}")
    print(f"{'cell':32s} {'env steps':>12s} {'seeds':>5s} {'utd':>6s} {'done':>12s} {'est. min':>9s}  state")
    for r in rows:
        print(f"{r['cell']:32s} {r['env_steps']:>12,} {r['seeds']:>5d} {r['updates_per_env_step']:>6g} "
              f"{r['done_steps']:>12,} {r['est_minutes']:>9.1f}  {r['state']} ({r['speed_from']})")
    print(f"total: about {total / 60:.0f} minutes (a cell's own speed where it has run, else a "
          f"benchmark's of its settings where the budget names one, else "
          f"{budget.planning_speed_text()}, halved per doubling of updates per env "
          f"step past 0.25, {budget.compile_seconds:.0f} s compile per cell and {budget.report_seconds:.0f} s "
          f"of analysis per seed, 3x where it classifies)")


if __name__ == "__main__":
    rc = main()
    if rc == 130:  # interrupted: no teardown of the analysis' threads (see runner.SigintDeferred)
        runner.flush_and_exit(rc)
    sys.exit(rc)
