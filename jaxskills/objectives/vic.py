"""VIC, explicit options (Gregor et al. 2016; seed paper Algorithm 1, eq. 1b): the parts.

VIC is the preset (prior=learned, duration=fixed | learned, disc_input=s0_sf) of
`jaxskills.objectives.options.OptionObjective`:

1. Ω ~ p^C_θ(Ω|s0), a learned prior (`LearnedPrior`), sampled at the start of every option;
2. π(a|Ω,s) is followed until s_f: after `option_length` steps (`--duration fixed`) or at a learned
   stop decision capped at `max_option_length` (`--duration learned`: one extra action dimension of
   the SAC policy, a_stop > 0 ⇒ stop, trained by SAC on the same r_I; see `OptionObjective`);
3. q_φ(Ω|s0, s_f) (`FinalStateDiscriminator`) is regressed towards Ω on option-end transitions;
4. r_I = log q_φ(Ω|s0,s_f) − log p^C_θ(Ω|s0), paid on the option's last transition only;
5. SAC maximises r_I; p^C is reinforced with r_I (`reinforce_loss`);
6. s0 ← s_f: options chain within the episode (the trainer does that where `option_ends`).

Steps 3 and 5 use the options just finished in Algorithm 1; here they sample the newest
max(64, 2·num_envs) option ends by default (`presets.end_buffer_rows`, the off-policy stand-in).
"""
from __future__ import annotations

import jax
import jax.numpy as jnp
import optax

import flax.linen as nn

from jaxskills.objectives.classifier import Classifier
from jaxskills.rl.networks import MLP


class PriorMLP(nn.Module):
    """MLP whose output layer starts at zero, so p^C(Ω|s0) starts uniform for every s0."""

    hidden: tuple
    out: int

    @nn.compact
    def __call__(self, x):
        for h in self.hidden:
            x = nn.relu(nn.Dense(h)(x))
        return nn.Dense(self.out, kernel_init=nn.initializers.zeros)(x)


class FinalStateDiscriminator(Classifier):
    """q_φ(Ω|s0, s_f): an MLP on s0 ⊕ s_f."""

    def __init__(self, obs_size, num_options, hidden, lr):
        super().__init__(MLP(tuple(hidden), num_options), (2 * obs_size,), lr)

    def features(self, s0, s_f, memory):
        return jnp.concatenate([s0, s_f], -1)


class LearnedPrior(Classifier):
    """p^C_θ(Ω|s0): an MLP on s0 → K logits, uniform at init; trained by `reinforce_loss`."""

    def __init__(self, obs_size, num_options, hidden, lr):
        super().__init__(PriorMLP(tuple(hidden), num_options), (obs_size,), lr)
        self._step = jax.jit(self._reinforce_step)

    def features(self, s0, s_f, memory):
        return s0

    def reinforce_step(self, st, s0, z, ret, weight, entropy_coef=0.0):
        """One optimiser step on `reinforce_loss` (jitted; also fine inside a trace)."""
        return self._step(st, s0, z, ret, weight, entropy_coef)

    def reinforce_held(self, st, s0, z, ret, weight, entropy_coef=0.0):
        """`reinforce_step`'s outputs without the step (its other branch under a gate): (st, metrics)."""
        return st, reinforce_loss(st.params, self, s0, z, ret, weight, entropy_coef)[1]

    def _reinforce_step(self, st, s0, z, ret, weight, entropy_coef):
        (_, m), g = jax.value_and_grad(reinforce_loss, has_aux=True)(
            st.params, self, s0, z, ret, weight, entropy_coef)
        upd, opt = self.opt.update(g, st.opt, st.params)
        return st.replace(params=optax.apply_updates(st.params, upd), opt=opt), m


def reinforce_loss(params, prior: LearnedPrior, s0, z, ret, weight, entropy_coef=0.0):
    """−E[(R − b) log p^C(Ω|s0)] − β E[H(p^C(·|s0))] over option-end rows (weights `weight`).

    R = r_I (stop-gradient) of the option Ω that was followed from s0, b the weighted batch mean.
    Because r_I contains −log p^C(Ω|s0), this is already the policy gradient of I(Ω; s_f|s0)
    (eq. 1b) w.r.t. θ; β > 0 (`--prior-entropy-coef`) adds extra entropy regularisation."""
    lp = prior.log_probs(params, s0)
    lp_z = jnp.take_along_axis(lp, z[..., None], -1)[..., 0]
    n = jnp.maximum(jnp.sum(weight), 1.0)
    ret = jax.lax.stop_gradient(ret)
    adv = ret - jnp.sum(weight * ret) / n
    ent = -jnp.sum(jnp.exp(lp) * lp, -1)
    loss = -jnp.sum(weight * (adv * lp_z + entropy_coef * ent)) / n
    return loss, {"prior_loss": loss}
