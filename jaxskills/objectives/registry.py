"""The one list of algorithms: name -> objective factory. `make_objective(cfg, obs_size)`; the
trainer never looks at names. diayn, vic, valor and proposal are presets of the one configurable
objective (`presets.ALGO_AXES`, options.py); metra and lsd are the two constraints of the
metric-aware objective (metra.py), dads the skill-dynamics one (dads.py); sac trains on the env's
reward (finetuning); controller is a meta-policy over frozen skills."""
from __future__ import annotations

from jaxskills.objectives import controller, dads, extrinsic, metra, options
from jaxskills.objectives.presets import ALGO_AXES


def _sac(cfg, obs_size):
    """Policy input and action size as the skills of `cfg`'s switches (obs ⊕ one-hot if all auto)."""
    return extrinsic.Extrinsic(cfg.num_skills, obs_size, cfg.fixed_skill, cfg.reward_scale,
                               extrinsic.skill_inputs(cfg, obs_size), skill_every=cfg.skill_every,
                               skill_vector=cfg.skill_vector)


_FACTORIES = {**{name: options.from_config for name in ALGO_AXES},
              "metra": lambda cfg, n: metra.from_config(cfg, n, "dual"),
              "lsd": lambda cfg, n: metra.from_config(cfg, n, "spectral"),
              "dads": dads.from_config,
              "sac": _sac, "controller": controller.from_config}


def register(name, factory):
    _FACTORIES[name] = factory


def algo_names():
    return tuple(_FACTORIES)


def make_objective(cfg, obs_size):
    if cfg.algo not in _FACTORIES:
        raise ValueError(f"--algo: unknown algorithm '{cfg.algo}'; choose one of: {', '.join(_FACTORIES)}")
    return _FACTORIES[cfg.algo](cfg, obs_size)
