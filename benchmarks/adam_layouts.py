"""Per-leaf vs flat parameter layout for the optimiser step, in kernels and µs per step.

    python -m benchmarks.adam_layouts [--hidden 256,256 --batch-size 256 --steps 200]

A stand-in for one update's parameter traffic (docs/PERFORMANCE.md §5): a policy-,
a twin-critic- and a discriminator-sized MLP, a loss through all three on a random batch, and an
Adam step, scanned `--steps` times. `tree`: optax.adam over the parameter PyTrees (one fused
kernel per leaf on a GPU); `flat`: the parameters live in one float32 vector, unravelled (sliced)
where the matmuls read them, so Adam is one elementwise pass. Prints both, and their kernels
per step (`benchmarks.hlo_kernels`). A prediction tool for the GPU; not part of the trainer.
"""
from __future__ import annotations

import argparse
import time

import jax
import jax.numpy as jnp
import optax
from jax.flatten_util import ravel_pytree

from benchmarks.common import emit
from benchmarks.hlo_kernels import computations, kernels, loop_bodies
from jaxskills.rl.networks import MLP, EnsembleMLP


def nets(hidden, obs=17, act=6, skills=5):
    pol, disc = MLP(hidden, 2 * act), MLP(hidden, skills)
    q = EnsembleMLP(hidden, 1, 2)
    k = jax.random.split(jax.random.PRNGKey(0), 3)
    params = {"policy": pol.init(k[0], jnp.zeros((1, obs + skills))), "q": q.init(k[1], obs + skills + act),
              "disc": disc.init(k[2], jnp.zeros((1, obs)))}

    def loss(p, x):
        a = jnp.tanh(pol.apply(p["policy"], x[:, :obs + skills])[:, :act])
        xq = jnp.concatenate([x[:, :obs + skills], a], -1)
        qv = q.apply(p["q"], jnp.broadcast_to(xq, (2,) + xq.shape))
        lq = jax.nn.log_softmax(disc.apply(p["disc"], x[:, :obs]))
        return jnp.mean(qv ** 2) + jnp.mean(lq)

    return params, loss, obs + skills


def run(layout, hidden, batch, steps):
    params, loss, width = nets(hidden)
    opt = optax.adam(3e-4)
    x = jax.random.normal(jax.random.PRNGKey(1), (steps, batch, width))
    if layout == "flat":
        flat, unravel = ravel_pytree(params)
        state = (flat, opt.init(flat))
        f = lambda p, xb: loss(unravel(p), xb)
    else:
        state = (params, opt.init(params))
        f = loss

    def step(c, xb):
        p, o = c
        g = jax.grad(f)(p, xb)
        u, o = opt.update(g, o, p)
        return (optax.apply_updates(p, u), o), None

    fn = jax.jit(lambda s, xs: jax.lax.scan(step, s, xs)[0])
    comp = fn.lower(state, x).compile()
    k = max((sum(c.values()) for _, c, n in loop_bodies(computations(comp.as_text())) if n == steps),
            default=None)
    state = comp(state, x)
    jax.block_until_ready(state)
    t0 = time.time()
    state = comp(state, x)
    jax.block_until_ready(state)
    return {"layout": layout, "us_per_step": 1e6 * (time.time() - t0) / steps, "kernels_per_step": k}


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--hidden", default="256,256")
    p.add_argument("--batch-size", type=int, default=256)
    p.add_argument("--steps", type=int, default=200)
    p.add_argument("--json", default=None)
    a = p.parse_args(argv)
    h = tuple(int(v) for v in a.hidden.split(","))
    rows = [run(layout, h, a.batch_size, a.steps) for layout in ("tree", "flat")]
    for r in rows:
        print(f"{r['layout']:5s} {r['us_per_step']:8.1f} µs/step  {r['kernels_per_step']} kernels/step")
    return emit({"device": str(jax.devices()[0]), "rows": rows, "config": vars(a)}, a.json)


if __name__ == "__main__":
    from jaxskills import cli_setup

    cli_setup()
    main()
