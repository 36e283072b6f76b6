"""Adapter for Brax environments: the only module that imports brax."""
from __future__ import annotations

import jax
import jax.numpy as jnp

from jaxskills.envs.base import Env, EnvState, make_state

# the Ant of the seed paper and DIAYN (gym-v1: no x-y in the observation, an episode ends when the
# torso's height leaves the healthy range) and, to tell apart why METRA's skills there end their
# episodes (docs/FINDINGS.md §7), the same Ant with either difference from METRA's own Ant
# (seohongpark/METRA envs/mujoco/ant_env.py: x-y observed, no termination) removed, or both
BRAX_VARIANTS = {
    "ant_xy": ("ant", {"exclude_current_positions_from_observation": False}),
    "ant_noterm": ("ant", {"terminate_when_unhealthy": False}),
    "ant_xy_noterm": ("ant", {"exclude_current_positions_from_observation": False,
                              "terminate_when_unhealthy": False}),
}
BRAX_ENVS = ("halfcheetah", "hopper", "ant", "walker2d", "humanoid", "inverted_pendulum") + tuple(BRAX_VARIANTS)
BACKENDS = ("mjx", "generalized", "positional", "spring")


class BraxEnv(Env):
    """A Brax env seen through the jaxskills `Env` interface.

    Brax's own auto-reset/episode wrappers are *not* used (brax.envs.get_environment returns
    the raw env), so `step` returns the true next observation and Brax's `done` is the MDP
    termination only (e.g. Hopper/Ant unhealthy); time limits are added by `VecEnv`.
    """

    has_position = True
    has_renderer = True

    def __init__(self, name: str, backend: str):
        from brax import envs as brax_envs

        self.name = name
        self.backend = backend
        # Brax only terminates on 'unhealthy' states; its defaults are gym-v1's, which a variant changes
        base, kwargs = BRAX_VARIANTS.get(name, (name, {}))
        self._env = brax_envs.get_environment(base, backend=backend, **kwargs)
        # brax's observation_size property runs an un-jitted reset (slow on CPU): use shapes
        self.observation_size = int(jax.eval_shape(self._env.reset, jax.random.PRNGKey(0)).obs.shape[-1])
        self.action_size = int(self._env.action_size)
        self.default_episode_length = 1000

    @property
    def sys(self):
        return self._env.sys

    def _wrap(self, s) -> EnvState:
        ps = s.pipeline_state
        pos = ps.x.pos[0, :2]  # torso (first body) x-y
        x_vel = s.metrics.get("x_velocity", jnp.zeros(()))
        return make_state(ps, s.obs, s.reward, s.done > 0.5, pos, x_vel)

    def reset(self, key: jax.Array) -> EnvState:
        s = self._env.reset(key)
        return self._wrap(s)

    def step(self, state: EnvState, action: jax.Array) -> EnvState:
        from brax.envs.base import State as BraxState

        # Rebuild a minimal brax State around the pipeline state; brax envs recompute
        # obs/reward/metrics from it. Metrics keys must match what the env's step writes.
        ps = state.inner
        zero = jnp.zeros(())
        bs = BraxState(ps, state.obs, zero, zero, self._metrics_template(), {})
        s = self._env.step(bs, action)
        return self._wrap(s)

    # the step in parts (VecEnv.step_begin / substep / step_end): brax steps its pipeline
    # n_frames times per env step (`PipelineEnv.pipeline_step`, a lax.scan); the parts run those
    # substeps one at a time, then let the env's own step compute obs, reward and metrics from
    # the final pipeline state (brax 0.14.2's PipelineEnv attributes)
    @property
    def n_substeps(self) -> int:
        """n_frames, or 0 where the env changes the action before its physics (no split)."""
        if not hasattr(self, "_n_substeps"):
            self._n_substeps = int(self._env._n_frames)
            s = jax.eval_shape(self.reset, jax.random.PRNGKey(0))
            a = jax.ShapeDtypeStruct((self.action_size,), jnp.float32)
            try:
                jax.eval_shape(self.step_end, s, a, s.inner)
            except NotImplementedError:
                self._n_substeps = 0
        return self._n_substeps

    def step_begin(self, state: EnvState, action: jax.Array):
        return state.inner

    def substep(self, ps, action: jax.Array):
        e = self._env
        return e._pipeline.step(e.sys, ps, action, e._debug)

    def step_end(self, state: EnvState, action: jax.Array, ps) -> EnvState:
        e = self._env

        def substepped(ps0, a):
            if a is not action:  # the env changed the action before its physics: the parts would differ
                raise NotImplementedError(f"{self.name}: its step transforms the action; no substep split")
            return ps

        e.pipeline_step = substepped  # this trace only
        try:
            return self.step(state, action)
        finally:
            del e.pipeline_step

    def _metrics_template(self):
        if not hasattr(self, "_mkeys"):
            s = jax.eval_shape(self._env.reset, jax.random.PRNGKey(0))
            self._mkeys = tuple(s.metrics.keys())
        return {k: jnp.zeros(()) for k in self._mkeys}
