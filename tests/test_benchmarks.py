"""benchmarks.run: the one entry point of the benchmark suites."""
import json
import os
import subprocess
import sys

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

    assert set(SUITES) == {"smoke", "peers", "seeds", "sweep", "run-10m", "kernels"}
    for name, fn in SUITES.items():
        for tiny in (False, True):
            steps = fn("DIR", tiny)
            assert steps and all(len(argv) > 1 and 0 < limit <= 600 for _, argv, limit in steps), name
        assert sum(limit for _, _, limit in fn("DIR", False)) <= 600, name  # one 10-minute GPU job


def test_steps_per_sec_variants_are_config_fields():
    import dataclasses

    from benchmarks.steps_per_sec import VARIANTS, bench_config, variant_fields, with_fields
    from jaxskills.train.config import Config

    names = {f.name for f in dataclasses.fields(Config)}
    cfg = bench_config("maze_open", num_envs=8, num_skills=4, batch_size=32, hidden=(16,))
    for v in VARIANTS:
        c = with_fields(cfg, variant_fields(v))
        assert set(dataclasses.asdict(c)) == names
    assert with_fields(cfg, variant_fields("one_pass+flat")).sac_pass == "one"
