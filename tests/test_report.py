"""`python -m jaxskills.report RUN_DIR` on tiny runs: files, images, the page in Chromium."""
import json
import os
import subprocess
import sys

import numpy as np
import pytest

from tests.test_analysis import CHROMIUM, _chromium, _loaded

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
    from jaxskills.report import main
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
    from jaxskills.report import main

    assert main([str(tmp_path), "--quiet"]) == 2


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
    from jaxskills.report import main
    from jaxskills.train.checkpoint import Checkpointer
    from jaxskills.train.config import make_config
    from jaxskills.train.loop import config_dict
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
