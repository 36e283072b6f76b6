"""MountainCar (gymnasium parity), point mazes, grid worlds, coverage metrics."""
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxskills.analysis import coverage
from jaxskills.envs import coverage as metrics
from jaxskills.envs import make_base_env, make_env
from jaxskills.envs.grid_world import GridWorld, action_to_move
from jaxskills.envs.mountain_car import MountainCar
from jaxskills.envs.point_maze import LAYOUTS, PointMaze

ALL = ["mountain_car", "point_maze", "maze_square_bottleneck", "maze_open", "maze_four_rooms",
       "grid_world", "grid_open", "grid_four_rooms"]


# ---------------------------------------------------------------- MountainCar
def _ours(p0, actions):
    env = MountainCar()

    def f(s, a):
        s = env.step(s, a)
        return s, (s.obs, s.reward, s.terminated)

    s0 = env._state(jnp.float32(p0), jnp.float32(0))
    return jax.tree.map(np.asarray, jax.jit(lambda a: jax.lax.scan(f, s0, a)[1])(actions))


def _gym_rollout(genv, p0, actions=None, policy=None, T=999, seed=0):
    genv.state = np.array([p0, 0.0])  # float64, as gymnasium's reset leaves it
    rng = np.random.default_rng(seed)
    obs, rew, acts = [], [], []
    for t in range(T):
        a = actions[t] if actions is not None else policy(genv.state, rng)
        s, r, term, _, _ = genv.step(a)
        obs.append(s), rew.append(r), acts.append(a)
        if term:
            break
    return np.array(obs), np.array(rew), np.array(acts, np.float32), term


def test_mountain_car_gym_parity():
    gym = pytest.importorskip("gymnasium")
    genv = gym.make("MountainCarContinuous-v0").unwrapped
    rng = np.random.default_rng(0)
    p0s = np.asarray(jax.vmap(MountainCar().reset)(jax.random.split(jax.random.PRNGKey(0), 6))
                     .inner[:, 0])

    def pump(s, rng):  # energy pumping with noise: reaches the left wall and the goal
        return (np.array([np.sign(s[1]) or 1.0]) + rng.normal(0, 0.3, 1)).astype(np.float32)

    hit_wall = terminated = 0
    for i, p0 in enumerate(p0s):
        if i < 3:  # random open-loop actions, some outside [-1, 1] (force clipping)
            acts = rng.uniform(-1.5 if i else -1, 1.5 if i else 1, (999, 1)).astype(np.float32)
            g_obs, g_rew, _, g_term = _gym_rollout(genv, float(p0), actions=acts)
        else:  # closed loop on gym's state, replayed open loop in ours
            g_obs, g_rew, acts, g_term = _gym_rollout(genv, float(p0), policy=pump, seed=i)
        obs, rew, term = _ours(p0, jnp.asarray(acts))
        k = len(g_obs)
        # 1-ulp differences (gym takes cos in float64) accumulate over 999 float32 steps to
        # ~2e-5 on the slow random-action orbits; single steps agree to 1e-6 (next test).
        np.testing.assert_allclose(obs[:k], g_obs, atol=1e-4)
        np.testing.assert_allclose(rew[:k], g_rew, atol=1e-4)
        # same termination step (ours never terminates earlier, and does at gym's step)
        assert not term[:k - 1].any() and bool(term[k - 1]) == g_term
        hit_wall += (g_obs[:, 0] <= -1.2 + 1e-6).any()
        terminated += g_term
    assert hit_wall >= 1 and terminated >= 3  # the left wall and goal branches were exercised


def test_mountain_car_single_steps_match_gym_everywhere():
    gym = pytest.importorskip("gymnasium")
    genv = gym.make("MountainCarContinuous-v0").unwrapped
    rng = np.random.default_rng(1)
    n = 400
    s = np.stack([rng.uniform(-1.2, 0.6, n), rng.uniform(-0.07, 0.07, n)], 1).astype(np.float32)
    s[:20] = [-1.2, -0.05]  # at the left wall moving left
    s[20:40, 0] = rng.uniform(0.43, 0.45, 20)  # next to the goal
    a = rng.uniform(-2, 2, (n, 1)).astype(np.float32)
    env = MountainCar()
    out = jax.vmap(lambda x, u: env.step(env._state(x[0], x[1]), u))(jnp.asarray(s), a)
    for i in range(n):
        genv.state = s[i].copy()
        gs, gr, gt, _, _ = genv.step(a[i])
        np.testing.assert_allclose(np.asarray(out.obs[i]), gs, atol=1e-6)
        np.testing.assert_allclose(float(out.reward[i]), gr, atol=1e-5)
        assert bool(out.terminated[i]) == gt
    assert np.asarray(out.terminated).any() and not np.asarray(out.terminated).all()


def test_mountain_car_reset_distribution():
    s = jax.vmap(MountainCar().reset)(jax.random.split(jax.random.PRNGKey(3), 4000))
    p, v = np.asarray(s.obs[:, 0]), np.asarray(s.obs[:, 1])
    assert p.min() >= -0.6 and p.max() <= -0.4 and p.min() < -0.59 and p.max() > -0.41
    assert abs(p.mean() + 0.5) < 0.01 and abs(p.std() - 0.2 / np.sqrt(12)) < 0.005
    assert (v == 0).all()
    np.testing.assert_array_equal(np.asarray(s.pos), np.stack([p, 0 * p], 1))


# ---------------------------------------------------------------- point maze
def _crosses(p, q, segs):
    """[N, S] bool: does step p->q ([N, 2]) touch or cross wall segment ([S, 2, 2])? float64."""
    p, q = p[:, None].astype(np.float64), q[:, None].astype(np.float64)
    a, b = segs[None, :, 0].astype(np.float64), segs[None, :, 1].astype(np.float64)

    def orient(o, x, y):
        return np.sign((x[..., 0] - o[..., 0]) * (y[..., 1] - o[..., 1])
                       - (x[..., 1] - o[..., 1]) * (y[..., 0] - o[..., 0]))

    o1, o2, o3, o4 = orient(p, q, a), orient(p, q, b), orient(a, b, p), orient(a, b, q)
    proper = (o1 * o2 <= 0) & (o3 * o4 <= 0)
    col = (o1 == 0) & (o2 == 0)  # collinear: do the projections overlap?

    def overlap(i):
        lo1, hi1 = np.minimum(p[..., i], q[..., i]), np.maximum(p[..., i], q[..., i])
        lo2, hi2 = np.minimum(a[..., i], b[..., i]), np.maximum(a[..., i], b[..., i])
        return (lo1 <= hi2) & (lo2 <= hi1)

    return np.where(col, overlap(0) & overlap(1), proper)


def test_crossing_checker_itself():
    segs = np.array([[[0, 0], [1, 0]]], np.float32)
    p = np.array([[0.5, -1], [0.5, 1], [1.5, -1], [-1, 0], [2, 0], [1.001, -1]], np.float32)
    q = np.array([[0.5, 1], [0.5, 0], [1.5, 1], [0.5, 0], [3, 0], [1.001, 1]], np.float32)
    assert _crosses(p, q, segs)[:, 0].tolist() == [True, True, False, True, False, False]


def _maze_rollout(env, n=48, T=120, seed=0):
    """Random rollouts: 1/3 uniform actions, 2/3 thrown full-length at wall ends (jittered)."""
    ends = jnp.asarray(env.segments.reshape(-1, 2))

    def act(p, k):
        k1, k2, k3 = jax.random.split(k, 3)
        tgt = ends[jax.random.randint(k1, (), 0, len(ends))] + 0.05 * jax.random.normal(k2, (2,))
        aimed = (tgt - p) / (jnp.linalg.norm(tgt - p) + 1e-9)
        return jnp.where(jax.random.uniform(k3) < 0.33, jax.random.uniform(k3, (2,), minval=-1,
                                                                               maxval=1), aimed)

    def f(s, k):
        a = jax.vmap(act)(s.inner, jax.random.split(k, n))
        s = jax.vmap(env.step)(s, a)
        return s, s.pos

    s0 = jax.vmap(env.reset)(jax.random.split(jax.random.PRNGKey(seed), n))
    _, xs = jax.jit(lambda: jax.lax.scan(f, s0, jax.random.split(jax.random.PRNGKey(seed), T)))()
    return np.concatenate([np.asarray(s0.pos)[None], np.asarray(xs)], 0)  # [T+1, n, 2]


@pytest.mark.parametrize("layout", sorted(LAYOUTS))
def test_maze_random_rollouts_never_cross_walls(layout):
    env = PointMaze(layout)
    xy = _maze_rollout(env)
    p, q = xy[:-1].reshape(-1, 2), xy[1:].reshape(-1, 2)
    assert not _crosses(p, q, env.segments).any()
    W, H = env.size
    assert (xy > 0).all() and (xy[..., 0] < W).all() and (xy[..., 1] < H).all()
    steps = np.linalg.norm(q - p, axis=-1)
    assert steps.max() <= 0.95 + 1e-5 and (steps < 0.9).mean() > 0.05  # walls did block
    if layout == "square_bottleneck":  # some rollouts got through the gap, fairly
        assert (xy[-1, :, 1] > 4.5).any()
        up = xy[1:, :, 1] > 4.5
        cross = up != (xy[:-1, :, 1] > 4.5)
        (x0, y0), (x1, y1) = xy[:-1][cross].T.astype(np.float64), xy[1:][cross].T
        xc = x0 + (4.5 - y0) / (y1 - y0) * (x1 - x0)  # where the step crosses y = 4.5
        assert cross.sum() > 5 and ((xc > 2) & (xc < 3)).all()


def test_maze_throws_at_wall_ends_and_corners():
    env = PointMaze("four_rooms")  # has T-junctions, a crossing and gap ends
    ends = np.unique(env.segments.reshape(-1, 2), axis=0)
    th = np.linspace(0, 2 * np.pi, 48, endpoint=False)  # includes moves along the walls
    r = np.array([0.5, 0.05, 0.0015, 0.0005])
    c, th, r, dth = [x.ravel() for x in np.meshgrid(np.arange(len(ends)), th, r,
                                                     [-1e-3, 0, 1e-3], indexing="ij")]
    cen = ends[c]
    p = (cen + r[:, None] * np.stack([np.cos(th), np.sin(th)], 1)).astype(np.float32)
    d = cen - p
    d = np.stack([np.cos(dth) * d[:, 0] - np.sin(dth) * d[:, 1],
                  np.sin(dth) * d[:, 0] + np.cos(dth) * d[:, 1]], 1)
    a = d / np.linalg.norm(d, axis=1, keepdims=True)  # full-length throw through the end
    start = jax.vmap(lambda x: env.reset(jax.random.PRNGKey(0)).replace(inner=x))(jnp.asarray(p))
    q = np.asarray(jax.jit(jax.vmap(env.step))(start, jnp.asarray(a, jnp.float32)).pos)
    ok = ~_crosses(p, p, env.segments).any(1)  # start points not on a wall
    assert ok.mean() > 0.8
    assert not _crosses(p[ok], q[ok], env.segments).any()


def test_maze_wall_stops_move_just_before_it():
    env = PointMaze("square_bottleneck")
    step = jax.jit(env.step)
    s = env.reset(jax.random.PRNGKey(0)).replace(inner=jnp.array([5.0, 4.0]))
    s = step(s, jnp.array([0.0, 1.0]))
    assert 4.49 < float(s.pos[1]) < 4.5 and float(s.pos[0]) == 5.0
    s2 = step(s, jnp.array([0.0, 1.0]))  # pressing on: stays put
    np.testing.assert_allclose(np.asarray(s2.pos), np.asarray(s.pos), atol=1e-6)
    s3 = step(s2, jnp.array([-1.0, 0.0]))  # sliding along the wall is free
    assert abs(float(s3.pos[0]) - 4.05) < 1e-5
    s4 = step(s, jnp.array([0.0, -1.0]))  # moving away is free
    assert abs(float(s4.pos[1]) - (float(s.pos[1]) - 0.95)) < 1e-5
    s0 = env.reset(jax.random.PRNGKey(0))
    for a, want in [([0.6, 0.8], [0.57, 0.76]), ([1, 1], [0.95 / 2**0.5] * 2),  # norm clip
                    ([-3, 0], [-0.95, 0])]:  # action clip
        got = np.asarray(step(s0, jnp.array(a, jnp.float32)).pos) - [5, 2]
        np.testing.assert_allclose(got, want, atol=1e-5)


def _scripted(env, waypoints, T=50):
    s = env.reset(jax.random.PRNGKey(0))
    step = jax.jit(env.step)
    path, w = [np.asarray(s.pos)], 0
    for _ in range(T):
        p = np.asarray(s.pos)
        if np.linalg.norm(waypoints[w] - p) < 0.05 and w < len(waypoints) - 1:
            w += 1
        s = step(s, jnp.asarray(np.clip((waypoints[w] - p) / 0.95, -1, 1)))
        path.append(np.asarray(s.pos))
    return np.array(path)


def test_maze_gap_is_passable_and_only_the_gap():
    env = make_base_env("point_maze")
    assert env.default_episode_length == 50 and (env.start == [5, 2]).all()
    through = _scripted(env, np.array([[2.5, 2.0], [2.5, 8.0]]))
    assert through[-1, 1] > 7.5 and not metrics.in_lower_room(through[-1])
    blocked = _scripted(env, np.array([[5.0, 8.0]]))
    assert blocked[:, 1].max() < 4.5 and blocked[-1, 1] > 4.49
    assert float(metrics.frac_outside_start_room(np.stack([through[-1], blocked[-1]]))) == 0.5


# ---------------------------------------------------------------- grid world
def test_grid_action_mapping():
    acts = [(0, 0), (0.4, -0.49), (0.6, 0.1), (-0.6, 0.1), (0.1, 0.7), (0.2, -0.9), (0.7, 0.7),
            (-2.0, 0.0), (0.5, 0.0), (0.3, -0.5)]
    want = [0, 0, 4, 3, 1, 2, 4, 3, 4, 2]  # stay, up, down, left, right = 0..4
    got = jax.vmap(action_to_move)(jnp.asarray(acts, jnp.float32))
    assert np.asarray(got).tolist() == want


def test_grid_walls_block_and_moves():
    env = GridWorld("four_rooms")
    step = jax.jit(env.step)
    R, L, U, D, S = [jnp.array(a, jnp.float32) for a in ([1, 0], [-1, 0], [0, 1], [0, -1], [0, 0])]
    s = env.reset(jax.random.PRNGKey(0))
    assert np.asarray(s.pos).tolist() == [2, 1]
    for a, want in [(D, [2, 1]), (L, [1, 1]), (L, [1, 1]), (U, [1, 2]), (S, [1, 2]), (R, [2, 2])]:
        s = step(s, a)
        assert np.asarray(s.pos).tolist() == want
    at = lambda x, y: env._state(jnp.array([x, y], jnp.int32))  # noqa: E731
    assert np.asarray(step(at(5, 1), R).pos).tolist() == [5, 1]  # inner wall at x=6
    assert np.asarray(step(at(5, 2), R).pos).tolist() == [6, 2]  # hallway
    assert np.asarray(step(at(2, 5), U).pos).tolist() == [2, 6]  # hallway up
    assert np.asarray(step(at(3, 5), U).pos).tolist() == [3, 5]  # wall above
    # random walk: never on a wall, every step a unit move or a stay
    keys = jax.random.split(jax.random.PRNGKey(1), 300)
    acts = jax.random.uniform(jax.random.PRNGKey(2), (300, 16, 2), minval=-1, maxval=1)
    s0 = jax.vmap(env.reset)(jax.random.split(keys[0], 16))
    _, xs = jax.lax.scan(lambda s, a: (lambda n: (n, n.pos))(jax.vmap(env.step)(s, a)), s0, acts)
    xy = np.concatenate([np.asarray(s0.pos)[None], np.asarray(xs)]).astype(int)
    assert not env.walls[xy[..., 1], xy[..., 0]].any()
    assert set(np.abs(np.diff(xy, axis=0)).sum(-1).ravel()) == {0, 1}
    assert metrics.unique_cells(xy.reshape(-1, 2)) > 20


def test_grid_obs():
    env = GridWorld("open")
    s = env.reset(jax.random.PRNGKey(0))
    np.testing.assert_allclose(np.asarray(s.obs), [0.0, 0.0], atol=1e-7)  # centre (5, 5) of 11x11
    corner = env._state(jnp.array([1, 9], jnp.int32))
    np.testing.assert_allclose(np.asarray(corner.obs), [-0.8, 0.8], atol=1e-6)
    oh = GridWorld("open", onehot=True)
    o = np.asarray(oh._state(jnp.array([1, 9], jnp.int32)).obs)
    assert oh.observation_size == 121 and o.sum() == 1 and o[9 * 11 + 1] == 1


# ---------------------------------------------------------------- coverage
def test_unique_cells_hand_built():
    xy = np.array([[0.5, 0.5], [0.7, 0.2], [1.5, 0.5], [9.99, 9.99], [-0.1, 0.3], [1.0, 0.0]])
    assert int(metrics.unique_cells(xy)) == 4  # (0,0) (1,0) (9,9) (-1,0)
    valid = np.array([1, 1, 0, 1, 1, 0], bool)
    assert int(metrics.unique_cells(xy, valid=valid)) == 3
    assert int(metrics.unique_cells(xy, cell=2.0)) == 3  # (0,0) (4,4) (-1,0)
    assert int(jax.jit(metrics.grid_cells)(xy.reshape(2, 3, 2), valid.reshape(2, 3))) == 3
    assert int(metrics.unique_cells(np.array([[3.2, 3.7]]), valid=np.array([False]))) == 0
    # a straight line over 10 cells, traced densely across skills and time
    line = np.stack([np.linspace(0, 9.9, 500), np.full(500, 4.2)], 1).reshape(5, 100, 2)
    assert int(metrics.unique_cells(line)) == 10
    # x cells: (0,0) and (0,9.99) are one x cell; y is ignored
    assert int(metrics.unique_x_cells(xy)) == 4  # x in [0,1), [1,2), [9,10), [-1,0)
    assert int(metrics.unique_x_cells(np.array([[0.5, 0.0], [0.6, 9.0], [0.7, -3.0]]))) == 1
    assert int(metrics.unique_x_cells(xy, valid=valid)) == 3


def test_skill_traces_and_plot(tmp_path):
    pos = np.arange(4 * 6 * 2, dtype=float).reshape(4, 6, 2)  # [T=4, n=6, 2]
    skill = np.array([0, 1, 2, 0, 1, 2])
    done = np.zeros((4, 6), bool)
    done[1, 3] = True
    tr = coverage.skill_traces(pos, skill, start=np.zeros((6, 2)), done=done)
    assert len(tr) == 3 and tr[0].shape == (2, 5, 2)
    np.testing.assert_array_equal(tr[0][0, 1:], pos[:, 0])
    assert np.isfinite(tr[0][1, :3]).all() and np.isnan(tr[0][1, 3:]).all()  # after done
    maze = PointMaze("square_bottleneck")
    grid = GridWorld("four_rooms")
    for layout, name in [(maze, "maze.png"), (grid, "grid.png"), (None, "x.png")]:
        coverage.plot_traces(tr, layout=layout, path=tmp_path / name)
        assert (tmp_path / name).stat().st_size > 1000


# ---------------------------------------------------------------- through make_env
@pytest.mark.parametrize("name", ALL)
def test_make_env_vec_autoreset(name):
    v = make_env(name, num_envs=8, episode_length=5)
    assert make_env(name).episode_length == (999 if name == "mountain_car" else 50)
    step = jax.jit(v.step)
    vs = v.reset(jax.random.PRNGKey(0))
    obs0 = np.asarray(vs.env.obs)
    key = jax.random.PRNGKey(1)
    for t in range(1, 12):
        key, ka, ks = jax.random.split(key, 3)
        a = jax.random.uniform(ka, (8, v.action_size), minval=-1, maxval=1)
        vs, out = step(vs, a, ks)
        assert not np.asarray(out.terminated).any()
        assert np.asarray(out.truncated).all() == (t % 5 == 0)
        assert out.next_obs.shape == (8, v.observation_size) and out.pos.shape == (8, 2)
        if t % 5 == 0:
            assert (np.asarray(out.ep_length) == 5).all() and (np.asarray(vs.t) == 0).all()
            assert not np.allclose(np.asarray(out.next_obs), np.asarray(vs.env.obs))
            if name == "mountain_car":
                p = np.asarray(vs.env.obs)
                assert (p[:, 1] == 0).all() and (p[:, 0] >= -0.6).all() and (p[:, 0] <= -0.4).all()
            else:  # fixed start
                np.testing.assert_array_equal(np.asarray(vs.env.obs), obs0)


def test_diayn_on_the_bottleneck_maze_learns_distinct_skills():
    """CI budget: the discriminator beats chance and evaluation reports coverage."""
    from jaxskills.train.trainer import Trainer
    from tests.conftest import tiny

    # the fill-up (7 iterations), then 3 intervals of 187 iterations
    cfg = tiny(env="maze_square_bottleneck", num_envs=16, num_skills=4, total_steps=9000, utd=0.25,
               batch_size=128, log_every=3000, hidden=(32, 32), disc_hidden=(32, 32), alpha=0.02)
    tr = Trainer(cfg)
    ts, _ = tr.fill(tr.init())
    for _ in range(tr.num_chunks):
        ts, m = tr.chunk(ts)
    assert float(m["disc_acc"]) > 0.25 + 0.15, m
    from jaxskills.envs.coverage import position_metrics

    ev = tr.evaluate(ts, metrics=position_metrics)
    assert float(np.mean(np.asarray(ev["disc_acc"]))) > 0.25 + 0.15, ev["disc_acc"]
    assert int(ev["coverage_cells"]) >= 4 and 0.0 <= float(ev["frac_outside_start_room"]) <= 1.0


# ---------------------------------------------------------------- Ant variants
def test_ant_variants_observe_x_y_and_never_terminate():
    """ant_xy_noterm is the seed paper's Ant with METRA's Ant's two differences: the torso's x-y at
    the head of the observation (the rest as Ant's), and no end when the torso leaves the healthy
    height (a torso 3 m up ends Ant's episode, not this one's)."""
    def first_step(name):
        env = make_base_env(name, "generalized")

        def f(key):
            s = env.reset(key)
            lifted = s.replace(inner=s.inner.replace(q=s.inner.q.at[2].set(3.0)))
            return s.obs, s.inner.q[:2], env.step(lifted, jnp.zeros(env.action_size)).terminated

        return jax.tree.map(np.asarray, jax.jit(f)(jax.random.PRNGKey(0)))

    obs, _, ended = first_step("ant")
    obs_xy, q_xy, ended_xy = first_step("ant_xy_noterm")
    assert obs_xy.shape[0] == obs.shape[0] + 2
    np.testing.assert_allclose(obs_xy[:2], q_xy)
    np.testing.assert_allclose(obs_xy[2:], obs, atol=1e-6)
    assert bool(ended) and not bool(ended_xy)
