"""SAC's losses in one forward/backward pass: the variant the trainer's loss-by-loss update is
measured against (docs/PERFORMANCE.md: the losses one by one are +9 % at 5 skills and +28 % at
50 on an H100 under CONCURRENT command buffers; the one pass has fewer kernels, which only pays
under XLA's default serial scheduling). Same numbers as `SAC` to float rounding
(tests/test_benchmarks.py).

    from benchmarks.sac_one_pass import use_one_pass
    tr = use_one_pass(Trainer(cfg))      # before the first compile

`benchmarks.common.trainer(cfg, sac_pass="one")`, `benchmarks.steps_per_sec --sac-pass one` and
its `one_pass` variant, and `benchmarks.hlo_kernels --sac-pass one` build it.
"""
from __future__ import annotations

import jax
import jax.numpy as jnp

from jaxskills.rl.networks import tanh_gaussian
from jaxskills.rl.sac import SAC, Batch, SACState

SAC_PASSES = ("separate", "one")  # the trainer's, this module's


class OnePassSAC(SAC):
    """`SAC` whose gradients come from one forward/backward pass over the critic and actor losses."""

    def joint_loss(self, params, st: SACState, b: Batch, noise):
        """critic_loss + actor_loss at the pre-step parameters, in one forward pass:
        the policy runs once on [s; s'] (a ~ π(·|s) for the actor, a' ~ π(·|s') for the target),
        and the twin critic (critic loss), its gradient-stopped copy (actor loss: moves only π)
        and the target twin run as one 6-member ensemble, one batched matmul per layer."""
        pol, q = self.pi(params[0]), self.qp(params[1])
        B = b.obs.shape[0]
        alpha = jnp.exp(st.log_alpha)
        a_all, logp_all = tanh_gaussian(noise, *self.policy_net.apply(pol, jnp.concatenate([b.obs, b.next_obs])))
        a_pi, a2, logp_pi, logp2 = a_all[:B], a_all[B:], logp_all[:B], logp_all[B:]
        sg = jax.lax.stop_gradient
        members = jax.tree.map(lambda c, t: jnp.concatenate([c, sg(c), t]), q, self.qp(st.q_target))
        x_sa = jnp.concatenate([b.obs, b.action], -1)
        x_pi = jnp.concatenate([b.obs, a_pi], -1)
        x_t = jnp.concatenate([b.next_obs, a2], -1)
        out = self.q_net.net.apply(members, jnp.stack([x_sa, x_sa, x_pi, x_pi, x_t, x_t]))[..., 0]
        v2 = jnp.minimum(out[4], out[5]) - alpha * logp2
        target = sg(b.reward + self.cfg.gamma * b.mask * v2)
        q_loss = 0.5 * (jnp.mean((out[0] - target) ** 2) + jnp.mean((out[1] - target) ** 2))
        pi_loss = jnp.mean(alpha * logp_pi - jnp.minimum(out[2], out[3]))
        aux = {"q_loss": q_loss, "q_mean": jnp.mean(out[0]), "pi_loss": pi_loss,
               "entropy": -jnp.mean(logp_pi), "logp": jnp.mean(logp_pi)}
        return q_loss + pi_loss, aux

    def grads(self, st: SACState, b: Batch, noise):
        return jax.value_and_grad(self.joint_loss, has_aux=True)((st.policy, st.q), st, b, noise)


def one_pass(sac: SAC) -> OnePassSAC:
    """sac's networks, optimisers and layout, its update in one pass."""
    out = OnePassSAC.__new__(OnePassSAC)
    out.__dict__.update(sac.__dict__)
    return out


def use_one_pass(tr):
    """The Trainer `tr` with its SAC updating in one pass (call before its first compile)."""
    tr.sac = one_pass(tr.sac)
    return tr
