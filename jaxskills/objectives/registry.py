"""Name -> objective factory. `make_objective(cfg, obs_size)`; the trainer never looks at names."""
from __future__ import annotations


def _options(cfg, obs_size):
    """diayn, vic, valor, proposal: presets of the one configurable objective (options.py)."""
    from jaxskills.objectives.options import from_config

    return from_config(cfg, obs_size)


def _sac(cfg, obs_size):
    """Policy input and action size as the skills of `cfg`'s switches (obs ⊕ one-hot if all auto)."""
    from jaxskills.objectives.extrinsic import Extrinsic, skill_inputs

    return Extrinsic(cfg.num_skills, obs_size, cfg.fixed_skill, cfg.reward_scale, skill_inputs(cfg, obs_size),
                     skill_every=getattr(cfg, "skill_every", 0))


def _controller(cfg, obs_size):
    from jaxskills.objectives.controller import from_config

    return from_config(cfg, obs_size)


_FACTORIES = {"diayn": _options, "vic": _options, "valor": _options, "proposal": _options, "sac": _sac,
              "controller": _controller}


def register(name, factory):
    _FACTORIES[name] = factory


def algo_names():
    return tuple(_FACTORIES)


def make_objective(cfg, obs_size):
    if cfg.algo not in _FACTORIES:
        raise ValueError(f"--algo: unknown algorithm '{cfg.algo}'; choose one of: {', '.join(_FACTORIES)}")
    return _FACTORIES[cfg.algo](cfg, obs_size)
