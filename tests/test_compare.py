"""`python -m jaxskills.compare`: final metrics per run and seed, curves with min-max bands over
seeds, one-line errors for what is not a run dir. The runs are written by hand (the files a run
writes, in their formats), so every expected number is known."""
import json
import os
import subprocess
import sys

import numpy as np
import pytest

from jaxskills import compare
from jaxskills.analysis import plots

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def _run(d, algo, seeds, rows, ev):
    os.makedirs(d)
    with open(os.path.join(d, "config.json"), "w") as f:
        json.dump({"algo": algo, "env": "maze_open", "seed": 3, "num_seeds": seeds}, f)
    with open(os.path.join(d, "metrics.jsonl"), "w") as f:
        f.writelines(json.dumps(r) + "\n" for r in rows)
    with open(os.path.join(d, "eval.json"), "w") as f:
        json.dump(ev, f)
    return str(d)


@pytest.fixture
def runs(tmp_path):
    two = _run(tmp_path / "a" / "diayn", "diayn", 2, [
        {"env_steps": 100, "disc_acc": 0.2, "disc_acc_seeds": [0.1, 0.3], "ep_return": 1.0, "ep_return_seeds": [0.0, 2.0]},
        {"env_steps": 200, "disc_acc": 0.5, "disc_acc_seeds": [0.4, 0.6], "ep_return": None, "ep_return_seeds": [None, None]},
    ], {"return": [0, 0], "per_seed": [{"return": [1.0, 3.0], "disc_acc": [0.5, 1.0]},
                                       {"return": [5.0, 7.0], "disc_acc": [0.0, 0.0]}]})
    one = _run(tmp_path / "b" / "vic", "vic", 1, [
        {"env_steps": 100, "disc_acc": 0.9, "ep_return": 4.0}, {"env_steps": 300, "disc_acc": 0.7},
    ], {"return": [2.0, 4.0], "disc_acc": [1.0, 1.0], "coverage_cells": 12})
    return two, one


def test_table_per_run_and_seed(runs):
    rows = compare.compare(list(runs))["rows"]
    by = {(r["run"], r["seed"]): r for r in rows}
    assert list(by) == [("diayn", 3), ("diayn", 4), ("diayn", "mean"), ("vic", 3)]
    assert by["diayn", 3]["disc_acc"] == 0.4 and by["diayn", 4]["disc_acc"] == 0.6
    assert by["diayn", 3]["ep_return"] == 0.0 and by["diayn", 4]["ep_return"] == 2.0  # last finite value
    assert by["diayn", 3]["eval_return"] == 2.0 and by["diayn", 4]["eval_return"] == 6.0
    assert by["diayn", "mean"]["disc_acc"] == pytest.approx(0.5) and by["diayn", "mean"]["eval_return"] == 4.0
    assert by["vic", 3]["disc_acc"] == 0.7 and by["vic", 3]["ep_return"] == 4.0 and by["vic", 3]["env_steps"] == 300
    assert by["vic", 3]["eval_coverage_cells"] == 12 and by["diayn", 3]["eval_coverage_cells"] is None


def test_command_prints_markdown_and_writes_out(runs, tmp_path):
    out = tmp_path / "cmp"
    r = subprocess.run([sys.executable, "-m", "jaxskills.compare", *runs, "--out", str(out)], cwd=ROOT,
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    lines = r.stdout.strip().splitlines()
    assert lines[0].startswith("| run | algo | env | seed | env steps | disc acc |") and len(lines) == 2 + 4
    assert "| diayn | diayn | maze_open | 4 | 200 | 0.6 |" in r.stdout
    assert (out / "compare.md").read_text() == r.stdout
    got = json.loads((out / "compare.json").read_text())
    assert [row["seed"] for row in got["rows"]] == [3, 4, "mean", 3]
    from PIL import Image

    assert Image.open(out / "curves.png").size[0] > 100
    # the same folder name twice: the paths tell them apart
    assert compare.labels_of(["x/run", "y/run", "z/other"]) == ["x/run", "y/run", "other"]


def test_a_path_that_is_not_a_run_is_one_line(runs, tmp_path):
    (tmp_path / "project").mkdir()
    (tmp_path / "project" / "data.csv").write_text("1,2\n")
    (tmp_path / "broken").mkdir()
    (tmp_path / "broken" / "config.json").write_text("{not json")
    out = tmp_path / "cmp"
    for bad, why in ((tmp_path / "project", "no config.json"), (tmp_path / "nowhere", "no such directory"),
                     (tmp_path / "broken", "unreadable config.json")):
        r = subprocess.run([sys.executable, "-m", "jaxskills.compare", runs[0], str(bad), "--out", str(out)],
                           cwd=ROOT, capture_output=True, text=True, timeout=120)
        assert r.returncode == 2 and r.stderr.strip() == f"error: {bad}: " + (
            f"not a run dir ({why})" if "config" in why else why), r.stderr
        assert not out.exists() and r.stdout == ""


def test_band_points_are_min_mean_max_over_seeds():
    rows = [{"env_steps": 10, "k_seeds": [1.0, 3.0, None]}, {"env_steps": 20, "k": 5.0},
            {"env_steps": 30, "k_seeds": [None, None]}, {"env_steps": 40}]
    x, lo, mid, hi = plots.band_points(rows, "k")
    np.testing.assert_array_equal(x, [10, 20])
    np.testing.assert_array_equal(np.stack([lo, mid, hi]), [[1.0, 5.0], [2.0, 5.0], [3.0, 5.0]])


def test_band_figure_keeps_each_runs_colour_and_names_every_run(tmp_path, monkeypatch):
    """A run missing from a panel (METRA logs no discriminator) must not shift the others'
    colours there, and the legend names it though the first panel does not draw it."""
    from jaxskills.analysis import plots

    rows = lambda *keys: [{"env_steps": s, **{k: float(s) for k in keys}} for s in (1, 2, 3)]  # noqa: E731
    series = {"diayn": rows("log_q_mean", "entropy"), "metra": rows("entropy"),
              "vic": rows("log_q_mean", "entropy")}
    figs = []
    monkeypatch.setattr(plots.plt, "close", figs.append)
    assert plots.band_figure(series, (("log q", ("log_q_mean",)), ("entropy", ("entropy",))),
                             tmp_path / "f.png")
    first, second = figs[0].axes
    colour = lambda ax: {ln.get_label(): ln.get_color() for ln in ax.get_lines()}  # noqa: E731
    assert set(colour(first)) == {"diayn", "vic"} and set(colour(second)) == {"diayn", "metra", "vic"}
    assert colour(first)["vic"] == colour(second)["vic"] != colour(second)["metra"]
    assert [t.get_text() for t in first.get_legend().get_texts()] == ["diayn", "metra", "vic"]
    # a metric logged only as null (no episode has ended yet) gets no empty panel
    unended = {k: [dict(r, ep_return=None) for r in rows] for k, rows in series.items()}
    plots.band_figure(unended, (("entropy", ("entropy",)), ("return", ("ep_return",))), tmp_path / "g.png")
    assert [ax.get_title() for ax in figs[-1].axes] == ["entropy"]
