"""The study's table and what is made from it: study.json (every number, per seed), study.md,
study.html, the training-dynamics figures; an export of it for committing next to the docs (and
`continue_from`, which carries an export's analysed cells into a study on another machine); and
the claims judged again from a table's per-seed records (`rejudge`).
"""
from __future__ import annotations

import dataclasses
import os
import re
import shutil
import time

from jaxskills.analysis.study.matrix import (StudyError, analysis_path, cell_state, failed_path,
                                            write_json)
from jaxskills.jsonio import read_json
from jaxskills.train.rundir import code_commit, commits, last_step, read_metrics, report_staleness

# --- the training-dynamics figure -----------------------------------------------------------------
DYNAMICS = (("log q (discriminator)", ("log_q_mean", "fresh_log_q")), ("discriminator accuracy", ("disc_acc",)),
            ("policy entropy", ("entropy",)), ("env return per episode", ("ep_return",)),
            ("x speed of the options, mean |v|", ("x_speed",)))


def dynamics_figure(env, cells, path):
    """Mean and band (min-max over seeds) of each training metric against env steps, one line per
    cell of `env`: the DIAYN paper's Fig. 2(c) for every env of the study."""
    from jaxskills.analysis.plots import band_figure

    series = {}
    for c in cells:
        rows, base = read_metrics(c.run_dir), c.extends.split("/", 1)[-1]
        if c.extends and base in series:  # a seed part: one line with its cell's seeds
            series[base] = join_seeds(series[base], rows)
        else:
            series[c.id.split("/", 1)[1]] = rows
    return band_figure(series, DYNAMICS, path, f"{env}: training dynamics (mean, band = min-max over seeds)")


def join_seeds(rows, more, keys=tuple(k for _, ks in DYNAMICS for k in ks)):
    """`rows` with the seeds of `more` (a seed part's metric rows) after their own, per logged env
    step, for the metrics in `keys`; a row of `rows` with no row of `more` at its env step stays
    as it is."""
    at = {r.get("env_steps"): r for r in more}
    out = []
    for r in rows:
        m = at.get(r.get("env_steps"))
        if m is not None:
            r = dict(r)
            for k in keys:
                if k in r or k in m:
                    r[f"{k}_seeds"] = list(r.get(f"{k}_seeds", [r.get(k)])) + list(m.get(f"{k}_seeds", [m.get(k)]))
        out.append(r)
    return out


# --- the table ---------------------------------------------------------------------------------------
PAPER_FIGURE = {  # what the paper shows beside each env (Fig. 1 and the supplementary figure)
    "halfcheetah": "Fig. 1 (left): HalfCheetah options, one row each, frames of a deterministic episode; "
                   "bottom right: the discriminator's loss. Supplementary Fig.: 20 of 50 options, each "
                   "holding a fixed pose for the whole episode.",
    "hopper": "Fig. 1 (top right): Hopper options striding forward and tip-toeing in place.",
}


def build_tables(budget, cell_cfgs, out, seeds, commit):
    from jaxskills.analysis import claims

    by_cell, cells_out = {}, []
    for cell, cfg in cell_cfgs:
        a = read_json(analysis_path(cell))
        state = cell_state(cell)
        failed = read_json(failed_path(cell)) if state == "failed" else None
        if a and state == "analysed":
            by_cell[cell.id] = a["records"]
        cells_out.append({"cell": cell.id, "state": state, "run_dir": os.path.relpath(cell.run_dir, out),
                          "env_steps": last_step(cell.run_dir), "total_steps": cfg.total_steps,
                          "seeds": cfg.num_seeds, "reason": (failed or {}).get("reason") or cell.skip_reason,
                          "report": os.path.relpath(os.path.join(cell.run_dir, "report.html"), out)
                          if os.path.exists(os.path.join(cell.run_dir, "report.html")) else None,
                          "report_stale": report_staleness(cell.run_dir),  # None: of the newest checkpoint
                          "commits": commits(cell.run_dir)})
    for cell, _ in cell_cfgs:  # a seed part's records after its cell's own (SEED_PARTS)
        if cell.extends and cell.id in by_cell:
            by_cell.setdefault(cell.extends, []).extend(by_cell.pop(cell.id))
    rows = claims.evaluate_claims(by_cell)
    trained_on = sorted({x for c, _ in cell_cfgs for x in commits(c.run_dir)})
    spec = read_json(os.path.join(out, "study_spec.json")) or {}
    sets = "".join(f" --set {p + ':' if p else ''}{k}={v}" for p, k, v in spec.get("set", []))
    return {"budget": dataclasses.asdict(budget), "seeds": seeds, "commit": commit, "trained_on": trained_on,
            "command": f"python -m experiments.study --budget {budget.name} --seeds {seeds} --out {out}{sets}",
            "cells": cells_out, "claims": rows, "beyond": claims.beyond_paper(by_cell), "per_cell": by_cell,
            "written": time.strftime("%Y-%m-%dT%H:%M:%S%z")}


def _md_escape(s):
    return str(s).replace("|", "\\|")


BEYOND_TEXT = ("Beyond the paper: do metric-aware skills avoid DIAYN's static poses? METRA (Park et al., "
               "2024) and LSD (Park et al., 2022) pay a skill for how far it moves in a learned "
               "representation, not for how recognisable its states are. The same budget and metrics "
               "as DIAYN's cells; no threshold and no verdict: the paper makes no claim about them.")


def _beyond_table(rows):
    """[header, row, ...] per env: algorithm, seeds, env steps, then the env's metrics."""
    from jaxskills.analysis.claims import BEYOND_ENVS, BEYOND_LABELS

    out = {}
    for r in rows:
        keys = BEYOND_ENVS[r["env"]][0]
        t = out.setdefault(r["env"], [["algorithm", "seeds", "env steps"] + [BEYOND_LABELS[k] for k in keys]])
        t.append([r["algo"], r["seeds"], f"{r['env_steps']:,}"] + [r["measured"][k] for k in keys])
    return out


def _beyond_markdown(rows):
    if not rows:
        return []
    lines = ["", "## Beyond the paper: METRA and LSD beside DIAYN", "", BEYOND_TEXT]
    for env, table in _beyond_table(rows).items():
        lines += ["", f"**{env}** (mean [min, max] over seeds)", "",
                  "| " + " | ".join(table[0]) + " |", "|" + "---|" * len(table[0])]
        lines += ["| " + " | ".join(_md_escape(x) for x in row) + " |" for row in table[1:]]
    return lines


def write_markdown(study, path):
    b = study["budget"]
    lines = [f"# Study: budget `{b['name']}`", "",
             f"Command: `{study['command']}`; cells trained on commit(s) "
             f"{', '.join(f'`{c}`' for c in study['trained_on']) or 'none yet'}, table written on `{study['commit']}`"
             + (f", claims judged on `{study['judged_on']}`" if study.get("judged_on") else "") + "; "
             f"{study['seeds']} seed(s) per cell; written {study['written']}.", "",
             "| # | section | claim | metric | threshold | measured (mean [min, max] over seeds) | verdict |",
             "|---|---|---|---|---|---|---|"]
    for r in study["claims"]:
        lines.append("| " + " | ".join(_md_escape(x) for x in (r["claim"], r["section"], r["text"], r["metric"],
                                                                r["threshold"], r["measured"],
                                                                f"**{r['verdict']}**")) + " |")
    lines += _beyond_markdown(study.get("beyond") or [])
    lines += ["", "## Budget and deviations from the paper's settings", "",
              f"Preset `{b['preset']}`; env steps per seed: "
              + ", ".join(f"{k} {v:,}" for k, v in b["steps"].items()) + "; overrides: "
              + (", ".join(f"{k}={v}" for k, v in b["overrides"].items()) or "none") + ".", ""]
    lines += [f"- {d}" for d in b["deviations"]]
    lines += ["", "## Cells", "", "| cell | state | env steps | seeds | trained on | report | note |",
              "|---|---|---|---|---|---|---|"]
    for c in study["cells"]:
        rep = (f"[report]({c['report']})" + (" (stale)" if c.get("report_stale") else "")) if c["report"] else ""
        commits = ", ".join(f"`{x}`" for x in c.get("commits", []))
        lines.append(f"| {c['cell']} | {c['state']} | {c['env_steps']:,} / {c['total_steps']:,} | {c['seeds']} | "
                     f"{commits} | {rep} | {_md_escape(c['reason'] or '')} |")
    figs = study.get("figures", {})
    if figs:
        lines += ["", "## Training dynamics and skills", ""]
        for env, fs in figs.items():
            for name in fs:  # alt text: the figure's name (dynamics_ENV, skills_ENV__ALGO)
                lines.append(f"![{os.path.splitext(os.path.basename(name))[0]}]({name})")
    with open(path + ".tmp", "w") as f:
        f.write("\n".join(lines) + "\n")
    os.replace(path + ".tmp", path)


def write_html(study, out):
    from jaxskills.analysis import html

    verdicts = [[r["claim"], r["section"], r["text"], r["measured"], r["threshold"], r["verdict"]]
                for r in study["claims"]]
    b = study["budget"]
    sections = [{"title": "Claims", "text": f"Budget {b['name']} (preset {b['preset']}), {study['seeds']} "
                 f"seed(s) per cell, commit {study['commit']}. Command: {study['command']}",
                 "table": [["#", "section", "claim", "measured", "threshold", "verdict"]] + verdicts},
                *[{"title": f"Beyond the paper: {env}", "text": BEYOND_TEXT, "table": table}
                  for env, table in _beyond_table(study.get("beyond") or []).items()],
                {"title": "Deviations from the paper's settings", "text": "\n\n".join(b["deviations"])},
                {"title": "Cells", "table": [["cell", "state", "env steps", "seeds", "note"]]
                 + [[c["cell"], c["state"], f"{c['env_steps']:,} / {c['total_steps']:,}", c["seeds"],
                     c["reason"] or ""] for c in study["cells"]]}]
    for env, fs in study.get("figures", {}).items():
        imgs = [(os.path.basename(f), os.path.join(out, f)) for f in fs]
        claim_txt = [f"claim {r['claim']}: {r['verdict']} ({r['measured']})" for r in study["claims"]
                     if any(c.startswith(env + "/") for c in r["cells"])]
        sections.append({"title": env, "text": "\n\n".join(
            ([f"The paper: {PAPER_FIGURE[env]}"] if env in PAPER_FIGURE else []) + claim_txt), "images": imgs})
    return html.write_report(out, sections, title=f"jaxskills study ({b['name']} budget)", filename="study.html")


def write_outputs(budget, cell_cfgs, out, seeds):
    study = build_tables(budget, cell_cfgs, out, seeds, code_commit(short=True))
    img = os.path.join(out, "img")
    os.makedirs(img, exist_ok=True)
    figures = {}
    for env in dict.fromkeys(c.env for c, _ in cell_cfgs):
        cells = [c for c, _ in cell_cfgs if c.env == env and os.path.exists(os.path.join(c.run_dir, "metrics.jsonl"))]
        fs = []
        if cells:
            p = dynamics_figure(env, cells, os.path.join(img, f"dynamics_{env}.png"))
            if p:
                fs.append(os.path.relpath(p, out))
        for c in cells:
            f = os.path.join(img, f"skills_{c.slug}.png")
            if os.path.exists(f):
                fs.append(os.path.relpath(f, out))
        if fs:
            figures[env] = fs
    study["figures"] = figures
    write_json(os.path.join(out, "study.json"), study)
    write_markdown(study, os.path.join(out, "study.md"))
    write_html(study, out)
    return study


CELL_FILES = ("config.json", "run_info.json", "eval.json", "summary.json", "metrics.jsonl")


def export(out: str, dest: str, max_px: int = 900) -> list:
    """study.md, study.json, study_spec.json and img/*.png of the study in `out` into `dest`
    (figures shrunk to at most `max_px` on a side, in 256 colours), for committing next to the docs, and of each
    analysed cell its small files (`CELL_FILES` in cells/SLUG/, its analysis in analysis/SLUG.json:
    no checkpoints) so that `--continue-from dest` carries the finished cells to a study on
    another machine. Returns the files written."""
    from PIL import Image

    if not os.path.exists(os.path.join(out, "study.json")):
        raise StudyError(f"--export: {out} has no study.json yet (run the study first)")
    os.makedirs(os.path.join(dest, "img"), exist_ok=True)
    written = []
    for name in ("study.md", "study.json", "study_spec.json"):
        shutil.copyfile(os.path.join(out, name), os.path.join(dest, name))
        written.append(os.path.join(dest, name))
    for c in read_json(os.path.join(out, "study.json")).get("cells", []):
        if c["state"] != "analysed":
            continue
        slug = os.path.basename(c["run_dir"])
        os.makedirs(os.path.join(dest, "cells", slug), exist_ok=True)
        os.makedirs(os.path.join(dest, "analysis"), exist_ok=True)
        pairs = [(os.path.join(out, c["run_dir"], n), os.path.join(dest, "cells", slug, n)) for n in CELL_FILES]
        pairs.append((os.path.join(out, "analysis", slug + ".json"), os.path.join(dest, "analysis", slug + ".json")))
        for src, dst in pairs:
            if os.path.exists(src):
                shutil.copyfile(src, dst)
                written.append(dst)
    # the cells' reports stay in the study dir: name them there rather than link where they are not
    _unlink_reports(os.path.join(dest, "study.md"))
    for name in sorted(os.listdir(os.path.join(out, "img"))):
        if name.endswith(".png"):
            im = Image.open(os.path.join(out, "img", name))
            im.thumbnail((max_px, max_px))
            _palette(im).save(os.path.join(dest, "img", name), optimize=True)
            written.append(os.path.join(dest, "img", name))
    return written


def _palette(im):
    """`im` on white in 256 colours, undithered: the committed figures (plots and rendered frames)
    at a third of their RGBA size, with no difference one sees."""
    from PIL import Image

    rgba = im.convert("RGBA")
    flat = Image.alpha_composite(Image.new("RGBA", rgba.size, "white"), rgba).convert("RGB")
    return flat.quantize(256, method=Image.Quantize.MEDIANCUT, dither=Image.Dither.NONE)


def export_trained(out: str, dest: str) -> list:
    """Each trained cell of the study in `out` that is not analysed yet into dest/cells/SLUG: its
    small files (`CELL_FILES`) and its newest checkpoint without the replay buffer (the networks,
    optimisers and env states that the analysis reads: ~10 MB a seed at the gpu budget, where the
    buffer is ~250), so a cell trained on one machine is analysed on another (`--continue-from
    dest`). The study's settings go beside them. Returns the cell ids written."""
    from jaxskills.train.checkpoint import Checkpointer
    from jaxskills.train.trainer import read_newest

    spec = read_json(os.path.join(out, "study_spec.json"))
    study = read_json(os.path.join(out, "study.json"))
    if spec is None or study is None:
        raise StudyError(f"--export-trained: {out} is not a study dir with a table (run the study first)")
    done = []
    for c in study.get("cells", []):
        if c["state"] != "trained":
            continue
        run_dir = os.path.join(out, c["run_dir"])
        slug = os.path.basename(c["run_dir"])
        cell_dir = os.path.join(dest, "cells", slug)
        if os.path.exists(cell_dir):
            shutil.rmtree(cell_dir)
        os.makedirs(cell_dir)
        for n in CELL_FILES:
            if os.path.exists(os.path.join(run_dir, n)):
                shutil.copyfile(os.path.join(run_dir, n), os.path.join(cell_dir, n))
        _, _, got = read_newest(run_dir)
        if got is None:
            raise StudyError(f"--export-trained: {run_dir} has no usable checkpoint")
        step, ts, meta = got
        ck = Checkpointer(os.path.join(cell_dir, "checkpoints"), keep=1, save_buffer=False)
        try:
            ck.save(step, ts, meta["config"], {k: v for k, v in meta.items() if k not in ("step", "config", "has_buffer")})
        finally:
            ck.close()
        done.append(c["cell"])
    if done:
        write_json(os.path.join(dest, "study_spec.json"), spec)
    return done


def carried_cells(src: str, spec: dict, cells) -> list:
    """The cells `continue_from` would carry from the export `src`: its analysed cells (an
    `--export`) or trained ones with their checkpoint (an `--export-trained`) where the study dir
    has no run dir of theirs yet (what `--plan --continue-from` counts as done). The export's
    settings must be this study's."""
    theirs = read_json(os.path.join(src, "study_spec.json"))
    if theirs is None:
        raise StudyError(f"--continue-from {src}: no study_spec.json there (not an --export of a study)")
    if theirs != spec:
        raise StudyError(f"--continue-from {src} holds a study with {theirs}; this command asks for {spec}")
    return [c for c in cells if os.path.isdir(os.path.join(src, "cells", c.slug)) and not os.path.exists(c.run_dir)]


def carried_state(src: str, cell) -> str:
    """The state a cell carried from the export `src` has: "trained" where it came with its
    checkpoint (an `--export-trained`, analysed after carrying), else "analysed"."""
    return "trained" if os.path.isdir(os.path.join(src, "cells", cell.slug, "checkpoints")) else "analysed"


def continue_from(src: str, out: str, spec: dict, cells) -> list:
    """The analysed cells of an export (`--export`'s cells/ and analysis/) put into the study dir
    `out` where it has no run dir of theirs yet, with their skills figure: the study then counts
    them as analysed and trains the rest. The trained cells of an `--export-trained` come with
    their checkpoint and are analysed here. The export's settings must be this study's. Returns
    the cell ids carried."""
    carried = []
    for cell in carried_cells(src, spec, cells):
        have = os.path.join(src, "cells", cell.slug)
        os.makedirs(cell.run_dir)
        for n in CELL_FILES:
            if os.path.exists(os.path.join(have, n)):
                shutil.copyfile(os.path.join(have, n), os.path.join(cell.run_dir, n))
        if carried_state(src, cell) == "trained":  # to be analysed here
            shutil.copytree(os.path.join(have, "checkpoints"), os.path.join(cell.run_dir, "checkpoints"))
            carried.append(cell.id)
            continue
        os.makedirs(os.path.dirname(analysis_path(cell)), exist_ok=True)
        shutil.copyfile(os.path.join(src, "analysis", cell.slug + ".json"), analysis_path(cell))
        fig = os.path.join(src, "img", f"skills_{cell.slug}.png")
        if os.path.exists(fig):
            os.makedirs(os.path.join(out, "img"), exist_ok=True)
            shutil.copyfile(fig, os.path.join(out, "img", os.path.basename(fig)))
        carried.append(cell.id)
    return carried


def rejudge(dest: str) -> dict:
    """The claims of a written (or exported) table judged again from its per-seed records
    (study.json's per_cell) under the current `claims.py`: study.json and study.md rewritten in
    place, nothing trained or analysed."""
    from jaxskills.analysis import claims

    study = read_json(os.path.join(dest, "study.json"))
    if not study or "per_cell" not in study:
        raise StudyError(f"--rejudge: {dest} has no study.json with per-seed records")
    study["claims"] = claims.evaluate_claims(study["per_cell"])
    study["beyond"] = claims.beyond_paper(study["per_cell"])
    study["judged_on"] = code_commit(short=True)
    write_json(os.path.join(dest, "study.json"), study)
    write_markdown(study, os.path.join(dest, "study.md"))
    _unlink_reports(os.path.join(dest, "study.md"))  # an export's reports stayed in the study dir
    return study


def _unlink_reports(md):
    """The table's report links whose file is not beside it (an export's: the reports stay in
    the study dir) written as the study-dir path they had."""
    root = os.path.dirname(md)
    with open(md) as f:
        text = re.sub(r"\[report\]\((runs/[^)]+)\)",
                      lambda m: m.group(0) if os.path.exists(os.path.join(root, m.group(1)))
                      else f"`{m.group(1)}` (study dir)", f.read())
    with open(md, "w") as f:
        f.write(text)
