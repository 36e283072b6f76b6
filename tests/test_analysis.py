"""Tests of jaxskills.analysis: rendering, skill classification, plots and the HTML report."""
import os
import re
import shutil
import subprocess

import numpy as np
import pytest

from jaxskills.analysis import classify, html, plots, render

CHROMIUM = "/usr/bin/chromium"


@pytest.fixture(scope="module")
def cheetah_sys():
    from brax.envs import half_cheetah
    from brax.io import mjcf

    return mjcf.load(os.path.join(os.path.dirname(half_cheetah.__file__),
                                  "assets", "half_cheetah.xml"))


@pytest.fixture(scope="module")
def cheetah_frames(cheetah_sys):
    m = cheetah_sys.mj_model
    q = np.tile(m.qpos0, (4, 1))
    q[1:, 2:] += np.random.default_rng(0).normal(0, 0.6, (3, m.nq - 2))  # perturb pose
    return render.render_trajectory(cheetah_sys, q, height=96, width=128)


# --- rendering -------------------------------------------------------------------------------
def test_render_frames_nonblank_and_change(cheetah_frames):
    f = cheetah_frames
    assert f.shape == (4, 96, 128, 3) and f.dtype == np.uint8
    assert all(fr.astype(float).var() > 0 for fr in f)
    diffs = [np.abs(f[t + 1].astype(int) - f[t]).mean() for t in range(3)]
    assert min(diffs) > 0.5, diffs


def test_tracking_camera_keeps_torso_in_view(cheetah_sys):
    """The torso moved 20 m along x still shows; a fixed free camera would lose it."""
    m = cheetah_sys.mj_model
    q = np.tile(m.qpos0, (2, 1))
    q[1, 0] = 20.0

    def body_pixels(track):  # the body is brown: reddish, darkish pixels near the centre
        f = render.render_trajectory(cheetah_sys, q, 64, 64, track=track)
        c = f[:, 16:48, 16:48].astype(int)
        return ((c[..., 0] - c[..., 2] > 10) & (c.sum(-1) < 400)).sum((1, 2))

    tracked, fixed = body_pixels(True), body_pixels(False)
    assert tracked[0] > 20 and tracked[1] > 20, tracked
    assert fixed[1] < 5, fixed  # control: without tracking the torso leaves the view


def test_default_camera_is_side_on(cheetah_sys):
    """The frames view HalfCheetah side-on (the paper's Fig. 1): MuJoCo's own scene camera looks
    along +y, level, whatever the torso's position (no GL needed)."""
    import mujoco

    m = cheetah_sys.mj_model
    d = mujoco.MjData(m)
    mujoco.mj_forward(m, d)
    cam = render.tracking_camera()
    cam.lookat[:] = d.xpos[1]
    scn = mujoco.MjvScene(m, maxgeom=100)
    mujoco.mjv_updateScene(m, d, mujoco.MjvOption(), None, cam, mujoco.mjtCatBit.mjCAT_ALL, scn)
    fwd = np.asarray(scn.camera[0].forward, np.float64)
    assert np.allclose(fwd / np.linalg.norm(fwd), [0.0, 1.0, 0.0], atol=1e-6), fwd
    assert np.allclose(render.view_direction(cam), fwd / np.linalg.norm(fwd), atol=1e-6)


def test_side_on_frame_shows_the_body_lengthwise(cheetah_sys):
    """Rendered side-on, the cheetah at rest spans its whole length across the frame (over a third
    of its width); seen from the front (azimuth 0, along x) it is a narrow upright shape: the check
    tells the two apart."""
    q = cheetah_sys.mj_model.qpos0[None]

    def box(camera):
        try:
            f = render.render_trajectory(cheetah_sys, q, 120, 160, camera=camera)[0].astype(int)
        except RuntimeError as e:  # render._make_renderer: neither EGL nor OSMesa
            pytest.skip(str(e).splitlines()[0])
        body = (f[..., 0] - f[..., 2] > 10) & (f.sum(-1) < 400)  # brown, darkish pixels
        rows, cols = np.nonzero(body)
        spread = lambda v: np.subtract(*np.percentile(v, [95, 5]))  # noqa: E731 - robust to stray pixels
        return spread(cols), spread(rows)

    w, h = box(None)
    assert w > 160 / 3, (w, h)
    fw, fh = box(render.tracking_camera(azimuth=0.0))
    assert fw < w / 4, (fw, fh, w)


def test_render_rejects_wrong_qpos(cheetah_sys):
    with pytest.raises(ValueError):
        render.render_trajectory(cheetah_sys, np.zeros((2, 3)), 32, 32)
    with pytest.raises(TypeError):
        render.mj_model_of(object())


def test_gif_and_figures(tmp_path, cheetah_frames):
    from PIL import Image

    g = render.save_gif(cheetah_frames, tmp_path / "a.gif", fps=10)
    im = Image.open(g)
    assert im.n_frames == 4 and im.size == (128, 96)
    rows = render.skill_rows_figure([cheetah_frames, cheetah_frames[::-1]], tmp_path / "r.png", 3)
    grid = render.final_pose_grid(cheetah_frames, tmp_path / "g.png", n_cols=3)
    for p in (rows, grid):
        assert np.asarray(Image.open(p).convert("L")).std() > 5


# --- classification --------------------------------------------------------------------------
def test_is_static():
    rng = np.random.default_rng(0)
    T, D = 100, 17
    const = np.ones((T, D)) + 1e-4 * rng.normal(size=(T, D))
    t = np.arange(T)[:, None] * 0.05
    moving = np.sin(3 * t + np.arange(D))  # oscillating in place: not static
    drift = np.ones((T, D)) + np.linspace(0, 3, T)[:, None]  # slow drift: not static
    settles = np.concatenate([rng.normal(size=(T // 2, D)), np.zeros((T // 2, D))])
    assert classify.is_static(const)
    assert not classify.is_static(moving)
    assert not classify.is_static(drift)
    assert classify.is_static(settles, frac=0.5) and not classify.is_static(settles, frac=0.8)
    batch = classify.is_static(np.stack([const, moving]))
    assert batch.tolist() == [True, False]


def test_reachable_untrained():
    rng = np.random.default_rng(1)
    untrained = rng.normal(size=(500, 6))
    near = untrained[:3] + 0.01
    far = np.full((2, 6), 6.0)
    ok, dist, thr = classify.reachable_untrained(np.concatenate([near, far]), untrained)
    assert ok.tolist() == [True, True, True, False, False]
    assert dist.shape == (5,) and dist[3] > thr > dist[0]
    ok2, _, thr2 = classify.reachable_untrained(far, untrained, threshold=100.0)
    assert ok2.all() and thr2 == 100.0


def test_torso_changes_and_recoverability():
    T = 5
    pos = np.zeros((T, 3))
    pos[:, 0] = np.linspace(0, 2, T)  # moves 2 m forward
    pos[:, 2] = 0.6
    rot = np.tile([1.0, 0, 0, 0], (T, 1))
    a = np.pi / 2  # last step pitched 90 degrees
    rot[-1] = [np.cos(a / 2), 0, np.sin(a / 2), 0]
    ch = classify.torso_changes(pos=pos, rot=rot)
    assert np.isclose(ch["position"], 2.0) and np.isclose(ch["height"], 0.0)
    assert np.isclose(ch["orientation"], a)

    class X:  # brax-like pipeline states: x.pos [T, nbody, 3], torso = body 0
        pass

    s = X()
    s.x = X()
    s.x.pos = np.stack([pos, pos + 5], 1)
    s.x.rot = np.stack([rot, rot], 1)
    assert np.isclose(classify.torso_changes(s)["position"], 2.0)

    changes = {  # 4 settled states x 2 controllers (e.g. a skill and a random policy)
        "position": [[0.0, 0.1], [2.0, 0.0], [0.0, 0.0], [0.1, 1.0]],
        "height": [[0.0, 0.0], [0.0, 0.0], [0.3, 0.0], [0.0, 0.0]],
        "orientation": [[0.0, 0.1], [0.0, 0.0], [0.0, 0.0], [0.0, 0.9]],
    }
    got = classify.recoverability(changes).tolist()
    assert got == ["unrecoverable", "semi-recoverable", "semi-recoverable", "recoverable"]
    # raising the position threshold makes the mover semi-recoverable
    got = classify.recoverability(changes, {"position": 5.0}).tolist()
    assert got == ["unrecoverable", "unrecoverable", "semi-recoverable", "semi-recoverable"]


def test_summarize():
    s = classify.summarize({
        "static": [True] * 19 + [False],
        "reachable_untrained": [True] * 11 + [False] * 9,
        "recoverability": ["unrecoverable"] * 9 + ["semi-recoverable"] * 6 + ["recoverable"] * 5,
    })
    assert (s["n_options"], s["static"], s["reachable_untrained"]) == (20, 19, 11)
    assert (s["unrecoverable"], s["semi-recoverable"], s["recoverable"]) == (9, 6, 5)
    assert s["text"] == ("19 of 20 options static; 11 reachable untrained; "
                         "9 unrecoverable, 6 semi-recoverable, 5 recoverable")


# --- plots and report ------------------------------------------------------------------------
@pytest.fixture(scope="module")
def report(tmp_path_factory, cheetah_frames):
    d = tmp_path_factory.mktemp("run")
    rows = [{"env_steps": 1000 * i, "disc_loss": 3.9 / (i + 1), "disc_acc": i / 10, "tag": "x"}
            for i in range(10)]
    imgs = [
        plots.plot_training_curves(rows, None, d / "curves.png"),
        plots.plot_per_skill_bars(np.random.default_rng(0).normal(size=(5, 3)), "return",
                                  d / "bars.png"),
        plots.plot_xy_traces([np.cumsum(np.ones((20, 2)), 0), np.zeros((20, 2))], d / "xy.png"),
        render.draw_2d_states(np.random.default_rng(0).normal(size=(30, 2)), d / "maze.png",
                              segments=[[[0, 0], [0, 1]]], layout=np.eye(3)),
        render.save_gif(cheetah_frames, d / "skill.gif"),
    ]
    summary = classify.summarize({"static": [True, False], "reachable_untrained": [True, True]})
    sections = [
        {"title": "Training", "text": "Curves <of> the run.", "images": imgs[:2]},
        {"title": "Skills", "images": [("x-y traces", imgs[2]), ("maze", imgs[3]),
                                       ("skill 0", imgs[4])],
         "table": [{"skill": 0, "return": 1.5}, {"skill": 1, "return": float("nan")}]},
        {"title": "Classification", "text": summary["text"], "table": summary},
    ]
    html.write_summary(d, {"classes": summary, "x": np.float32(np.nan), "a": np.arange(3)})
    return html.write_report(d, sections), imgs


def test_plot_training_curves_selects_keys(tmp_path):
    with pytest.raises(ValueError):
        plots.plot_training_curves([{"env_steps": 1, "tag": "a"}], None, tmp_path / "c.png")
    # NaN (no option ended in that interval): skipped, so the line joins the intervals that have one
    rows = [{"env_steps": 10 * i, "fresh_acc": v} for i, v in enumerate([0.5, float("nan"), 0.7, "x"])]
    assert plots.curve_points(rows, "fresh_acc") == [(0, 0.5), (20, 0.7)]
    assert os.path.getsize(plots.plot_training_curves(rows, ["fresh_acc"], tmp_path / "c.png")) > 1000


def test_report_embeds_every_image(report):
    path, imgs = report
    page = open(path, encoding="utf-8").read()
    uris = re.findall(r'<img src="(data:image/[a-z+]+;base64,[^"]+)"', page)
    assert len(uris) == len(imgs) == page.count("<img")
    for p in imgs:
        assert html.data_uri(p) in page
    assert "Curves &lt;of&gt; the run." in page and "<th>return</th>" in page
    import json

    s = json.load(open(os.path.join(os.path.dirname(path), "summary.json")))
    assert s["x"] is None and s["a"] == [0, 1, 2] and s["classes"]["static"] == 1


def _chromium(url, tmp_path, *extra):
    flags = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
             "--disable-background-networking", "--disable-component-update", "--disable-sync",
             f"--user-data-dir={tmp_path / 'profile'}", "--virtual-time-budget=3000"]
    r = subprocess.run([CHROMIUM, *flags, *extra, url], capture_output=True, text=True,
                       timeout=60, cwd=tmp_path)
    return r.stdout


_PROBE = ("<script>window.addEventListener('load',()=>{const a=[...document.images];"
          "document.body.setAttribute('data-loaded',a.filter(i=>i.complete&&i.naturalWidth>0)"
          ".length+'/'+a.length)});</script></body>")


def _loaded(page_path, tmp_path):
    probe = tmp_path / "probe.html"
    probe.write_text(open(page_path, encoding="utf-8").read().replace("</body>", _PROBE))
    m = re.search(r'data-loaded="(\d+)/(\d+)"', _chromium(probe.as_uri(), tmp_path, "--dump-dom"))
    assert m, "chromium did not run the probe"
    return int(m.group(1)), int(m.group(2))


@pytest.mark.skipif(not os.path.exists(CHROMIUM),
                    reason="needs /usr/bin/chromium (apt-get install -y chromium)")
def test_report_loads_in_headless_chromium(report, tmp_path):
    path, imgs = report
    assert _loaded(path, tmp_path) == (len(imgs), len(imgs))
    # the probe can fail: a page with one broken image reports it
    bad = tmp_path / "bad.html"
    bad.write_text(open(path, encoding="utf-8").read().replace(
        "data:image/png;base64,", "data:image/png;base64,AAAA", 1))
    assert _loaded(bad, tmp_path) == (len(imgs) - 1, len(imgs))
    shot = tmp_path / "shot.png"
    _chromium(f"file://{os.path.abspath(path)}", tmp_path, f"--screenshot={shot}",
              "--window-size=1200,1600")
    from PIL import Image

    assert shot.exists() and np.asarray(Image.open(shot).convert("L")).std() > 5
    keep = os.environ.get("JAXSKILLS_TEST_ARTIFACTS")
    if keep:
        shutil.copy(shot, keep)


def test_random_rollout_helpers():
    """On a toy env whose torso moves by the action: random actions move it, zero gain not."""
    import jax
    import jax.numpy as jnp
    from flax import struct

    from jaxskills.envs.base import Env, make_state

    @struct.dataclass
    class X:
        pos: jax.Array
        rot: jax.Array

    @struct.dataclass
    class Inner:
        x: X

    class Toy(Env):
        observation_size, action_size = 3, 3

        def __init__(self, gain):
            self.gain = gain

        def reset(self, key):
            p = jnp.zeros((1, 3))
            return make_state(Inner(X(p, jnp.array([[1.0, 0, 0, 0]]))), p[0])

        def step(self, s, a):
            p = s.inner.x.pos + self.gain * a
            return make_state(Inner(X(p, s.inner.x.rot)), p[0])

    key = jax.random.PRNGKey(0)
    for gain, moves in ((1.0, True), (0.0, False)):
        env = Toy(gain)
        states = classify.random_policy_rollout(env, env.reset(key), key, n=4, steps=10)
        assert states.x.pos.shape == (11, 4, 1, 3)
        ch = classify.torso_changes(states)
        assert ch["position"].shape == (4,)
        assert (ch["position"] > 0.5).all() == moves and (ch["orientation"] < 1e-6).all()
        obs = classify.untrained_states(env, key, n=3, k=5)
        assert obs.shape == (15, 3) and (obs.std() > 0.1) == moves


@pytest.mark.parametrize("duration,stop,expect", [
    ("learned", 5.0, [0] * 12),  # the policy stops every step: each step a fresh option
    ("learned", -5.0, [0, 1, 2, 3] * 3),  # never stops: capped at --max-option-length 4
    ("fixed", 0.0, [0, 1, 2] * 4),  # --option-length 3
])
def test_held_option_rollouts_restart_its_clock(duration, stop, expect):
    """Evaluation and the report's rollouts hold one option; its time-left input restarts
    where the option ends by itself, as in training."""
    from jaxskills.train.evaluate import rollout_options

    import jax
    import jax.numpy as jnp

    from jaxskills.analysis.rollout import Roller
    from jaxskills.train.trainer import Trainer
    from tests.conftest import tiny

    tr = Trainer(tiny(algo="vic", env="maze_open", num_envs=2, episode_length=12, duration=duration,
                      max_option_length=4, option_length=3))
    ts = tr.init()
    pol = ts.sac.policy
    if duration == "learned":  # the stop action's mean (output act_size) set to `stop`
        last = pol["params"]["MLP_0"]["Dense_2"]
        last = {"kernel": last["kernel"].at[:, tr.act_size].set(0.0),
                "bias": last["bias"].at[tr.act_size].set(stop)}
        pol = {"params": {"MLP_0": {**pol["params"]["MLP_0"], "Dense_2": last}}}
    z, key = jnp.array([0, 1]), jax.random.PRNGKey(0)
    np.testing.assert_array_equal(rollout_options(tr.spec, pol, ts.obj, key, z)["option_t"], [expect] * 2)
    roller = Roller(tr)
    rec, _ = roller.skills_from_reset(pol, z, key, 10)
    np.testing.assert_array_equal(rec["option_t"], [expect[:10]] * 2)
    rand, _ = roller.random(roller.reset_states(key, 2), jax.random.PRNGKey(1), 10)
    np.testing.assert_array_equal(rand["option_t"], [list(range(10))] * 2)


@pytest.mark.parametrize("duration,every", [("fixed", 3), ("episode", None)])
def test_chained_rollouts_draw_each_new_option_from_the_prior_at_its_start(duration, every):
    """The report's chained rollouts use the agent as training does: wherever an option starts
    (the first step, and after one ends by itself) the next is drawn from p(Ω|s0) at that state;
    it is held until it ends. A prior that puts its mass on one option, a function of the state,
    shows which state each option was drawn at."""
    import jax
    import jax.numpy as jnp

    from jaxskills.analysis.rollout import Roller
    from jaxskills.train.trainer import Trainer
    from tests.conftest import tiny

    K = 4
    tr = Trainer(tiny(algo="vic", env="maze_open", num_envs=2, num_skills=K, episode_length=12,
                      duration=duration, option_length=3))
    ts = tr.init()
    pick = lambda s0: (jnp.floor(jnp.abs(s0[..., 0]) * 7).astype(jnp.int32) + 1) % K  # noqa: E731
    tr.objective.prior_logits = lambda state, s0: 30.0 * jax.nn.one_hot(pick(s0), K)
    roller = Roller(tr)
    key = jax.random.PRNGKey(0)
    rec, _ = roller.chained(ts.sac.policy, ts.obj, roller.reset_states(key, 5), jax.random.PRNGKey(1), 12)
    opt, t = np.asarray(rec["option"]), np.asarray(rec["option_t"])
    want_t = [[i % every if every else i for i in range(12)]] * 5
    np.testing.assert_array_equal(t, want_t)
    starts = t == 0
    np.testing.assert_array_equal(opt[starts], np.asarray(pick(rec["obs"][:, :12]))[starts])
    for i in range(1, 12):  # held between starts
        np.testing.assert_array_equal(opt[:, i][~starts[:, i]], opt[:, i - 1][~starts[:, i]])
    if every:  # the states moved, so some later draw differs from the first
        assert (opt != opt[:, :1]).any(), opt


def test_paper_text_counts_agree_with_their_nouns():
    """The paper-style summary says "one option ends" / "two options end" (and none / no)."""
    from jaxskills.analysis.report import paper_text

    o = dict(static_frac=0.5, untrained_steps=100, thr_position=0.5, thr_height=0.1, thr_orientation=0.5,
             escape_steps=100)
    for n, want in ((1, "one option ends up"), (2, "two options end up"), (0, "no options end up")):
        c = {"static": 1, "reachable_untrained": 2, "unrecoverable": n, "semi-recoverable": 0, "recoverable": 3}
        t = paper_text(c, 10, o, torso=True, has_esc=True)
        assert want in t and "none hold" not in t and "one holds" in t, t
        t = paper_text(c, 10, o, torso=False, has_esc=True)
        assert want.replace(" up", "").capitalize() in t, t
