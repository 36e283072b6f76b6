"""`python -m jaxskills.report RUN_DIR` on tiny runs: files, images, the page in Chromium."""
import json
import os
import subprocess
import sys

import numpy as np
import pytest

from tests.test_analysis import CHROMIUM, _chromium, _loaded
from tests.test_cli import assert_strict_json_tree

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
FAST = ["--escape-steps", "10", "--escape-random", "2", "--untrained-steps", "10",
        "--untrained-episodes", "4", "--gif-skills", "2", "--gif-frames", "6",
        "--frame-height", "72", "--frame-width", "96", "--row-frames", "4", "--quiet"]


def _pixels(path):
    from PIL import Image

    return np.asarray(Image.open(path).convert("RGB"), np.float64)


def _gif_frames(path):
    from PIL import Image, ImageSequence

    return [np.asarray(f.convert("RGB"), np.float64) for f in ImageSequence.Iterator(Image.open(path))]


@pytest.fixture(scope="module")
def maze_run(tmp_path_factory):
    """A tiny trained DIAYN run on the bottleneck maze (the buffer's fill-up, then 2 logging
    intervals), then its report."""
    from jaxskills.analysis.report import main
    from jaxskills.train.config import make_config
    from jaxskills.train.loop import train

    d = str(tmp_path_factory.mktemp("maze") / "run")
    cfg = make_config("demo", "maze_square_bottleneck", num_skills=3, num_envs=8,
                      total_steps=128, log_every=64, hidden=(16,), disc_hidden=(16,),
                      episode_length=30, batch_size=16, min_replay=64, buffer_size=512)
    train(cfg, d, quiet=True)
    assert main([d, *FAST]) == 0
    with open(os.path.join(d, "summary.json")) as f:
        return d, json.load(f)


def test_report_writes_page_summary_and_figures(maze_run):
    d, s = maze_run
    assert os.path.exists(os.path.join(d, "report.html"))
    K = 3
    assert s["num_skills"] == K and len(s["per_skill"]) == K and s["renderer"] == "matplotlib"
    for name in ("skills", "final_poses", "training", "return", "velocity", "xy", "escape",
                 "gif_0", "gif_1"):
        assert os.path.exists(os.path.join(d, s["files"][name])), name
    assert "gif_2" not in s["files"]  # --gif-skills 2
    c = s["classification"]
    assert c["n_options"] == K and 0 <= c["static"] <= K and 0 <= c["reachable_untrained"] <= K
    assert c["unrecoverable"] + c["semi-recoverable"] + c["recoverable"] == K
    assert c["semi-recoverable"] == 0  # no torso: position only
    assert "options end in states" in c["text"] and "reached with no training" in c["text"]
    row = s["per_skill"][0]
    for k in ("return", "x_velocity", "disc_acc", "static", "reachable_untrained",
              "recoverability", "skills_max_position", "random_max_position", "unique_cells"):
        assert k in row, k
    cov = s["coverage"]
    assert cov["unique_cells"] >= 1 and 0.0 <= cov["frac_outside_start_room"] <= 1.0
    assert s["options"]["escape_steps"] == 10 and s["checkpoint_step"] == 56 + 128  # the fill-up, 2 intervals
    page = open(os.path.join(d, "report.html"), encoding="utf-8").read()
    assert "final disc_acc" in page and "final fresh_acc" not in page  # DIAYN: no option ends
    assert "summary.json" in assert_strict_json_tree(d)


def test_a_report_of_options_that_chain_rolls_them_out_chained(tmp_path):
    """VIC's options end every --option-length steps: besides every option held for a whole
    episode, the report rolls out K episodes with options chained from the prior, as in
    training, and its page says what they do. A DIAYN run (maze_run) has no such section."""
    from jaxskills.analysis.report import make_report
    from jaxskills.train.config import make_config
    from jaxskills.train.loop import train

    d = str(tmp_path / "vic")
    cfg = make_config("demo", "maze_square_bottleneck", algo="vic", num_skills=3, num_envs=8, total_steps=128,
                      log_every=64, hidden=(16,), disc_hidden=(16,), episode_length=30, option_length=10,
                      batch_size=16, min_replay=64, buffer_size=512)
    train(cfg, d, quiet=True)
    s = make_report(d, escape_steps=10, escape_random=2, untrained_steps=10, untrained_episodes=4,
                    gif_skills=0, frame_height=48, frame_width=64, row_frames=3, quiet=True)
    ch = s["chained"]
    assert ch["episodes"] == 3 and ch["steps"] == 30 and ch["options_per_episode"] == [3, 3, 3]
    assert 1 <= ch["distinct_options"] <= 3 and 0 <= ch["static"] <= 3 and len(ch["x_velocity"]) == 3
    assert ch["unique_cells"] >= 1 and 0.0 <= ch["frac_outside_start_room"] <= 1.0
    assert "Options chained as in training" in open(os.path.join(d, "report.html"), encoding="utf-8").read()
    assert _pixels(os.path.join(d, s["files"]["chained"])).std() > 5  # drawn, not blank
    # episodes of one option's length: chaining is holding, so the report does not roll it twice
    short = make_report(d, steps=10, out=str(tmp_path / "short"), escape_steps=10, escape_random=2,
                        untrained_steps=10, untrained_episodes=4, gif_skills=0, frame_height=48,
                        frame_width=64, row_frames=3, quiet=True)
    assert short["chained"] is None and "chained" not in short["files"]


def test_maze_diayn_report_has_no_chained_rollouts(maze_run):
    assert maze_run[1]["chained"] is None


def test_images_nonblank_and_frames_change(maze_run):
    d, s = maze_run
    for name, rel in s["files"].items():
        px = _pixels(os.path.join(d, rel))
        assert px.std() > 5, name  # not blank
    # the skills move (tiny policies saturate): their GIF frames change over the episode
    diffs = []
    for k in range(2):
        fr = _gif_frames(os.path.join(d, s["files"][f"gif_{k}"]))
        assert len(fr) >= 2
        diffs.append(max(np.abs(f - fr[0]).mean() for f in fr[1:]))
    assert max(diffs) > 0.5, diffs
    # Fig. 1: the columns of a row differ (t=0 vs the end of the episode)
    px = _pixels(os.path.join(d, s["files"]["skills"]))
    h, w = px.shape[:2]
    first, last = px[: h // 3, : w // 4], px[: h // 3, w - w // 4:]
    assert np.abs(first - last).mean() > 0.5


def test_report_cli_help():
    r = subprocess.run([sys.executable, "-m", "jaxskills.report", "--help"], cwd=ROOT,
                       capture_output=True, text=True, timeout=60,
                       env={**os.environ, "PYTHONPATH": ROOT})
    assert r.returncode == 0 and "--escape-steps" in r.stdout and "(default: 100)" in r.stdout


def test_report_refuses_non_run_dir(tmp_path):
    from jaxskills.analysis.report import main

    assert main([str(tmp_path), "--quiet"]) == 2
    assert os.listdir(tmp_path) == []  # no report/ made before refusing (tests/test_cli.py: every case)


def test_escape_window_and_figure_fit_the_env():
    """50-step episodes: a 50-step escape window by default (not 100); the figure of a point
    (no torso) says position, and its title lies inside the figure."""
    from jaxskills.analysis.report import DEFAULTS, escape_figure, escape_steps
    from jaxskills.train.config import make_config

    cfg = make_config("demo", "maze_square_bottleneck")
    o = dict(DEFAULTS)
    assert escape_steps(o, cfg) == 50 and escape_steps(dict(o, escape_steps=7), cfg) == 7
    assert escape_steps(o, make_config("demo", "halfcheetah")) == 100
    K = 10
    esc = {n: {"position": np.random.default_rng(0).uniform(size=(K, 3))} for n in ("skills", "random")}
    fig = escape_figure(esc, dict(o, escape_steps=50), torso=False)
    fig.canvas.draw()
    title = fig.axes[0].title
    assert "torso" not in title.get_text() and "within 50 steps" in title.get_text()
    box, page = title.get_window_extent(), fig.bbox
    assert box.x0 >= page.x0 and box.x1 <= page.x1 and box.y1 <= page.y1, (box, page)


def test_a_constant_metric_is_a_flat_line_without_offset():
    """A uniform prior's entropy (log 10, float rounding of 2e-7) is drawn flat, titled with its
    value, with no offset notation on its axis; a varying metric keeps its curve."""
    from jaxskills.analysis.plots import plot_curve, plt

    fig, (a, b) = plt.subplots(1, 2)
    v = float(np.log(10))
    title = plot_curve(a, [(i, v - (2e-7 if i % 2 else 0)) for i in range(10)], "prior_entropy")
    assert title == "prior_entropy (constant: 2.303)"
    assert plot_curve(b, [(i, float(i)) for i in range(10)], "disc_loss") == "disc_loss"
    fig.canvas.draw()
    lo, hi = a.get_ylim()
    assert hi - lo > 0.1 and a.yaxis.get_offset_text().get_text() == ""
    assert np.ptp(a.lines[0].get_ydata()) == 0 and np.ptp(b.lines[0].get_ydata()) == 9
    plt.close(fig)


@pytest.mark.parametrize("env", ["grid_four_rooms", "maze_four_rooms", "maze_square_bottleneck"])
def test_eval_json_and_the_report_use_the_same_start_room(env):
    """eval.json's frac_outside_start_room (`Trainer.evaluate`) and the report's (`start_room_fn`)
    come from the env's one `in_start_room`, also in the four-rooms grid and maze."""
    from jaxskills.envs.coverage import position_metrics
    from jaxskills.envs import make_base_env
    from jaxskills.analysis.report import start_room_fn

    e = make_base_env(env)
    room = start_room_fn(e)
    assert room is not None
    start = np.asarray(e.start, np.float32)
    assert bool(room(start)) and not bool(room(start + 5.0))
    if env == "grid_four_rooms":  # (one compile of the evaluation)
        from jaxskills.train.trainer import Trainer
        from tests.conftest import tiny

        tr = Trainer(tiny(env=env, num_skills=2, num_envs=2, episode_length=10))
        ev = tr.evaluate(tr.init(), metrics=position_metrics)
        want = np.mean(~room(np.asarray(ev["final_pos"])))
        assert float(ev["frac_outside_start_room"]) == pytest.approx(want)


@pytest.mark.skipif(not os.path.exists(CHROMIUM),
                    reason="needs /usr/bin/chromium (apt-get install -y chromium)")
def test_report_page_in_headless_chromium(maze_run, tmp_path):
    d, s = maze_run
    page = os.path.join(d, "report.html")
    n = open(page, encoding="utf-8").read().count("<img")
    assert n == len(s["files"])  # every figure and GIF is on the page
    assert _loaded(page, tmp_path) == (n, n)
    shot = tmp_path / "shot.png"
    _chromium(f"file://{os.path.abspath(page)}", tmp_path, f"--screenshot={shot}",
              "--window-size=1200,1600")
    assert shot.exists() and _pixels(shot).std() > 5
    keep = os.environ.get("JAXSKILLS_TEST_ARTIFACTS")
    if keep:
        import shutil

        shutil.copy(shot, os.path.join(keep, "report_shot.png"))


def test_brax_report_renders_mujoco_frames(tmp_path):
    """An untrained inverted-pendulum checkpoint: MuJoCo frames, torso recorded (one compile)."""
    pytest.importorskip("mujoco")
    from jaxskills.analysis.report import main
    from jaxskills.train.checkpoint import Checkpointer
    from jaxskills.train.config import config_dict, make_config
    from jaxskills.train.trainer import Trainer

    d = tmp_path / "run"
    cfg = make_config("demo", "inverted_pendulum", num_skills=2, num_envs=2, hidden=(8,),
                      disc_hidden=(8,), episode_length=12, batch_size=4, min_replay=4,
                      buffer_size=8)
    tr = Trainer(cfg)
    ck = Checkpointer(str(d / "checkpoints"))
    ck.save(0, tr.init(0), config_dict(cfg))
    ck.close()
    with open(d / "config.json", "w") as f:
        json.dump(config_dict(cfg), f)
    assert main([str(d), "--untrained", "init", "--no-escape-skills", "--escape-random", "0",
                 "--gif-skills", "1", "--gif-frames", "4", "--frame-height", "64",
                 "--frame-width", "80", "--row-frames", "3", "--quiet"]) == 0
    s = json.load(open(d / "summary.json"))
    assert s["renderer"] == "mujoco" and s["classification"]["has_torso"]
    assert "training" not in s["files"]  # no metrics.jsonl: no curves, no failure
    fr = _gif_frames(d / s["files"]["gif_0"])
    assert len(fr) == 4 and all(f.std() > 5 for f in fr)
    assert _pixels(d / s["files"]["final_poses"]).std() > 5
