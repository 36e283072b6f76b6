"""Shared fixtures: tiny pure-JAX envs registered for tests, small configs."""
import atexit
import os
import shutil
import tempfile

# LLVM at -O0: the tests' tiny programs are compile-bound (the optimized HLO is unchanged, byte for byte
# for a tiny trainer's chunk; full suite on the 2-core machine 14 min 41 s -> 11 min 41 s, 134 passed both ways)
os.environ.setdefault("XLA_FLAGS", "--xla_cpu_multi_thread_eigen=false --xla_backend_optimization_level=0")
# one persistent compilation cache per test session (fresh each time, removed at exit), shared with
# the CLI subprocesses: many tests compile the same tiny programs (fresh-clone CI 1157 → 741 s)
if "JAX_COMPILATION_CACHE_DIR" not in os.environ:
    os.environ["JAX_COMPILATION_CACHE_DIR"] = _cache = tempfile.mkdtemp(prefix="jaxskills-tests-xla-")
    atexit.register(shutil.rmtree, _cache, ignore_errors=True)

import jax
import jax.numpy as jnp
import pytest

from jaxskills.envs import register
from jaxskills.envs.base import Env, make_state


class PointGoal(Env):
    """2-D point, action = velocity (x0.1), reward = −|x − goal|: a dense task SAC learns fast."""

    name = "test_point_goal"
    observation_size = 2
    action_size = 2
    default_episode_length = 30
    has_position = True

    def reset(self, key):
        x = jax.random.uniform(key, (2,), minval=-0.2, maxval=0.2)
        return make_state(x, x, pos=x)

    def step(self, s, a):
        x = jnp.clip(s.inner + 0.1 * a, -2, 2)
        r = -jnp.linalg.norm(x - jnp.array([1.0, 1.0]))
        return make_state(x, x, r, False, pos=x)


class SubstepPoint(PointGoal):
    """PointGoal whose step is 4 substeps of 0.025·a (a nonlinear clip each), exposed as
    step_begin / substep / step_end like the brax adapter's physics substeps."""

    name = "test_substep_point"
    n_substeps = 4

    def step_begin(self, s, a):
        return s.inner

    def substep(self, x, a):
        return jnp.clip(x + 0.025 * a + 0.01 * jnp.sin(3.0 * x), -2, 2)

    def step_end(self, s, a, x):
        r = -jnp.linalg.norm(x - jnp.array([1.0, 1.0]))
        return make_state(x, x, r, False, pos=x)

    def step(self, s, a):
        x = s.inner
        for _ in range(self.n_substeps):
            x = self.substep(x, a)
        return self.step_end(s, a, x)


class Counter(Env):
    """obs = [t, tag]; terminates when t reaches `stop`; reset obs has tag = 1 (else 0)."""

    name = "test_counter"
    observation_size = 2
    action_size = 1
    default_episode_length = 7
    stop = 4

    def reset(self, key):
        return make_state(jnp.zeros(()), jnp.array([0.0, 1.0]))

    def step(self, s, a):
        t = s.inner + 1
        return make_state(t, jnp.array([t, 0.0]), 1.0, t >= self.stop)


register("test_point_goal", lambda backend: PointGoal())
register("test_counter", lambda backend: Counter())
register("test_substep_point", lambda backend: SubstepPoint())


def tiny(**kw):
    from jaxskills.train.config import make_config

    base = dict(num_envs=8, num_skills=4, total_steps=800, batch_size=32, utd=0.25,
                buffer_size=4000, min_replay=64, hidden=(32, 32), disc_hidden=(32, 32),
                log_every=400, episode_length=30)
    base.update(kw)
    base.setdefault("min_replay", base["batch_size"])
    base["min_replay"] = max(base["min_replay"], base["batch_size"])
    env = base.pop("env", "test_point_goal")
    return make_config("demo", env, **base)


@pytest.fixture
def tiny_config():
    return tiny
