"""Name -> objective factory. `make_objective(cfg, obs_size)`; the trainer never looks at names."""
from __future__ import annotations


def _diayn(cfg, obs_size):
    from jaxskills.objectives.diayn import DIAYN, DIAYNConfig

    return DIAYN(DIAYNConfig(cfg.num_skills, tuple(cfg.disc_hidden), cfg.disc_lr, cfg.add_log_p), obs_size)


_FACTORIES = {"diayn": _diayn}


def register(name, factory):
    _FACTORIES[name] = factory


def algo_names():
    return tuple(_FACTORIES)


def make_objective(cfg, obs_size):
    if cfg.algo not in _FACTORIES:
        raise ValueError(f"--algo: unknown algorithm '{cfg.algo}'; choose one of: {', '.join(_FACTORIES)}")
    return _FACTORIES[cfg.algo](cfg, obs_size)
