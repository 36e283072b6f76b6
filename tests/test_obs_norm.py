"""Fixed observation normalisation (envs/obs_norm.py) and METRA's SAC settings (auto-α to
−|A|/2): the statistics on an env whose answer is known, the wrapper, the runs that record and
read them back, identity statistics changing nothing, and the refusals. CPU, small."""
import json
import os
import subprocess
import sys

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxskills.envs.base import Env, make_state
from jaxskills.envs.obs_norm import NormalizedObs, random_rollout_stats, raw_obs
from jaxskills.train.config import make_config, validate

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
TINY = dict(num_envs=8, total_steps=480, log_every=240, hidden=(16,), disc_hidden=(16,), batch_size=16,
            min_replay=64, buffer_size=1000, num_skills=4, utd=0.125)


class Counter(Env):
    """obs = (steps taken, 3): whatever the action, so the statistics are known exactly."""
    name, observation_size, action_size = "counter", 2, 1

    def reset(self, key):
        return make_state(jnp.zeros(()), jnp.array([0.0, 3.0]), pos=jnp.array([1.0, 2.0]))

    def step(self, state, action):
        t = state.inner + 1
        return make_state(t, jnp.stack([t, 3.0]), pos=jnp.array([1.0, 2.0]))


def test_random_rollout_stats_are_those_of_the_51_states_of_each_episode():
    """States s_0 .. s_50 of each episode: the counter's 0 .. 50 (mean 25, std √((51² − 1)/12));
    the constant dimension keeps mean 3 and is left unscaled (std 1). Batches add up alike."""
    mean, std = random_rollout_stats(Counter(), 7, batch=3)
    np.testing.assert_allclose(mean, [25.0, 3.0], rtol=1e-6)
    np.testing.assert_allclose(std, [np.sqrt((51 ** 2 - 1) / 12), 1.0], rtol=1e-5)
    with pytest.raises(ValueError, match="episodes must be >= 1"):
        random_rollout_stats(Counter(), 0)


def test_the_wrapper_normalises_obs_only_and_raw_obs_inverts_it():
    env = NormalizedObs(Counter(), [1.0, 3.0], [2.0, 1.0])
    s = env.reset(jax.random.PRNGKey(0))
    np.testing.assert_allclose(s.obs, [-0.5, 0.0])
    s = env.step(env.step(s, jnp.zeros(1)), jnp.zeros(1))
    np.testing.assert_allclose(s.obs, [0.5, 0.0])
    np.testing.assert_allclose(s.pos, [1.0, 2.0])  # positions stay in the env's units
    np.testing.assert_allclose(raw_obs(env, s.obs), [2.0, 3.0])
    assert env.name == "counter" and env.observation_size == 2 and raw_obs(Counter(), s.obs) is s.obs
    with pytest.raises(ValueError, match="statistics of 3 / 3 dimensions for counter"):
        NormalizedObs(Counter(), [0.0] * 3, [1.0] * 3)


def test_identity_statistics_train_exactly_as_no_normalisation():
    """mean 0, std 1 on the maze: the same numbers, every metric of every interval (the wrapper
    adds nothing but the division)."""
    from jaxskills.train.loop import train

    out = []
    for extra in ({}, dict(obs_mean=(0.0, 0.0), obs_std=(1.0, 1.0))):
        cfg = make_config("demo", "maze_square_bottleneck", algo="metra", **TINY, **extra)
        _, _, rows, ev = train(cfg, quiet=True, evaluate=True)
        out.append((rows, ev))
    (r0, e0), (r1, e1) = out
    timing = lambda k: "sec" in k or "time" in k or k.endswith("_s")  # noqa: E731 (the machine's, not the run's)
    same = lambda rows: json.dumps([{k: v for k, v in r.items() if not timing(k)} for r in rows])  # noqa: E731
    assert same(r0) == same(r1)  # as text: NaN (no episode ended yet) equals NaN
    assert e0["frac_outside_start_room"] == e1["frac_outside_start_room"] and e0["disc_acc"] == e1["disc_acc"]


def test_measured_statistics_are_recorded_and_a_resume_reads_them_back(tmp_path):
    """--obs-norm-episodes measures once; config.json holds the numbers (the maze's start is
    (5, 2): random 50-step walks spread around it), and the resumed run uses them as given."""
    d = str(tmp_path / "run")
    env = dict(os.environ, PYTHONPATH=ROOT)
    flags = ["--env", "maze_square_bottleneck", "--algo", "metra", "--total-steps", "480", "--num-envs", "8",
             "--log-every", "240", "--hidden", "16", "--disc-hidden", "16", "--batch-size", "16",
             "--min-replay", "64", "--buffer-size", "1000", "--num-skills", "4", "--utd", "0.125", "--quiet"]
    r = subprocess.run([sys.executable, "-m", "experiments.run", *flags, "--obs-norm-episodes", "200",
                        "--run-dir", d], cwd=ROOT, env=env, capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr[-3000:]
    cfg = json.load(open(os.path.join(d, "config.json")))
    assert cfg["obs_norm_episodes"] == 200 and cfg["auto_alpha"] and cfg["target_entropy_per_dim"] == -0.5
    mean, std = np.array(cfg["obs_mean"]), np.array(cfg["obs_std"])
    assert mean.shape == std.shape == (2,) and 1.0 < std.min() < 4.0, (mean, std)
    assert abs(mean[0] - 5.0) < 1.0 and 1.0 < mean[1] < 4.5, mean  # the walks stay near the start room
    r = subprocess.run([sys.executable, "-m", "experiments.run", "--resume", d, "--total-steps", "720", "--quiet"],
                       cwd=ROOT, env=env, capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr[-3000:]
    again = json.load(open(os.path.join(d, "config.json")))
    assert again["obs_mean"] == cfg["obs_mean"] and again["obs_std"] == cfg["obs_std"]


def test_metra_and_lsd_tune_alpha_to_minus_half_the_action_dimension_and_diayn_does_not_move():
    from jaxskills.train.trainer import Trainer

    for algo in ("metra", "lsd"):
        cfg = make_config("demo", "maze_square_bottleneck", algo=algo, **TINY)
        assert cfg.auto_alpha and cfg.target_entropy_per_dim == -0.5
        assert Trainer(cfg).sac.target_entropy == -1.0  # −|A|/2, |A| = 2
    cfg = make_config("demo", "maze_square_bottleneck", algo="diayn", **TINY)
    assert not cfg.auto_alpha and cfg.target_entropy_per_dim == -1.0
    cfg = make_config("demo", "maze_square_bottleneck", algo="diayn", auto_alpha=True, **TINY)
    assert Trainer(cfg).sac.target_entropy == -2.0  # SAC's −|A|, the default


@pytest.mark.parametrize("fields,msg", [
    (dict(algo="diayn", target_entropy_per_dim=-0.5),
     "--target-entropy-per-dim -0.5 is auto-alpha's target: give --auto-alpha too (without it alpha stays "
     "at --alpha 0.1)"),
    (dict(algo="metra", target_entropy_per_dim=0.7),
     "--target-entropy-per-dim must be < log 2 = 0.6931 (no tanh-squashed policy has more entropy per "
     "action dimension), got 0.7"),
    (dict(obs_mean=(0.0, 0.0), obs_std=(1.0,)),
     "--obs-mean and --obs-std need one number per observation dimension each, got 2 and 1"),
    (dict(obs_mean=(0.0, 0.0), obs_std=(1.0, 0.0)), "--obs-std must be > 0 in every dimension, got (1.0, 0.0)"),
    (dict(obs_norm_episodes=-1), "--obs-norm-episodes must be >= 0 (0: no measured normalisation), got -1"),
])
def test_bad_settings_are_refused_in_one_line(fields, msg):
    with pytest.raises(ValueError) as e:
        validate(make_config("demo", "maze_square_bottleneck", **{**TINY, **fields}))
    assert str(e.value) == msg


def test_statistics_of_the_wrong_size_are_refused_before_compilation():
    """The observation's size is the env's: the Trainer, built before anything compiles, names it."""
    from jaxskills.train.errors import ConfigError
    from jaxskills.train.loop import trainer_for

    cfg = make_config("demo", "maze_square_bottleneck", obs_mean=(0.0,) * 3, obs_std=(1.0,) * 3, **TINY)
    with pytest.raises(ConfigError) as e:
        trainer_for(cfg)
    assert str(e.value) == ("--obs-mean / --obs-std: 3 numbers each, but maze_square_bottleneck's observation "
                            "has 2 dimensions")
