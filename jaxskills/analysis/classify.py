"""The paper's hand classification of HalfCheetah skills, made automatic (numpy only).

Supplementary text: of 20 options, all hold static poses; 11 are reachable with no training;
9 end in unrecoverable states, 6 semi-recoverable, 5 recoverable. Each test below takes
measured arrays, so it can be checked without physics; `torso_changes` turns brax pipeline
states into the measurements `recoverability` needs.
"""
from __future__ import annotations

import numpy as np

RECOVERABILITY = ("unrecoverable", "semi-recoverable", "recoverable")
DEFAULT_THRESHOLDS = {"position": 0.5, "height": 0.1, "orientation": 0.5}  # m, m, rad


def static_scores(traj, frac: float = 0.5, scale=None):
    """(step, dev) of the last `frac` of a trajectory [T, D] (or [..., T, D]).

    step: mean over steps of the RMS-over-dims per-step change ||s_{t+1} - s_t|| / sqrt(D);
    dev: max over steps of the RMS-over-dims deviation from that segment's mean state.
    States are divided by `scale` ([D] or scalar, e.g. the untrained states' std) first.
    """
    x = np.asarray(traj, np.float64)
    if scale is not None:
        x = x / np.maximum(np.asarray(scale, np.float64), 1e-8)
    T, D = x.shape[-2:]
    seg = x[..., T - max(2, int(round(T * frac))):, :]
    rms = lambda v: np.sqrt(np.mean(v ** 2, axis=-1))  # noqa: E731
    step = rms(np.diff(seg, axis=-2)).mean(-1)
    dev = rms(seg - seg.mean(-2, keepdims=True)).max(-1)
    return step, dev


def is_static(traj, frac: float = 0.5, threshold: float = 0.05, dev_threshold: float = 0.1,
              scale=None):
    """True where the state barely changes over the last `frac` of the episode.

    Static iff `static_scores` step < `threshold` (no jitter/oscillation) and dev <
    `dev_threshold` (no slow drift). Defaults are in raw units (HalfCheetah obs: joint angles
    in rad, velocities in units/s; a running cheetah scores step ~1); pass `scale` to measure
    in standard deviations instead. Works on [T, D] (-> bool) or [K, T, D] (-> [K] bool).
    """
    step, dev = static_scores(traj, frac, scale)
    return (step < threshold) & (dev < dev_threshold)


def _nn_dist(a, b, exclude_self=False, chunk: int = 256):
    """RMS-over-dims distance from each row of a to its nearest row of b (rows of `a` in
    chunks, so memory is chunk x len(b) x D rather than len(a) x len(b) x D)."""
    out = np.empty(len(a))
    for i in range(0, len(a), chunk):
        d = np.sqrt(((a[i:i + chunk, None, :] - b[None, :, :]) ** 2).mean(-1))  # RMS over dims
        if exclude_self:
            j = np.arange(i, min(i + chunk, len(a)))
            d[j - i, j] = np.inf
        out[i:i + chunk] = d.min(1)
    return out


def reachable_untrained(settled_states, untrained_states, threshold=None, quantile: float = 0.95):
    """Is each skill's settled state [K, D] within the states an untrained policy reaches?

    `untrained_states` [N, D]: states a random/untrained policy visits in its first k steps.
    Both are standardised by the untrained states' mean and std (per dim); the distance is
    the RMS-over-dims Euclidean distance to the nearest untrained state (i.e. in std units).
    `threshold`: a float, or None = the `quantile` of the untrained states' own leave-one-out
    nearest-neighbour distances ("as close to the cloud as a typical member of it").
    Returns (reachable [K] bool, distances [K], threshold used).
    """
    u = np.asarray(untrained_states, np.float64)
    s = np.atleast_2d(np.asarray(settled_states, np.float64))
    mu, sd = u.mean(0), np.maximum(u.std(0), 1e-6)
    u, s = (u - mu) / sd, (s - mu) / sd
    if threshold is None:
        threshold = float(np.quantile(_nn_dist(u, u, exclude_self=True), quantile))
    dist = _nn_dist(s, u)
    return dist < threshold, dist, float(threshold)


def quat_angle(q0, q1):
    """Rotation angle (rad) between unit quaternions [..., 4] (w, x, y, z or any fixed order)."""
    q0, q1 = np.asarray(q0, np.float64), np.asarray(q1, np.float64)
    dot = np.abs((q0 * q1).sum(-1)) / (np.linalg.norm(q0, axis=-1) * np.linalg.norm(q1, axis=-1))
    return 2.0 * np.arccos(np.clip(dot, 0.0, 1.0))


def torso_changes(states=None, pos=None, rot=None, time_axis: int = 0):
    """Largest change of the torso from its first state over a rollout.

    Give time-stacked brax pipeline states (torso = body 0: x.pos[..., 0, :], x.rot[..., 0, :])
    or `pos` [T, ..., 3] and `rot` [T, ..., 4] directly (time along `time_axis`).
    Returns {'position': max horizontal (x-y) distance, 'height': max |z - z0|,
    'orientation': max rotation angle (rad)}, each with the time axis reduced.
    """
    if states is not None:
        s = getattr(states, "inner", states)
        pos, rot = np.asarray(s.x.pos)[..., 0, :], np.asarray(s.x.rot)[..., 0, :]
    pos = np.moveaxis(np.asarray(pos, np.float64), time_axis, 0)
    rot = np.moveaxis(np.asarray(rot, np.float64), time_axis, 0)
    d = pos - pos[:1]
    return {
        "position": np.linalg.norm(d[..., :2], axis=-1).max(0),
        "height": np.abs(d[..., 2]).max(0),
        "orientation": quat_angle(rot[:1], rot).max(0),
    }


def recoverability(changes, thresholds=None):
    """Classify settled states by what any controller can still change from them.

    `changes`: dict with 'position', 'height', 'orientation' arrays of shape [K] or [K, M]:
    the largest torso change reached within T steps from skill k's settled state by
    controller m (the agent's skills and/or random policies); the max over M is taken
    ("can any of them"). `thresholds`: dict overriding DEFAULT_THRESHOLDS (0.5 m, 0.1 m,
    0.5 rad). Rule, with move = position > thr and posture = (height > thr or orientation > thr):
    move and posture -> 'recoverable'; exactly one -> 'semi-recoverable'; neither ->
    'unrecoverable'. Returns a [K] array of those strings.
    """
    thr = {**DEFAULT_THRESHOLDS, **(thresholds or {})}

    def best(k):
        v = np.asarray(changes[k], np.float64)
        return v.max(-1) if v.ndim > 1 else v

    move = best("position") > thr["position"]
    posture = (best("height") > thr["height"]) | (best("orientation") > thr["orientation"])
    return np.asarray(RECOVERABILITY)[move.astype(int) + posture.astype(int)]


def summarize(classes) -> dict:
    """Counts from {'static': [K] bool, 'reachable_untrained': [K] bool,
    'recoverability': [K] str} (any key may be missing), with the paper's phrasing in 'text'.
    """
    out, parts = {}, []
    n = None
    if "static" in classes:
        st = np.asarray(classes["static"], bool)
        n = len(st)
        out["static"] = int(st.sum())
        parts.append(f"{out['static']} of {n} options static")
    if "reachable_untrained" in classes:
        r = np.asarray(classes["reachable_untrained"], bool)
        n = n or len(r)
        out["reachable_untrained"] = int(r.sum())
        parts.append(f"{out['reachable_untrained']} reachable untrained")
    if "recoverability" in classes:
        rc = np.asarray(classes["recoverability"]).astype(str)
        n = n or len(rc)
        for c in RECOVERABILITY:
            out[c] = int((rc == c).sum())
        parts.append(", ".join(f"{out[c]} {c}" for c in RECOVERABILITY))
    out["n_options"] = int(n or 0)
    out["text"] = "; ".join(parts)
    return out


# --- measurements with physics (JAX; any jaxskills Env) ------------------------------------
def _random_actions(env, start, keys, steps: int, record):
    """`envs.rollout.rollout` of uniform random actions from the batched EnvStates `start` [n],
    env i's actions drawn from split(keys[i], steps) (one [A] draw a step); record's [n, T, ...]."""
    import jax.numpy as jnp

    from jaxskills.envs.rollout import per_env_keys, random_actor, rollout

    rec, _ = rollout(env, start, random_actor(env.action_size), record, per_env_keys(keys, steps),
                     carry=jnp.zeros(len(keys), jnp.int32))
    return rec


def random_policy_rollout(env, start, key, n: int, steps: int):
    """`n` uniform-random-action rollouts of `steps` steps from the unbatched EnvState `start`.

    Returns the time-major inner states [steps + 1, n, ...] (start included), e.g. brax
    pipeline states for `torso_changes(states)`. Ignores termination (physics goes on).
    """
    import jax
    import jax.numpy as jnp

    def run(start, key):
        starts = jax.tree.map(lambda x: jnp.broadcast_to(x, (n,) + x.shape), start)
        rec = _random_actions(env, starts, jax.random.split(key, n), steps, lambda s: {"inner": s.inner})
        time_major = lambda a, b: jnp.concatenate([a[None], jnp.swapaxes(b, 0, 1)])  # noqa: E731
        return jax.tree.map(time_major, starts.inner, rec["inner"])

    return jax.jit(run)(start, key)


def untrained_states(env, key, n: int, k: int) -> np.ndarray:
    """Observations [n * k, D] of `n` episodes' first `k` steps under uniform random actions
    (the "no training whatsoever" reference of `reachable_untrained`)."""
    import jax

    def run(key):
        k0, k1 = jax.vmap(jax.random.split, out_axes=1)(jax.random.split(key, n))  # each episode's split
        return _random_actions(env, jax.vmap(env.reset)(k0), k1, k, lambda s: {"obs": s.obs})["obs"]

    return np.asarray(jax.jit(run)(key)).reshape(n * k, -1)
