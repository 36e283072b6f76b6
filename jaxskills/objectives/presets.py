"""The algorithms as presets of the seed paper's design axes (§III, §V), and the settings that
follow from an algorithm's name. `jaxskills.objectives.options` explains each switch; a switch
left at "auto" in a Config takes its --algo's value. Plain Python: the config imports it."""
from __future__ import annotations

AXES = {"prior": ("uniform", "learned"), "duration": ("episode", "fixed", "learned"),
        "disc_input": ("state", "s0_sf", "trajectory"), "curriculum": ("none", "valor")}
ALGO_AXES = {
    "diayn": dict(prior="uniform", duration="episode", disc_input="state", curriculum="none"),
    "valor": dict(prior="uniform", duration="episode", disc_input="trajectory", curriculum="valor"),
    "vic": dict(prior="learned", duration="fixed", disc_input="s0_sf", curriculum="none"),
    "proposal": dict(prior="learned", duration="fixed", disc_input="state", curriculum="none"),
}

# Per-algorithm defaults beyond the switches (a flag given on the command line wins).
# VALOR's reward is log P_D(c|τ) alone (Achiam et al. 2018; docs/REFERENCES.md §1), without the −log p(c)
# of the MI form that the other presets pay.
# METRA and LSD: their code's SAC on state-based Ant and HalfCheetah (docs/REFERENCES.md §1, "METRA,
# LSD and DADS") tunes α to the target entropy −|A|/2. Its lr 1e-4 and batch 256 stay the preset's,
# so that METRA, LSD and DIAYN compare at one SAC size and budget; its fixed observation
# normalisation is --obs-norm-episodes (off by default: its 10000 random episodes cost minutes of a
# brax env on the CPU, and the mazes' positions are already of order one cell).
ALGO_DEFAULTS = {"valor": dict(add_log_p=False),
                 **{a: dict(auto_alpha=True, target_entropy_per_dim=-0.5) for a in ("metra", "lsd")}}

# Objectives outside the four switches (`metra.py`, `dads.py`): they take none of them.
METRIC_ALGOS = ("metra", "lsd", "dads")


def resolve_axes(cfg) -> dict:
    """The four switches of `cfg`, "auto" replaced by the --algo's preset (diayn's if none)."""
    pre = ALGO_AXES.get(cfg.algo, ALGO_AXES["diayn"])
    return {a: (pre[a] if getattr(cfg, a) == "auto" else getattr(cfg, a)) for a in AXES}


def end_buffer_rows(cfg) -> int:
    """Option-end rows the objective keeps: --end-buffer-size, or where it is 0 (auto) the newest
    max(64, 2·num_envs), about each env's last two option ends: VIC's Algorithm 1 and VALOR's VPG
    are on-policy (q, the decoder and the prior's REINFORCE learn from the options just
    finished), and these rows are the off-policy stand-in. Over 10000 rows (every option of a
    short run) VALOR's decoder memorises them and its curriculum stalls, and VIC's prior is
    reinforced on options its old priors drew (docs/PERFORMANCE.md). The controller's meta-Q
    learns off-policy: max(10000, num_envs) segments."""
    if cfg.end_buffer_size:
        return cfg.end_buffer_size
    if cfg.algo == "controller":
        return max(10_000, cfg.num_envs)
    return max(64, 2 * cfg.num_envs)
