"""SAC's update split into its parts, per-leaf vs flat parameters, in ms per update.

    python -m benchmarks.sac_layouts [--hidden 256,256 --batch-size 256 --steps 50]
    taskset -c 0 python -m benchmarks.sac_layouts     # the same on one core

The real `jaxskills.rl.sac.SAC` on a fixed random batch (no env, no discriminator), each part
scanned `--steps` times in one compiled call: the whole `update`; the critic's loss and gradient
alone; the actor's alone; both gradients (`SAC.grads`) with a plain step; Adam on both
networks. On the 2-core CPU the flat layout is slower only where both gradients share a program
(docs/PERFORMANCE.md): comparing a run on one core with one on two shows that
it is lost parallelism.
"""
from __future__ import annotations

import argparse
import os
import time

import jax
import jax.numpy as jnp
import optax

from benchmarks.common import emit, hidden_of
from jaxskills.rl.sac import SAC, Batch, SACConfig


def parts(sac: SAC, b: Batch, noise):
    """name → (SACState → SACState), one update's part each."""
    B = b.obs.shape[0]
    nudge = lambda p, g: jax.tree.map(lambda x, y: x - 1e-9 * y, p, g)

    def whole(st):
        return sac.update(st, b, None, noise)[0]

    def critic(st):
        g = jax.grad(lambda q: sac.critic_loss(q, st, b, noise[B:])[0])(st.q)
        return st.replace(q=nudge(st.q, g))

    def actor(st):
        g = jax.grad(lambda p: sac.actor_loss(p, st, b, noise[:B])[0])(st.policy)
        return st.replace(policy=nudge(st.policy, g))

    def both(st):
        _, (g_pi, g_q) = sac.grads(st, b, noise)
        return st.replace(policy=nudge(st.policy, g_pi), q=nudge(st.q, g_q))

    def adam(st):
        u, q_opt = sac.opt.update(st.q, st.q_opt, st.q)
        v, p_opt = sac.opt.update(st.policy, st.policy_opt, st.policy)
        return st.replace(q=optax.apply_updates(st.q, u), q_opt=q_opt,
                          policy=optax.apply_updates(st.policy, v), policy_opt=p_opt)

    return {"whole": whole, "critic": critic, "actor": actor, "both_grads": both, "adam": adam}


def time_part(fn, st, steps):
    run = jax.jit(lambda s: jax.lax.scan(lambda c, _: (fn(c), None), s, None, length=steps)[0])
    st = run(st)
    jax.block_until_ready(st)
    t0 = time.perf_counter()
    st = run(st)
    jax.block_until_ready(st)
    return 1e3 * (time.perf_counter() - t0) / steps


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--hidden", default="256,256")
    p.add_argument("--batch-size", type=int, default=256)
    p.add_argument("--obs", type=int, default=27, help="policy input (obs ⊕ one-hot skill)")
    p.add_argument("--act", type=int, default=6)
    p.add_argument("--steps", type=int, default=50, help="updates per timed call")
    p.add_argument("--json", default=None)
    a = p.parse_args(argv)
    if min(a.batch_size, a.obs, a.act, a.steps) < 1:
        p.error("--batch-size, --obs, --act and --steps must be >= 1")
    h = hidden_of(a)
    k1, k2, k3 = jax.random.split(jax.random.PRNGKey(0), 3)
    B = a.batch_size
    b = Batch(jax.random.normal(k1, (B, a.obs)), jnp.zeros((B, a.act)), jnp.zeros(B), jnp.ones(B),
              jax.random.normal(k2, (B, a.obs)))
    noise = jax.random.normal(k3, (2 * B, a.act))
    rows = []
    for flat in (False, True):
        sac = SAC(SACConfig(hidden=h), a.obs, a.act, flat=flat)
        st = sac.init(jax.random.PRNGKey(1))
        ms = {name: time_part(fn, st, a.steps) for name, fn in parts(sac, b, noise).items()}
        row = {"layout": "flat" if flat else "per_leaf", "policy_arrays": len(jax.tree.leaves(st.policy)), **ms}
        print(f"{row['layout']:8s} " + "  ".join(f"{k} {v:.3f}" for k, v in ms.items()) + " ms/update")
        rows.append(row)
    cpus = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count()
    return emit({"device": str(jax.devices()[0]), "cpus": cpus, "rows": rows, "config": vars(a)}, a.json)


if __name__ == "__main__":
    from jaxskills import cli_setup

    cli_setup()
    main()
