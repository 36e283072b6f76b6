"""`python -m jaxskills.compare RUN_DIR [RUN_DIR ...] [--out DIR]`: runs side by side.

Prints one markdown table: a row per run and seed (and the mean over seeds of a --num-seeds run)
with its final training metrics (each the last logged interval where it is a number:
`metrics.jsonl`) and its evaluation (`eval.json`, averaged over skills). With `--out DIR` it also
writes DIR/compare.md (the table), DIR/compare.json (every number of it, per run and seed) and
DIR/curves.png (the training curves of all runs overlaid, the mean over seeds with the min-max
band, as the study's dynamics figures show them). Reads only: nothing in the runs is written.
"""
from __future__ import annotations

import argparse
import os
import sys

import numpy as np

from jaxskills.cli import Parser
from jaxskills.jsonio import read_json, write_json
from jaxskills.train.rundir import read_metrics

# final training metrics shown (those a run logs), and the curves' panels: (title, keys), the first
# key a run logs is drawn (VIC / VALOR / the proposal log the end-paid fresh_log_q)
FINAL = ("disc_acc", "disc_loss", "log_q_mean", "fresh_acc", "mi_bits", "entropy", "ep_return", "x_speed")
EVAL = ("return", "disc_acc", "coverage_cells", "frac_outside_start_room")
CURVES = (("log q (discriminator)", ("log_q_mean", "fresh_log_q")), ("discriminator accuracy", ("disc_acc",)),
          ("discriminator loss", ("disc_loss",)), ("policy entropy", ("entropy",)),
          ("env return per episode", ("ep_return",)), ("x speed, mean |v|", ("x_speed",)))


class CompareError(ValueError):
    """A path that cannot be compared: one line naming it (exit code 2)."""


def read_run(path: str) -> dict:
    """config, metric rows and eval.json of the run dir `path` (CompareError if it is not one)."""
    if not os.path.isdir(path):
        raise CompareError(f"{path}: no such directory")
    cfg = read_json(os.path.join(path, "config.json"))
    if not isinstance(cfg, dict):
        what = "unreadable config.json" if os.path.exists(os.path.join(path, "config.json")) else "no config.json"
        raise CompareError(f"{path}: not a run dir ({what})")
    return {"path": path, "config": cfg, "rows": read_metrics(path),
            "eval": read_json(os.path.join(path, "eval.json"))}


def _num(v):
    try:
        v = float(v)
    except (TypeError, ValueError):
        return None
    return v if np.isfinite(v) else None


def _final(rows, key, i, n_seeds):
    """Seed i's value of `key` in the last row that has a number for it (None: never logged)."""
    for r in reversed(rows):
        v = r.get(f"{key}_seeds")
        v = v[i] if isinstance(v, list) and len(v) == n_seeds else (r.get(key) if n_seeds == 1 else None)
        if _num(v) is not None:
            return _num(v)
    return None


def _eval_of(ev, key):
    v = ev.get(key) if isinstance(ev, dict) else None
    if isinstance(v, list):
        vals = [_num(a) for a in v if _num(a) is not None]
        return float(np.mean(vals)) if vals else None
    return _num(v)


def seed_rows(run: dict, label: str, final=FINAL) -> list:
    """One dict per seed of the run (and its mean over seeds where it has several)."""
    cfg, rows, ev = run["config"], run["rows"], run["eval"]
    n = int(cfg.get("num_seeds", 1) or 1)
    per_seed = (ev or {}).get("per_seed") or ([ev] if ev and n == 1 else [None] * n)
    steps = max((int(r["env_steps"]) for r in rows if "env_steps" in r), default=0)
    out = []
    for i in range(n):
        row = {"run": label, "algo": cfg.get("algo"), "env": cfg.get("env"),
               "seed": int(cfg.get("seed", 0)) + i, "env_steps": steps}
        row.update({k: _final(rows, k, i, n) for k in final})
        evi = per_seed[i] if i < len(per_seed) else None
        row.update({f"eval_{k}": _eval_of(evi, k) for k in EVAL})
        out.append(row)
    if n > 1:
        mean = dict(out[0], seed="mean")
        for k in list(final) + [f"eval_{k}" for k in EVAL]:
            vals = [r[k] for r in out if r[k] is not None]
            mean[k] = float(np.mean(vals)) if vals else None
        out.append(mean)
    return out


def labels_of(paths) -> list:
    """Each run's name in the table: its folder's name, or its path where two names are the same."""
    names = [os.path.basename(os.path.normpath(p)) for p in paths]
    return [n if names.count(n) == 1 else os.path.normpath(p) for n, p in zip(names, paths)]


def _cell(v):
    if v is None:
        return ""
    if isinstance(v, float):
        return f"{v:.4g}"
    return f"{v:,}" if isinstance(v, int) and not isinstance(v, bool) else str(v)


def markdown(rows) -> str:
    """The table: the columns some row has a value in."""
    cols = [k for k in rows[0] if k in ("run", "algo", "env", "seed", "env_steps")
            or any(r.get(k) is not None for r in rows)]
    head = [c.replace("_", " ") for c in cols]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(cols)]
    lines += ["| " + " | ".join(_cell(r.get(c)).replace("|", "\\|") for c in cols) + " |" for r in rows]
    return "\n".join(lines) + "\n"


def compare(paths, out=None, final=FINAL) -> dict:
    """Read the runs, build the table, write DIR's files where `out` is given; returns
    {"runs": [...], "rows": [...], "markdown": text, "files": [...]}."""
    runs = [read_run(p) for p in paths]
    labels = labels_of(paths)
    rows = [r for run, lab in zip(runs, labels) for r in seed_rows(run, lab, final)]
    md = markdown(rows)
    result = {"runs": [{"run": lab, "path": os.path.abspath(run["path"]), "algo": run["config"].get("algo"),
                        "env": run["config"].get("env"), "num_seeds": run["config"].get("num_seeds", 1)}
                       for run, lab in zip(runs, labels)],
              "rows": rows, "markdown": md, "files": []}
    if out:
        from jaxskills.analysis.plots import band_figure

        os.makedirs(out, exist_ok=True)
        with open(os.path.join(out, "compare.md"), "w", encoding="utf-8") as f:
            f.write(md)
        files = [os.path.join(out, "compare.md"), os.path.join(out, "compare.json")]
        png = band_figure({lab: run["rows"] for run, lab in zip(runs, labels)}, CURVES,
                          os.path.join(out, "curves.png"), "training curves (mean, band = min-max over seeds)")
        files += [png] if png else []
        result["files"] = files
        write_json(files[1], {k: v for k, v in result.items() if k != "markdown"})
    return result


def build_parser():
    p = Parser(prog="python -m jaxskills.compare", description=__doc__,
               formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("runs", nargs="+", metavar="RUN_DIR", help="run dirs (config.json, metrics.jsonl, eval.json)")
    p.add_argument("--out", default=None, metavar="DIR", help="also write compare.md, compare.json, curves.png here")
    p.add_argument("--metrics", default=None,
                   help=f"comma-separated training metrics for the table (default: {','.join(FINAL)})")
    return p


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    errs = []
    for p in args.runs:
        try:
            read_run(p)
        except CompareError as e:
            errs.append(str(e))
    if args.out and os.path.exists(args.out) and not os.path.isdir(args.out):
        errs.append(f"--out {args.out}: a file, not a folder")
    if errs:
        for e in errs:
            print(f"error: {e}", file=sys.stderr)
        return 2
    final = tuple(m.strip() for m in args.metrics.split(",") if m.strip()) if args.metrics else FINAL
    try:
        res = compare(args.runs, args.out, final)
    except OSError as e:
        print(f"error: {e.filename or args.out}: {e.strerror or e}", file=sys.stderr)
        return 2
    sys.stdout.write(res["markdown"])
    if res["files"]:
        print(f"wrote {', '.join(res['files'])}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
