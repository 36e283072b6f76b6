"""QDax DIAYN throughput on a brax env: QDax's own training iteration, timed without compile/warm-up.

Run under the QDax venv (it must not import jaxskills; benchmarks.peers.qdax_diayn calls it):

    /tmp/qdaxenv/bin/python benchmarks/qdax_diayn.py --env halfcheetah --backend spring \
        --num-envs 250 --num-skills 5 --batch-size 256 --grad-updates-per-step 62 \
        --hidden 256,256 --episode-length 100 --steps 100000 --warmup-steps 8192

What runs is QDax's DIAYN as in QDax's examples/diayn.ipynb: `qdax.tasks.brax.v2.create` (brax
EpisodeWrapper + VmapWrapper + AutoResetWrapper), `DIAYN.play_step_fn` with the fixed one-hot
skill per env (env i plays skill i % num_skills), `ReplayBuffer`, `warmstart_buffer` for the
warm-up, and `do_iteration_fn` (one env step over all envs, buffer insert, then
`grad_updates_per_step` calls of `DIAYN.update`) scanned with `jax.lax.scan` inside one jitted
function per timed call. Plain brax envs have no state descriptor, so the discriminator gets the
full observation (`descriptor_full_state=True`), which is what jaxskills' DIAYN does (q(z|s)).

The last stdout line is one JSON object with env_steps_per_sec, updates_per_sec, compile_s, device.
"""
from __future__ import annotations

import argparse
import functools
import json
import sys
import time

import jax
import jax.numpy as jnp
import numpy as np

from qdax.baselines.diayn import DIAYN, DiaynConfig
from qdax.core.neuroevolution.buffers.buffer import QDTransition, ReplayBuffer
from qdax.core.neuroevolution.sac_td3_utils import do_iteration_fn, warmstart_buffer
import qdax.tasks.brax.v2 as environments


def parse(argv=None):
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--env", default="halfcheetah")
    p.add_argument("--backend", default="spring")
    p.add_argument("--num-envs", type=int, default=250, help="a multiple of --num-skills")
    p.add_argument("--num-skills", type=int, default=5)
    p.add_argument("--batch-size", type=int, default=256)
    p.add_argument("--grad-updates-per-step", type=int, default=62,
                   help="DIAYN.update calls per iteration (one env step of all envs)")
    p.add_argument("--hidden", default="256,256")
    p.add_argument("--episode-length", type=int, default=100)
    p.add_argument("--buffer-size", type=int, default=100_000)
    p.add_argument("--steps", type=int, default=100_000, help="env steps to time")
    p.add_argument("--warmup-steps", type=int, default=0, help="env steps of the initial policy put in the buffer first (untimed)")
    p.add_argument("--iters-per-call", type=int, default=40, help="iterations scanned in one jitted call")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--descriptor-full-state", type=int, default=1)
    return p.parse_args(argv)


def main(argv=None):
    a = parse(argv)
    if a.num_envs % a.num_skills:
        sys.exit(f"--num-envs {a.num_envs} must be a multiple of --num-skills {a.num_skills} (QDax DIAYN)")
    hidden = tuple(int(x) for x in a.hidden.split(","))
    n_env, n_upd = a.num_envs, a.grad_updates_per_step

    env = environments.create(env_name=a.env, batch_size=n_env, episode_length=a.episode_length,
                              auto_reset=True, backend=a.backend)
    key = jax.random.PRNGKey(a.seed)
    key, k_env = jax.random.split(key)
    env_state = jax.jit(env.reset)(rng=k_env)

    full = bool(a.descriptor_full_state)
    desc_dim = env.observation_size if full else getattr(env, "behavior_descriptor_length", 2)
    # play_step_fn stores a (N, 2) zero descriptor when the env has none; update() swaps in the obs
    stored_desc_dim = getattr(env, "behavior_descriptor_length", 2) if "state_descriptor" in env_state.info else 2
    dummy = QDTransition.init_dummy(observation_dim=env.observation_size + a.num_skills,
                                    action_dim=env.action_size, descriptor_dim=stored_desc_dim)
    buffer = ReplayBuffer.init(buffer_size=a.buffer_size, transition=dummy)

    cfg = DiaynConfig(batch_size=a.batch_size, episode_length=a.episode_length, tau=0.005,
                      normalize_observations=False, learning_rate=3e-4, alpha_init=1.0, discount=0.97,
                      reward_scaling=1.0, critic_hidden_layer_size=hidden, policy_hidden_layer_size=hidden,
                      fix_alpha=False, num_skills=a.num_skills, descriptor_full_state=full)
    diayn = DIAYN(config=cfg, action_size=env.action_size)
    ts = diayn.init(key, action_size=env.action_size, observation_size=env.observation_size,
                    descriptor_size=desc_dim)

    skills = jnp.concatenate([jnp.eye(a.num_skills)] * (n_env // a.num_skills), axis=0)
    play_step = functools.partial(diayn.play_step_fn, skills=skills, env=env, deterministic=False)

    # do_iteration_fn takes updates as a fraction of env_batch_size: int(g * N) updates
    g = n_upd / n_env
    if int(g * n_env) != n_upd:
        g = (n_upd + 1e-6) / n_env
    assert int(g * n_env) == n_upd, (g, n_env, n_upd)
    do_iteration = functools.partial(do_iteration_fn, env_batch_size=n_env, grad_updates_per_step=g,
                                     play_step_fn=play_step, update_fn=diayn.update)

    def _scan_do_iteration(carry, _):
        training_state, env_state, replay_buffer, metrics = do_iteration(*carry)
        return (training_state, env_state, replay_buffer), metrics

    def run(carry):
        carry, metrics = jax.lax.scan(_scan_do_iteration, carry, (), length=a.iters_per_call)
        return carry, jax.tree.map(lambda x: x[-1], metrics)

    # warm-up fill (QDax's warmstart_buffer: policy rollouts, no updates); not timed
    t_w = time.time()
    if a.warmup_steps >= n_env:
        buffer, env_state, ts = warmstart_buffer(replay_buffer=buffer, training_state=ts, env_state=env_state,
                                                 num_warmstart_steps=a.warmup_steps, env_batch_size=n_env,
                                                 play_step_fn=play_step)
        jax.block_until_ready(buffer)
    warmup_s = time.time() - t_w

    carry = (ts, env_state, buffer)
    t0 = time.time()
    fn = jax.jit(run, donate_argnums=0).lower(carry).compile()
    compile_s = time.time() - t0
    carry, m = fn(carry)  # one untimed call (first-run effects)
    jax.block_until_ready((carry, m))

    steps_per_call = a.iters_per_call * n_env
    calls = max(1, -(-a.steps // steps_per_call))
    t0 = time.time()
    for _ in range(calls):
        carry, m = fn(carry)
    jax.block_until_ready((carry, m))
    dt = time.time() - t0
    m = {k: float(jnp.mean(v)) for k, v in m.items()}
    out = {"env_steps_per_sec": calls * steps_per_call / dt,
           "updates_per_sec": calls * a.iters_per_call * n_upd / dt,
           "compile_s": compile_s, "device": str(jax.devices()[0]),
           "timed_env_steps": calls * steps_per_call, "timed_s": dt, "warmup_s": warmup_s,
           "num_envs": n_env, "num_skills": a.num_skills, "grad_updates_per_iter": n_upd,
           "batch_size": a.batch_size, "hidden": list(hidden), "episode_length": a.episode_length,
           "buffer_size": a.buffer_size, "warmup_steps": a.warmup_steps, "iters_per_call": a.iters_per_call,
           "descriptor_full_state": full, "env": a.env, "backend": a.backend,
           "finite": bool(np.all(np.isfinite(list(m.values())))), "last_metrics": m,
           "jax": jax.__version__}
    print(json.dumps(out))
    return out


if __name__ == "__main__":
    main()
