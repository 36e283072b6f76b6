"""benchmarks.run: the one entry point of the benchmark suites."""
import json
import os
import subprocess
import sys

import pytest

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def test_smoke_suite_runs_tiny_on_the_cpu_and_writes_its_log(tmp_path):
    out = tmp_path / "smoke"
    r = subprocess.run([sys.executable, "-m", "benchmarks.run", "--suite", "smoke", "--tiny", "--out", str(out)],
                       capture_output=True, text=True, cwd=ROOT, timeout=600,
                       env={**os.environ, "PYTHONPATH": ROOT})
    assert r.returncode == 0, r.stdout + r.stderr
    s = json.load(open(out / "suite.json"))
    assert s["suite"] == "smoke" and s["tiny"] and [x["rc"] for x in s["steps"]] == [0]
    log = open(s["steps"][0]["log"]).read()
    assert log.startswith("### python -m experiments.run") and "done: results in" in log
    assert os.path.exists(out / "smoke_diayn" / "eval.json")


def test_every_suite_lists_its_steps():
    from benchmarks.run import SUITES

    assert set(SUITES) == {"smoke", "peers", "seeds", "sweep", "run-10m", "kernels", "objectives"}
    for name, fn in SUITES.items():
        for tiny in (False, True):
            steps = fn("DIR", tiny)
            assert steps and all(len(argv) > 1 and 0 < limit <= 600 for _, argv, limit in steps), name
        assert sum(limit for _, _, limit in fn("DIR", False)) <= 600, name  # one 10-minute GPU job


def test_objectives_benchmark_runs_tiny_and_returns_a_row_per_objective_with_its_ratio_to_diayn(capsys):
    from benchmarks.objectives import main, parse_algos

    r = main(["--env", "maze_open", "--backend", "generalized", "--num-envs", "8", "--batch-size", "32",
              "--utd", "0.25", "--hidden", "16,16", "--episode-length", "50", "--num-skills", "4",
              "--iters-per-chunk", "5", "--chunks", "1", "--algos", "diayn,dads"])
    # two objectives keep it small (each compiles its program); the ratios are to the first
    assert list(r["objectives"]) == ["diayn", "dads"] and r["baseline"] == "diayn"
    assert r["ratio_to_baseline"]["diayn"] == 1.0
    for algo, row in r["objectives"].items():
        assert row["algo"] == algo and row["env_steps_per_sec"] > 0 and row["finite"], row
        assert r["ratio_to_baseline"][algo] > 0
    assert "| dads |" in capsys.readouterr().out
    with pytest.raises(ValueError, match="^--algos: unknown or not a skill objective: sac, nope; choose from"):
        parse_algos("diayn,sac,nope")


def test_steps_per_sec_variants_are_config_fields_and_the_sac_pass():
    import dataclasses

    from benchmarks.sac_one_pass import SAC_PASSES
    from benchmarks.steps_per_sec import VARIANTS, bench_config, variant_fields, with_fields
    from jaxskills.train.config import Config

    names = {f.name for f in dataclasses.fields(Config)}
    cfg = bench_config("maze_open", num_envs=8, num_skills=4, batch_size=32, hidden=(16,))
    for v in VARIANTS:
        fields = variant_fields(v)
        assert fields.pop("sac_pass", "separate") in SAC_PASSES, v
        c = with_fields(cfg, fields)
        assert set(dataclasses.asdict(c)) == names
    assert variant_fields("one_pass+flat") == {"sac_pass": "one", "flat_params": True}


def test_one_pass_sac_update_equals_the_trainers():
    """benchmarks/sac_one_pass.py's update (one forward/backward pass over a 6-member critic
    ensemble) = SAC's loss-by-loss update: the same parameters after one step, to float rounding."""
    import jax
    import jax.numpy as jnp
    import numpy as np

    from benchmarks.sac_one_pass import OnePassSAC, one_pass
    from jaxskills.rl.sac import SAC, Batch, SACConfig

    B, obs, act = 16, 5, 2
    sac = SAC(SACConfig(hidden=(16, 16), auto_alpha=True, tau=0.1), obs, act)
    joint = one_pass(sac)
    assert isinstance(joint, OnePassSAC) and joint.opt is sac.opt
    st = sac.init(jax.random.PRNGKey(0))
    st = st.replace(q_target=jax.tree.map(lambda x: 0.5 * x + 0.01, st.q))  # target ≠ online
    k = jax.random.split(jax.random.PRNGKey(1), 4)
    b = Batch(jax.random.normal(k[0], (B, obs)), jnp.tanh(jax.random.normal(k[1], (B, act))),
              jax.random.normal(k[2], (B,)), (jnp.arange(B) % 3 != 0).astype(jnp.float32),
              jax.random.normal(k[3], (B, obs)))
    (want, m_want), (got, m_got) = (jax.jit(s.update)(st, b, jax.random.PRNGKey(7)) for s in (sac, joint))
    assert not np.allclose(jax.tree.leaves(want.q)[0], jax.tree.leaves(st.q)[0])  # it stepped
    for a, c in zip(jax.tree.leaves((got, m_got)), jax.tree.leaves((want, m_want))):
        np.testing.assert_allclose(a, c, rtol=2e-5, atol=2e-6)


def test_one_pass_with_flat_parameters_trains_like_the_trainer_over_a_chunk():
    """The one pass inside the fused trainer step, with flat parameters and 2 vmapped seeds,
    ends a chunk with the networks of the trainer's own per-leaf, loss-by-loss step (to float
    tolerance): what `--sac-pass one` and the `one_pass` variant time is the same training."""
    import dataclasses

    import jax
    import jax.numpy as jnp
    import numpy as np

    from benchmarks.common import trainer
    from tests.conftest import tiny

    cfg = tiny(env="test_point_goal", num_seeds=2)
    out = {}
    for one in (True, False):
        tr = trainer(dataclasses.replace(cfg, flat_params=one), sac_pass="one" if one else "separate")
        ts, _ = tr.train_fill(tr.init_state())
        ts, m = tr.train_chunk(ts)
        assert bool(jnp.all(m["finite"])) and float(m["updates"][0]) > 0
        out[one] = (jax.vmap(tr.sac.pi)(ts.sac.policy), jax.vmap(tr.sac.qp)(ts.sac.q))
    assert jax.tree.structure(out[True]) == jax.tree.structure(out[False])
    for a, c in zip(jax.tree.leaves(out[True]), jax.tree.leaves(out[False])):
        np.testing.assert_allclose(a, c, rtol=1e-3, atol=1e-4)
    assert not np.allclose(jax.tree.leaves(out[True][1])[0][0], jax.tree.leaves(out[True][1])[0][1])  # seeds differ
