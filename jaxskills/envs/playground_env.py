"""Adapter for MuJoCo Playground's DeepMind Control Suite tasks (PyPI `playground`, package
`mujoco_playground`): the only module that imports it. Install with `pip install -e ".[playground]"`.

`dmc_walker_walk` etc. are Playground's `dm_control_suite` registry entries (`WalkerWalk`, ...)
seen through the jaxskills `Env` interface, as `brax_env.BraxEnv` does for brax:

- Playground's raw env is used (not `wrapper.wrap_for_brax_training`, whose EpisodeWrapper folds
  the time limit into `done` and whose auto-reset overwrites the last observation), so `step`
  returns the true next observation and Playground's `done` is the MDP termination only. On the
  DMC tasks that is a diverged simulation (`done = isnan(qpos) | isnan(qvel)` in each task's
  `step`); they never terminate otherwise, as in dm_control. The time limit (Playground's
  `episode_length`, 1000 control steps for every DMC task, as dm_control's 25 s walker / 10 s
  cheetah / 20 s hopper at their control steps) is `default_episode_length`, added by `VecEnv`
  as a truncation.
- Rewards are Playground's own (`_get_reward` of each task, dm_control's tolerance-shaped rewards
  in [0, 1] per step), computed by calling the task's own `step`.
- Physics is MJX (`mujoco.mjx`) with its JAX implementation by default (`impl="jax"`, jitted and
  vmapped with everything else, on the CPU too); Playground's default `impl="warp"` needs
  warp-lang (a 149 MB wheel) and a GPU: `--backend warp` asks for it (not tested here).
  The DMC tasks import and run without warp-lang: mujoco-mjx then prints "Failed to import warp"
  once at import, which this module swallows.

`inner` is (mjx.Data, Playground's info dict); Playground's metrics dict is rebuilt as zeros each
step (its tasks write their reward terms into it, nothing reads it back), as BraxEnv does.
"""
from __future__ import annotations

import contextlib
import functools
import io

import jax
import jax.numpy as jnp
from flax import struct

from jaxskills.envs.base import Env, EnvState, make_state

# jaxskills name -> Playground's dm_control_suite registry name
PLAYGROUND_ENVS = {
    "dmc_walker_stand": "WalkerStand",
    "dmc_walker_walk": "WalkerWalk",
    "dmc_walker_run": "WalkerRun",
    "dmc_cheetah_run": "CheetahRun",
    "dmc_hopper_stand": "HopperStand",
    "dmc_hopper_hop": "HopperHop",
}
# --backend for these envs: MJX's implementation. `generalized` (the Config default, a brax name)
# and `mjx` mean MJX's JAX implementation; brax's `spring` / `positional` have no meaning here.
IMPLS = ("jax", "warp")
BACKEND_ALIASES = {"generalized": "jax", "mjx": "jax", "jax": "jax", "warp": "warp"}
INSTALL_HINT = 'pip install -e ".[playground]"'


def missing_message(name: str) -> str | None:
    """One line naming the extra if MuJoCo Playground cannot be imported, else None."""
    try:
        _import_playground()
    except ImportError as e:
        return (f"env '{name}' needs MuJoCo Playground (PyPI `playground`), which is not installed "
                f"({type(e).__name__}: {e}): {INSTALL_HINT}")
    return None


def check_backend(name: str, backend: str | None) -> None:
    if backend is not None and backend not in BACKEND_ALIASES:
        raise ValueError(f"--backend {backend}: {name} is a MuJoCo Playground (MJX) env; choose one of: "
                         f"{', '.join(IMPLS)} (generalized, the default, and mjx mean jax)")


def _import_playground():
    # mujoco-mjx prints "Failed to import warp: ..." when warp-lang is absent; the JAX impl needs none
    with contextlib.redirect_stdout(io.StringIO()):
        from mujoco_playground import dm_control_suite
    return dm_control_suite


@struct.dataclass
class PlaygroundInner:
    data: object  # mjx.Data
    info: dict  # Playground's State.info (the task's rng)


@functools.lru_cache(maxsize=None)
def _load(task: str, impl: str):
    """Playground's env (parsed XML, MJX model); cached: make_env is called for every eval size."""
    dcs = _import_playground()
    return dcs.load(task, config_overrides={"impl": impl})


class PlaygroundEnv(Env):
    """A Playground DM Control task seen through the jaxskills `Env` interface."""

    has_position = True
    has_renderer = True

    def __init__(self, name: str, backend: str | None = None):
        check_backend(name, backend)
        self.name = name
        self.task = PLAYGROUND_ENVS[name]
        self.impl = BACKEND_ALIASES[backend or "jax"]
        self._env = e = _load(self.task, self.impl)
        s = jax.eval_shape(e.reset, jax.random.PRNGKey(0))
        self.observation_size = int(s.obs.shape[-1])
        self.action_size = int(e.action_size)
        self.default_episode_length = int(e._config.episode_length)
        self._mkeys = tuple(s.metrics.keys())
        m = e.mj_model
        self._torso = m.body("torso").id
        names = [m.sensor(i).name for i in range(m.nsensor)]
        self._vel = None
        if "torso_subtreelinvel" in names:  # the tasks' own forward speed (x of the torso subtree)
            sid = names.index("torso_subtreelinvel")
            self._vel = int(m.sensor_adr[sid])

    @property
    def mj_model(self):
        """The MjModel (what `analysis.render` draws frames with)."""
        return self._env.mj_model

    @property
    def playground_env(self):
        return self._env

    def _wrap(self, s) -> EnvState:
        d = s.data
        pos = d.xpos[self._torso, :2]  # torso x-y (the DMC tasks are planar: y = 0)
        x_vel = d.sensordata[self._vel] if self._vel is not None else jnp.zeros(())
        return make_state(PlaygroundInner(d, s.info), s.obs, s.reward, s.done > 0.5, pos, x_vel)

    def reset(self, key: jax.Array) -> EnvState:
        return self._wrap(self._env.reset(key))

    def playground_state(self, state: EnvState):
        """The Playground State that `state` stands for (obs, reward and done of its last step)."""
        from mujoco_playground import State

        zero = jnp.zeros(())
        metrics = {k: zero for k in self._mkeys}
        return State(state.inner.data, state.obs, state.reward, state.terminated.astype(jnp.float32),
                     metrics, dict(state.inner.info))

    def step(self, state: EnvState, action: jax.Array) -> EnvState:
        return self._wrap(self._env.step(self.playground_state(state), action))

    # what `analysis.rollout.Roller` records for the report: joint positions and a body's pose
    def torso_record(self, inner: PlaygroundInner, torso: int = 0) -> dict:
        """q [.., nq], torso_pos [.., 3], torso_rot [.., 4] (wxyz) of MuJoCo body torso + 1."""
        d = inner.data
        return {"q": d.qpos, "torso_pos": d.xpos[..., torso + 1, :], "torso_rot": d.xquat[..., torso + 1, :]}
