"""MuJoCo Playground's DM Control tasks behind make_env, and the URLB protocol (experiments.urlb).

Needs the `.[playground]` extra (README "Environments"); without it these tests are skipped, except
the one that checks the one-line error naming the extra. CPU-sized: 2 envs, short episodes, and
the compiled programs shared at module scope (MJX compiles slowly on the CPU).
"""
from __future__ import annotations

import importlib.util
import json
import os

import numpy as np
import pytest

HAVE_PLAYGROUND = importlib.util.find_spec("mujoco_playground") is not None
needs_pg = pytest.mark.skipif(not HAVE_PLAYGROUND, reason='MuJoCo Playground not installed: pip install -e ".[playground]"')

N, T, STEPS = 2, 3, 7  # envs, episode length, steps rolled out (two time limits inside)


def test_missing_extra_is_one_line_naming_it(monkeypatch):
    """With the package hidden, choosing a dmc_* env fails before anything is built, in one line."""
    import builtins

    from jaxskills.envs import check_env_name, env_names
    from jaxskills.envs import playground_env
    from jaxskills.train.config import make_config, validate

    real = builtins.__import__

    def hide(name, *a, **k):
        if name == "mujoco_playground" or name.startswith("mujoco_playground."):
            raise ModuleNotFoundError(f"No module named '{name}'", name=name)
        return real(name, *a, **k)

    monkeypatch.setattr(builtins, "__import__", hide)
    assert "dmc_walker_walk" in env_names()  # listed whether or not it is installed
    with pytest.raises(ValueError) as e:
        check_env_name("dmc_walker_walk")
    msg = str(e.value)
    assert "\n" not in msg and 'pip install -e ".[playground]"' in msg and "dmc_walker_walk" in msg
    with pytest.raises(ValueError) as e:
        validate(make_config("demo", "dmc_walker_walk"))
    assert '.[playground]' in str(e.value) and len(str(e.value).splitlines()) == 1
    assert playground_env.missing_message("dmc_hopper_hop") is not None
    check_env_name("halfcheetah")  # other envs unaffected


def test_unknown_backend_for_dmc_is_refused():
    from jaxskills.envs import check_env_name

    with pytest.raises(ValueError, match="--backend spring: dmc_cheetah_run is a MuJoCo Playground"):
        check_env_name("dmc_cheetah_run", "spring")


@pytest.fixture(scope="module")
def walker():
    """dmc_walker_stand, N envs, T-step episodes; one jitted scan of STEPS VecEnv steps."""
    import jax
    import jax.numpy as jnp

    from jaxskills.envs import make_env

    venv = make_env("dmc_walker_stand", episode_length=T, num_envs=N)

    @jax.jit
    def rollout(vs, actions, key):
        def body(vs, xs):
            a, k = xs
            vs2, out = venv.step(vs, a, k)
            return vs2, (out, vs2.env.obs, vs.env)  # StepOut, post-reset obs, the state acted from

        return jax.lax.scan(body, vs, (actions, jax.random.split(key, STEPS)))

    vs0 = jax.jit(venv.reset)(jax.random.PRNGKey(0))
    acts = jax.random.uniform(jax.random.PRNGKey(1), (STEPS, N, venv.action_size), minval=-1, maxval=1)
    end, (out, post_obs, before) = rollout(vs0, acts, jax.random.PRNGKey(2))
    return dict(venv=venv, rollout=rollout, vs0=vs0, acts=acts, out=out, post_obs=post_obs, before=before,
                end=end)


@needs_pg
@pytest.mark.parametrize("name,obs,act", [("dmc_walker_stand", 24, 6), ("dmc_cheetah_run", 17, 6),
                                          ("dmc_hopper_hop", 15, 4)])
def test_shapes_and_time_limits(name, obs, act):
    """Sizes (dm_control's: walker 24/6, cheetah 17/6, hopper 15/4) from shapes only, no compile."""
    import jax

    from jaxskills.envs import make_env

    v = make_env(name, num_envs=N)
    assert (v.observation_size, v.action_size) == (obs, act)
    assert v.episode_length == v.env.default_episode_length == 1000  # Playground's episode_length
    s = jax.eval_shape(v.reset, jax.random.PRNGKey(0))
    assert s.env.obs.shape == (N, obs) and s.env.pos.shape == (N, 2) and s.env.reward.shape == (N,)
    assert v.env.has_renderer and v.env.has_position and v.env.mj_model.nq >= 7


@needs_pg
def test_rollout_jit_vmap_and_truncation(walker):
    import jax.numpy as jnp

    out, venv = walker["out"], walker["venv"]
    assert out.next_obs.shape == (STEPS, N, 24) and out.reward.shape == (STEPS, N)
    assert np.all(np.isfinite(np.asarray(out.next_obs))) and np.all(np.isfinite(np.asarray(out.reward)))
    r = np.asarray(out.reward)
    assert np.all((r >= 0) & (r <= 1))  # dm_control's rewards are in [0, 1] per step
    # the time limit is a truncation at t = T, 2T, never a termination (DMC tasks don't terminate)
    trunc = np.asarray(out.truncated)
    want = np.zeros((STEPS, N), bool)
    want[T - 1] = want[2 * T - 1] = True
    np.testing.assert_array_equal(trunc, want)
    assert not np.asarray(out.terminated).any()
    # at a truncation next_obs is the true last observation, and the env was reset after it
    t = T - 1
    assert not np.allclose(np.asarray(out.next_obs[t]), np.asarray(walker["post_obs"][t]))
    np.testing.assert_array_equal(np.asarray(out.ep_length[t]), [T] * N)
    # the envs differ (vmapped with their own keys) and the actions move them
    assert not np.allclose(np.asarray(out.next_obs[0, 0]), np.asarray(out.next_obs[0, 1]))
    assert float(jnp.abs(out.next_obs[1] - out.next_obs[0]).max()) > 1e-4


@needs_pg
def test_termination_is_not_truncation(walker):
    """A diverged simulation (Playground's `done`: NaN in qpos/qvel) is a termination, at t < T."""
    import jax
    import jax.numpy as jnp

    vs0 = walker["vs0"]
    d = vs0.env.inner.data
    bad = vs0.replace(env=vs0.env.replace(inner=vs0.env.inner.replace(
        data=d.replace(qvel=d.qvel.at[0, 0].set(jnp.nan)))))
    _, (out, _, _) = walker["rollout"](bad, walker["acts"], jax.random.PRNGKey(2))  # same program
    term, trunc = np.asarray(out.terminated), np.asarray(out.truncated)
    assert term[0, 0] and not trunc[0, 0]  # env 0 terminated at its first step
    assert not term[0, 1]  # env 1 untouched
    assert np.asarray(out.ep_length)[0, 0] == 1


@needs_pg
def test_reward_equals_playgrounds_own_step(walker):
    """Our vmapped steps give Playground's own env.step rewards and observations for the same
    states and actions (env 0, first episode), stepping Playground's State directly."""
    import jax

    venv = walker["venv"]
    pg = venv.env.playground_env
    first = jax.tree.map(lambda x: x[0], walker["before"])  # EnvState of env 0 before each step
    st = venv.env.playground_state(jax.tree.map(lambda x: x[0], first))
    step = jax.jit(pg.step)
    for t in range(T):
        st = step(st, walker["acts"][t, 0])
        np.testing.assert_allclose(float(st.reward), float(walker["out"].reward[t, 0]), rtol=1e-5, atol=1e-6)
        np.testing.assert_allclose(np.asarray(st.obs), np.asarray(walker["out"].next_obs[t, 0]), rtol=1e-5, atol=1e-5)
    # the state we pass Playground is the one it made: its own reset with the same key
    ref = jax.jit(pg.reset)(jax.random.split(jax.random.PRNGKey(0), N)[0])
    np.testing.assert_allclose(np.asarray(ref.obs), np.asarray(walker["vs0"].env.obs[0]), rtol=1e-6)


# --- URLB end to end, tiny ---------------------------------------------------------------------
TINY = ["--domain", "walker", "--tasks", "stand", "--pretrain-steps", "64", "--finetune-steps", "32",
        "--seeds", "1", "--num-envs", "4", "--num-skills", "4", "--episode-length", "8", "--batch-size", "16",
        "--min-replay", "16", "--buffer-size", "256", "--hidden", "16,16", "--disc-hidden", "16,16",
        "--log-every", "16", "--utd", "0.25", "--quiet"]


@needs_pg
def test_urlb_end_to_end_and_resume(tmp_path, capsys):
    from experiments import urlb

    out = str(tmp_path / "u")
    assert urlb.main(TINY + ["--out", out]) == 0
    res = json.load(open(os.path.join(out, "results.json")))  # strict JSON (no NaN): json.load is enough
    (row,) = res["rows"]
    assert row["task"] == "walker_stand" and row["finetune"]["n"] == 1 and row["scratch"]["n"] == 1
    assert 0 <= row["finetune"]["mean"] <= 8 and 0 <= row["scratch"]["mean"] <= 8  # ≤ 1 per step, 8 steps
    for f in ("table.md", "curves.png", "urlb.json"):
        assert os.path.getsize(os.path.join(out, f)) > 0
    sel = json.load(open(os.path.join(out, "stand_finetune_s0", "finetune.json")))
    assert "random" in sel["skill_choice"]
    cfg = json.load(open(os.path.join(out, "stand_finetune_s0", "config.json")))
    assert cfg["skill_every"] == 50 and cfg["algo"] == "sac" and cfg["skills_from"].endswith("pretrain_s0")
    scratch = json.load(open(os.path.join(out, "stand_scratch_s0", "config.json")))
    assert scratch["skills_from"] == "" and scratch["skill_every"] == 0 and scratch["total_steps"] == cfg["total_steps"]
    # the table has the row, our numbers in it
    md = open(os.path.join(out, "table.md")).read()
    assert "| walker_stand |" in md and f"{row['finetune']['mean']:.1f}" in md
    # rerun: every part finished, nothing trains again (metrics untouched), same results
    stamp = {d: os.path.getmtime(os.path.join(out, d, "metrics.jsonl"))
             for d in ("pretrain_s0", "stand_finetune_s0", "stand_scratch_s0")}
    os.remove(os.path.join(out, "results.json"))
    assert urlb.main(TINY + ["--out", out]) == 0
    assert json.load(open(os.path.join(out, "results.json")))["rows"][0]["finetune"] == row["finetune"]
    assert all(os.path.getmtime(os.path.join(out, d, "metrics.jsonl")) == t for d, t in stamp.items())
    # other settings in the same dir are refused in one line
    capsys.readouterr()
    assert urlb.main([a if a != "32" else "48" for a in TINY] + ["--out", out]) == 2
    assert "other settings (finetune_steps" in capsys.readouterr().err


# --- every algorithm and the report on a DMC task, tiny -------------------------------------------
ALGO_RUN = ["--env", "dmc_walker_walk", "--num-envs", "2", "--num-skills", "4", "--episode-length", "20",
            "--batch-size", "16", "--min-replay", "16", "--buffer-size", "256", "--hidden", "16,16",
            "--disc-hidden", "16,16", "--log-every", "20", "--total-steps", "40", "--utd", "0.25",
            "--option-length", "10", "--traj-points", "4", "--eval-episodes", "1", "--quiet"]


@needs_pg
@pytest.mark.parametrize("algo", ["vic", "valor", "proposal"])
def test_every_algorithm_trains_on_a_dmc_task(algo, tmp_path, capsys):
    """`python -m experiments.run --algo A --env dmc_walker_walk` unchanged: trains, logs finite
    numbers and evaluates every option (DIAYN is the URLB test's pre-training)."""
    from experiments.common import main

    d = tmp_path / algo
    assert main(ALGO_RUN + ["--algo", algo, "--run-dir", str(d)]) == 0, capsys.readouterr().err[-2000:]
    rows = [json.loads(line) for line in open(d / "metrics.jsonl")]
    assert rows and all(r["finite"] for r in rows) and rows[-1]["env_steps"] >= 40
    ev = json.load(open(d / "eval.json"))
    assert len(ev["return"]) == 4 and all(np.isfinite(ev["return"]))
    if algo == "vic":  # the report, frames from MuJoCo's renderer as for Brax
        from jaxskills.analysis.report import make_report

        s = make_report(str(d), quiet=True, gif_skills=0, grid_skills=2, row_skills=4, frame_height=48,
                        frame_width=64, untrained_episodes=2, untrained_steps=5, escape_steps=5,
                        escape_random=1, escape_skills=False)
        assert os.path.getsize(d / "report" / "skills.png") > 0 and os.path.getsize(d / "report.html") > 0
        assert len(s["per_skill"]) == 4 and s["renderer"] == "mujoco"
