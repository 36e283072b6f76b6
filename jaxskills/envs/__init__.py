"""`make_env(name, backend=..., episode_length=...)`: one entry point for every env.

Brax envs (halfcheetah, hopper, ant, walker2d, humanoid, inverted_pendulum) go through
`brax_env.BraxEnv`; MuJoCo Playground's DM Control tasks (dmc_walker_walk, ...; the optional
`.[playground]` extra) through `playground_env.PlaygroundEnv`; pure-JAX envs register a factory
with `register`. Returns a `VecEnv`
(vmapped, time limit, auto-reset keeping the true final observation).
"""
from __future__ import annotations

from typing import Callable, Dict

from jaxskills.envs.base import Env, EnvState  # noqa: F401
from jaxskills.envs.wrappers import VecEnv, StepOut  # noqa: F401

DEFAULT_BACKEND = "generalized"  # chosen by measurement: see docs/PERFORMANCE.md

_REGISTRY: Dict[str, Callable[..., Env]] = {}


def register(name: str, factory: Callable[..., Env]) -> None:
    """Register a pure-JAX env factory `factory(backend) -> Env`."""
    _REGISTRY[name] = factory


def _brax_factory(name):
    def f(backend):
        from jaxskills.envs.brax_env import BraxEnv

        return BraxEnv(name, backend)

    return f


def env_names():
    from jaxskills.envs.brax_env import BRAX_ENVS

    _load_builtin()
    return tuple(BRAX_ENVS) + playground_names() + tuple(sorted(_REGISTRY))


def playground_names():
    """The MuJoCo Playground DMC tasks (listed whether or not the extra is installed)."""
    from jaxskills.envs.playground_env import PLAYGROUND_ENVS

    return tuple(PLAYGROUND_ENVS)


def _load_builtin():
    # pure-JAX envs register themselves on import; missing modules are fine.
    import importlib

    for mod in ("mountain_car", "point_maze", "grid_world"):
        try:
            importlib.import_module(f"jaxskills.envs.{mod}")
        except ModuleNotFoundError as e:  # pragma: no cover - only while an env is absent
            if e.name != f"jaxskills.envs.{mod}":
                raise


def check_env_name(name: str, backend: str | None = None) -> None:
    """Raise ValueError (one line) for an unknown env or backend."""
    from jaxskills.envs.brax_env import BACKENDS, BRAX_ENVS

    names = env_names()
    if name not in names:
        raise ValueError(f"unknown env '{name}'; choose one of: {', '.join(names)}")
    if name in BRAX_ENVS and backend is not None and backend not in BACKENDS:
        raise ValueError(f"unknown backend '{backend}'; choose one of: {', '.join(BACKENDS)}")
    if name in playground_names():
        from jaxskills.envs import playground_env

        playground_env.check_backend(name, backend)
        missing = playground_env.missing_message(name)
        if missing:
            raise ValueError(missing)


def make_base_env(name: str, backend: str | None = None) -> Env:
    from jaxskills.envs.brax_env import BRAX_ENVS

    check_env_name(name, backend)
    backend = backend or DEFAULT_BACKEND
    if name in BRAX_ENVS:
        return _brax_factory(name)(backend)
    if name in playground_names():
        from jaxskills.envs.playground_env import PlaygroundEnv

        return PlaygroundEnv(name, backend)
    return _REGISTRY[name](backend)


def make_env(name: str, backend: str | None = None, episode_length: int | None = None,
             num_envs: int = 1) -> VecEnv:
    """The vmapped, auto-resetting env `name` with `num_envs` copies."""
    env = make_base_env(name, backend)
    T = int(episode_length or env.default_episode_length)
    if T < 1:
        raise ValueError(f"episode_length must be >= 1, got {T}")
    return VecEnv(env, num_envs=num_envs, episode_length=T)
