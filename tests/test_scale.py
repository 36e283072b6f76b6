"""Many seeds in one compiled step (--num-seeds) and SPMD over several devices (--devices)."""
import dataclasses
import gzip
import json
import os
import subprocess
import sys
import textwrap

import jax
import numpy as np
import pytest

from tests.conftest import tiny
from jaxskills.train.loop import train

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
CFG = dict(num_envs=8, num_skills=4, total_steps=1600, log_every=400, batch_size=32, utd=0.25)


def test_num_seeds_equal_single_seed_runs(tmp_path):
    """Each vmapped seed's metrics and evaluation match a single-seed run with that seed."""
    _, _, rows, ev = train(tiny(num_seeds=2, seed=3, **CFG), str(tmp_path / "two"), quiet=True)
    assert ev["seeds"] == [3, 4] and len(ev["per_seed"]) == 2
    saved = [json.loads(l) for l in open(tmp_path / "two" / "metrics.jsonl")]
    assert saved[-1]["disc_loss_seeds"] == pytest.approx(rows[-1]["disc_loss_seeds"])
    for i, seed in enumerate((3, 4)):
        _, _, r1, e1 = train(tiny(seed=seed, **CFG), quiet=True)
        for key in ("disc_loss", "q_loss", "pi_loss", "disc_acc"):
            got = [r[key + "_seeds"][i] for r in rows]
            np.testing.assert_allclose(got, [r[key] for r in r1], rtol=2e-4, atol=1e-5, err_msg=key)
        # vmapped matmuls sum in another order (~1e-5 relative in the losses): after training,
        # a 30-step deterministic rollout drifts by up to ~1% of its return
        np.testing.assert_allclose(ev["per_seed"][i]["return"], e1["return"], rtol=2e-2, atol=1e-2)
    # the two seeds are different runs, and the top level of eval.json is seed index 0
    assert rows[-1]["q_loss_seeds"][0] != rows[-1]["q_loss_seeds"][1]
    assert ev["return"] == ev["per_seed"][0]["return"]


def test_seed_means_skip_seeds_without_an_episode_or_option_end():
    """--num-seeds: an interval's ep_return / fresh_* is the mean over the seeds that have one
    (NaN only if none has), a loss the mean over all; the per-seed lists keep the NaN."""
    from jaxskills.objectives.options import OptionObjective, OptionSpec
    from jaxskills.train.loop import NOT_LOSSES, _interval_metrics, _non_finite

    nan = float("nan")
    vic = OptionObjective(OptionSpec(4, prior="learned", duration="fixed", disc_input="s0_sf"), 3)
    nan_ok = NOT_LOSSES + vic.nan_metrics  # what the loop passes for VIC
    m = {"ep_return": np.array([nan, 2.0]), "fresh_acc": np.array([nan, nan]), "q_loss": np.array([1.0, 3.0]),
         "fresh_log_q": np.array([-1.0, nan]), "finite": np.array([True, True])}
    out, per = _interval_metrics(m, 2, nan_ok)
    assert out["ep_return"] == 2.0 and np.isnan(out["fresh_acc"]) and out["q_loss"] == 2.0 and out["finite"]
    assert out["fresh_log_q"] == -1.0 and np.isnan(per["ep_return_seeds"][0]) and per["ep_return_seeds"][1] == 2.0
    one, _ = _interval_metrics({k: v[:1] for k, v in m.items()}, 1)
    assert _non_finite(one, nan_ok) == ["the network parameters or the transitions collected"]
    assert _non_finite({**one, "q_loss": nan}, nan_ok) == ["q_loss"]
    assert OptionObjective(OptionSpec(4), 3).nan_metrics == ()  # DIAYN: no fresh_* metrics


def test_interleave_with_vmapped_seeds_trains_like_the_env_step_first():
    """--schedule interleave (physics substeps inside the update loop) under --num-seeds 2: each seed's
    interval metrics are those of the same seeds with the env stepped first (to float rounding)."""
    from jaxskills.train.trainer import Trainer

    rows = {}
    for inter in (False, True):  # U = 9 updates, 4 substeps: 2 updates beside each
        cfg = tiny(env="test_substep_point", utd=1.125, num_seeds=2, total_steps=400,
                   schedule="interleave" if inter else "overlap")
        tr = Trainer(cfg)
        assert tr.schedule == ("interleave" if inter else "overlap")
        _, _, rows[inter], _ = train(cfg, quiet=True, evaluate=False, trainer=tr)
    assert rows[True][-1]["updates"] > 0
    for key in ("disc_loss", "q_loss", "pi_loss", "ep_return"):
        a, b = rows[False][-1][key + "_seeds"], rows[True][-1][key + "_seeds"]
        assert a[0] != a[1], key  # two different seeds
        np.testing.assert_allclose(b, a, rtol=1e-3, atol=1e-4, err_msg=key)


def test_bad_scale_flags_fail_in_one_line():
    from jaxskills.train.config import validate

    for kw, msg in ((dict(num_seeds=0), "--num-seeds must be in [1, 1024]"),
                    (dict(devices=64), "--devices 64: only"),
                    (dict(num_seeds=2, skills_from="x"), "--num-seeds 2: finetune")):
        with pytest.raises(ValueError, match=msg.replace("[", r"\[").replace("]", r"\]")):
            validate(tiny(**kw))


SPMD = textwrap.dedent('''
    import json, sys
    import jax, numpy as np
    sys.path.insert(0, "tests")
    from conftest import tiny
    from jaxskills.train.trainer import Trainer
    out = {"devices": jax.local_device_count()}
    for name, d in (("1", 1), ("2", 2)):
        tr = Trainer(tiny(devices=d, num_envs=8, num_skills=4, total_steps=1200, log_every=400,
                          batch_size=32, utd=0.25))
        ts, _ = tr.train_fill(tr.init_state())
        f = tr.train_chunk
        hlo = f.lower(ts).compile().as_text()
        rows = []
        for _ in range(tr.num_chunks):
            ts, m = f(ts)
            rows.append({k: float(v) for k, v in m.items()})
        out[name] = {"rows": rows, "all_reduce": "all-reduce" in hlo,
                  "env_devices": len(ts.env.env.obs.sharding.device_set),
                  "param_devices": len(jax.tree.leaves(ts.sac.policy)[0].sharding.device_set)}
    print("RESULT" + json.dumps(out))
''')


def test_spmd_two_devices_matches_one():
    """--devices 2 on 2 host CPU devices: envs split, gradients all-reduced, same learning."""
    env = {**os.environ, "XLA_FLAGS": "--xla_force_host_platform_device_count=2", "JAX_PLATFORMS": "cpu"}
    r = subprocess.run([sys.executable, "-c", SPMD], cwd=ROOT, env=env, capture_output=True, text=True, timeout=600)
    line = [l for l in r.stdout.splitlines() if l.startswith("RESULT")]
    assert line, r.stderr[-3000:]
    out = json.loads(line[0][6:])
    assert out["devices"] == 2
    one, two = out["1"], out["2"]
    assert two["env_devices"] == 2 and two["param_devices"] == 2 and one["env_devices"] == 1
    assert two["all_reduce"]  # the gradients of the split batch are summed across devices
    for a, b in zip(one["rows"], two["rows"]):
        assert b["finite"] == 1.0
        for key in ("disc_loss", "q_loss", "pi_loss"):
            np.testing.assert_allclose(b[key], a[key], rtol=2e-3, atol=1e-4, err_msg=key)


def test_benchmark_sweep_writes_json_and_plot(tmp_path):
    """benchmarks.sweep (GPU scaling sweeps) runs end to end on a cheap env; an impossible point
    is recorded with its error instead of ending the sweep. --fast: each point as a `fast` run
    trains it (schedule auto), recorded in its row's config."""
    from benchmarks.sweep import main

    out = str(tmp_path / "sw")
    rows = main(["--axis", "num_envs", "--values", "2,4,0", "--env", "maze_open", "--backend", "generalized",
                 "--num-skills", "4", "--hidden", "16", "--batch-size", "32", "--steps-per-chunk", "400",
                 "--chunks", "1", "--fast", "--out", out])
    assert rows[1]["env_steps_per_sec"] > 0 and rows[1]["updates_per_sec"] > 0 and "error" in rows[2]
    c = rows[1]["config"]  # the schedule a `fast` run trains with (on the CPU: not interleaved)
    assert c.get("schedule", "auto" if c.get("overlap") and c.get("interleave") is None else None) == "auto"
    assert json.load(open(out + ".json"))[1]["swept"] == {"num_envs": 4}
    with open(str(tmp_path / "big.json"), "w") as f:  # --merge joins sweeps, sorted, measuring nothing
        json.dump([{**rows[1], "swept": {"num_envs": 64}}], f)
    both = main(["--axis", "num_envs", "--merge", f"{tmp_path / 'big.json'},{out}.json", "--out", out + "_all"])
    assert [r["swept"]["num_envs"] for r in both] == [0, 2, 4, 64] and os.path.getsize(out + "_all.png") > 1000
    assert os.path.getsize(out + ".png") > 1000


def test_hlo_kernel_count_finds_the_update_loop_and_the_discriminators_kernels(tmp_path):
    """benchmarks.hlo_kernels reads the compiled chunk: it finds the update loop (by its trip
    count), which holds the matmuls, and DIAYN's has more kernels than SAC alone's."""
    from benchmarks.hlo_kernels import main

    args = ["--env", "maze_open", "--backend", "generalized", "--num-envs", "32", "--num-skills", "4",
            "--hidden", "16", "--batch-size", "32", "--episode-length", "50", "--top", "1"]
    diayn = main(args + ["--json", str(tmp_path / "k.json"), "--dump", str(tmp_path / "k.hlo")])["loops"][0]
    sac = main(args + ["--algo", "sac"])["loops"][0]
    with open(tmp_path / "k.hlo", "rb") as f, gzip.open(tmp_path / "k.hlo.gz", "wb") as g:
        g.write(f.read())  # --hlo: the same numbers from a stored dump, without compiling
    assert main(args + ["--hlo", str(tmp_path / "k.hlo.gz"), "--path"])["loops"][0] == diayn
    assert main(args + ["--algo", "sac", "--hlo", str(tmp_path / "k.hlo")])["loops"][0] == diayn
    assert diayn["update_loop"] and sac["update_loop"] and diayn["trips"] == 32 // 4 - 1
    assert any(k.startswith(("dot", "custom-call", "fusion:kCustom", "fusion:kOutput")) for k in diayn["by_kind"])
    assert diayn["kernels"] > sac["kernels"] > 10
    assert 0 < diayn["critical_path"] < diayn["kernels"]  # the discriminator's chain runs beside SAC's
    assert json.load(open(tmp_path / "k.json"))["loops"][0]["kernels"] == diayn["kernels"]
    # unrolled ×2 (the GPU default): 7 updates after the first = 3 trips of 2 (+ 1 outside the loop)
    two = main(args + ["--unroll", "2"])["loops"][0]
    assert two["update_loop"] and two["trips"] == 3 and two["kernels_per_update"] == two["kernels"] / 2
    assert two["kernels"] > diayn["kernels"]


def test_critical_path_is_the_longest_chain_of_dependent_kernels():
    """benchmarks.hlo_kernels.path_of: two kernels side by side count once, a chain counts each,
    a nested loop its body's path × its trips, a conditional its longest branch."""
    from benchmarks.hlo_kernels import computations, path_of

    hlo = """HloModule m

%body (p: (s32[], f32[4])) -> (s32[], f32[4]) {
  %p = (s32[], f32[4]) parameter(0)
  %x = f32[4] get-tuple-element(%p), index=1
  %a = f32[4] fusion(%x), kind=kLoop, calls=%f
  %b = f32[4] fusion(%a), kind=kLoop, calls=%f
  %i = s32[] get-tuple-element(%p), index=0
  ROOT %t = (s32[], f32[4]) tuple(%i, %b)
}

%br1 (q: f32[4]) -> f32[4] {
  %q = f32[4] parameter(0)
  ROOT %c = f32[4] fusion(%q), kind=kLoop, calls=%f
}

%br2 (q: f32[4]) -> f32[4] {
  %q = f32[4] parameter(0)
  %c = f32[4] fusion(%q), kind=kLoop, calls=%f
  %d = f32[4] fusion(%c), kind=kLoop, calls=%f
  ROOT %e = f32[4] fusion(%d), kind=kLoop, calls=%f
}

ENTRY %main (x: f32[4], k: pred[]) -> f32[4] {
  %x = f32[4] parameter(0)
  %k = pred[] parameter(1)
  %u = f32[4] fusion(%x), kind=kLoop, calls=%f, metadata={op_name="jit(f)/exp"}
  %v = f32[4] fusion(%x), kind=kLoop, calls=%f
  %w = f32[4] fusion(%u, %v), kind=kLoop, calls=%f, metadata={op_name="jit(f)/add"}
  %z = s32[] constant(0)
  %tp = (s32[], f32[4]) tuple(%z, %w)
  %l = (s32[], f32[4]) while(%tp), condition=%cond, body=%body, backend_config={"known_trip_count":{"n":"3"}}
  %y = f32[4] get-tuple-element(%l), index=1
  ROOT %r = f32[4] conditional(%k, %y, %y), true_computation=%br1, false_computation=%br2
}
"""
    comps = computations(hlo)
    assert path_of(comps, "body")[0] == 2 and path_of(comps, "br2")[0] == 3
    n, chain = path_of(comps, "main")
    assert n == 2 + 2 * 3 + 3  # u (or v) -> w, the loop 3 x 2, the longer branch
    assert [(op, w) for _, op, w, _ in chain] == [("fusion", 1), ("fusion", 1), ("while", 6), ("conditional", 3)]
    assert chain[0][3] in ("exp", "") and chain[1][3] == "add"


def test_update_knobs_carry_every_update_flag_to_measure_and_the_trainer():
    """benchmarks.common.update_knobs maps every flag of add_update_args to a keyword of
    steps_per_sec.measure (a new flag the scripts would silently drop fails here); `trainer`
    builds a Trainer with them."""
    import argparse

    from benchmarks.common import add_update_args, trainer, update_knobs

    p = argparse.ArgumentParser()
    add_update_args(p)
    a = p.parse_args(["--sac-pass", "one", "--flat-params", "--unroll", "3", "--schedule", "interleave"])
    k = update_knobs(a)
    assert set(k) == set(vars(a))
    assert k == dict(sac_pass="one", flat_params=True, unroll=3, schedule="interleave")
    tr = trainer(tiny(env="test_substep_point", utd=1.125), **k)
    assert tr.sac.flat and tr.update_unroll == 3 and tr.schedule == "interleave"
    assert type(tr.sac).__name__ == "OnePassSAC" and type(trainer(tiny(env="test_substep_point")).sac).__name__ == "SAC"
    assert p.parse_args([]).schedule is None and p.parse_args([]).sac_pass == "separate"


def test_adam_layouts_benchmark_counts_both_layouts():
    """benchmarks.adam_layouts times and counts the per-leaf and the flat optimiser layouts."""
    from benchmarks.adam_layouts import main

    rows = {r["layout"]: r for r in main(["--hidden", "16", "--batch-size", "8", "--steps", "5"])["rows"]}
    assert set(rows) == {"tree", "flat"}
    assert all(r["kernels_per_step"] > 0 and r["us_per_step"] > 0 for r in rows.values())


def test_sac_layouts_benchmark_times_every_part_of_both_layouts():
    """benchmarks.sac_layouts times each part of the real SAC update in both layouts, and its flat
    row really ran the flat layout (the policy is one parameter vector)."""
    from benchmarks import sac_layouts

    out = sac_layouts.main(["--hidden", "8", "--batch-size", "4", "--obs", "5", "--act", "2", "--steps", "2"])
    rows = {r["layout"]: r for r in out["rows"]}
    assert set(rows) == {"per_leaf", "flat"}
    parts = {"whole", "critic", "actor", "both_grads", "adam"}
    assert all(all(r[k] > 0 for k in parts) for r in rows.values())
    assert rows["flat"]["policy_arrays"] == 1 and rows["per_leaf"]["policy_arrays"] > 1
    with pytest.raises(SystemExit):
        sac_layouts.main(["--steps", "0"])


def test_num_seeds_run_stops_and_resumes_exactly(tmp_path):
    """A --num-seeds run stopped after one interval and resumed from its (stacked) checkpoint
    ends with the same per-seed metrics as the uninterrupted run."""
    from jaxskills.train.logging import TIMING_KEYS
    from jaxskills.train.rundir import read_metrics

    cfg = tiny(num_seeds=2, **CFG)
    train(cfg, str(tmp_path / "full"), quiet=True, evaluate=False)
    train(cfg, str(tmp_path / "cut"), quiet=True, evaluate=False, stop_after_chunks=1)
    train(cfg, str(tmp_path / "cut"), resume=True, quiet=True, evaluate=False)
    strip = lambda d: [{k: v for k, v in r.items() if k not in TIMING_KEYS} for r in read_metrics(d)]
    assert len(strip(tmp_path / "cut")) == 4 and strip(tmp_path / "cut") == strip(tmp_path / "full")


def test_peers_writes_ours_before_any_peer_runs(tmp_path):
    """benchmarks.peers saves its JSON after each result (a run cut by a time limit keeps what it
    measured); a peer that can't run is recorded with its error."""
    from benchmarks import peers

    path = str(tmp_path / "p.json")
    calls = []

    def failing(a, h):
        calls.append(json.load(open(path)))  # the file already holds ours when a peer starts
        raise RuntimeError("not installed here")

    peers.PEERS["fake"] = failing
    try:
        out = peers.main(["--env", "maze_open", "--backend", "generalized", "--num-envs", "8", "--num-skills", "4",
                          "--hidden", "16", "--batch-size", "32", "--episode-length", "50", "--iters-per-chunk", "20",
                          "--peers", "fake", "--json", path])
    finally:
        peers.PEERS.pop("fake")
    assert calls and calls[0]["ours"]["env_steps_per_sec"] > 0 and calls[0]["peers"] == {}
    saved = json.load(open(path))
    assert "not installed here" in saved["peers"]["fake"]["error"] and saved == json.loads(json.dumps(out))


def test_peers_own_flags_run_each_peer_under_the_users_xla_flags(monkeypatch, capsys):
    """--peer-flags own: a peer's process gets XLA_FLAGS as this process started (without the
    defaults jaxskills.cli_setup() adds) and JAXSKILLS_XLA_DEFAULTS=0; brax's SAC then runs in a child
    `benchmarks.peers --only-peer brax_sac` (no --json: the parent writes the file), which skips ours."""
    import argparse
    import sys
    from benchmarks import peers
    from jaxskills import xla

    for k, v in (("XLA_FLAGS", "--xla_cpu_multi_thread_eigen=false"), ("JAXSKILLS_USER_XLA_FLAGS", ""),
                 ("JAXSKILLS_XLA_DEFAULTS", "")):
        monkeypatch.setenv(k, v)  # (restored after the test)
    monkeypatch.delenv("JAXSKILLS_USER_XLA_FLAGS")
    monkeypatch.delenv("JAXSKILLS_XLA_DEFAULTS")
    xla.set_defaults()  # as the benchmark's command line does first

    probe = [sys.executable, "-c", "import json, os; print(json.dumps({'env_steps_per_sec': 1.0, "
             "'f': os.environ.get('XLA_FLAGS', ''), 'd': os.environ.get('JAXSKILLS_XLA_DEFAULTS')}))"]
    own = peers._run_runner("probe", None, [], argparse.Namespace(peer_flags="own"), cmd=probe)
    assert own["f"] == "--xla_cpu_multi_thread_eigen=false" == xla.user_flags()
    assert own["d"] == "0" and own["xla_flags"] == own["f"]
    ours = peers._run_runner("probe", None, [], argparse.Namespace(peer_flags="ours"), cmd=probe)
    assert "command_buffer_scheduling_mode=CONCURRENT" in ours["f"] and ours["d"] is None

    seen = []
    monkeypatch.setattr(peers, "_run_runner", lambda *x, **k: seen.append(k["cmd"]) or {"env_steps_per_sec": 2.0})
    argv = ["--num-envs", "8", "--json", "p.json", "--peer-flags", "own"]
    peers.brax_sac(peers.parse_args(argv), (16,))
    assert seen[0][1:3] == ["-m", "benchmarks.peers"] and "--json" not in seen[0] and "p.json" not in seen[0]
    assert seen[0][-2:] == ["--only-peer", "brax_sac"] and "--peer-flags" in seen[0]

    monkeypatch.setitem(peers.PEERS, "fake", lambda a, h: {"env_steps_per_sec": 3.0, "hidden": list(h)})
    r = peers.main(["--hidden", "16,8", "--only-peer", "fake"])  # no ours: returns at once
    line = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert r == line and line["hidden"] == [16, 8] and "xla_flags" in line


VALOR_SEEDS_INIT = textwrap.dedent('''
    import jax, numpy as np
    from jaxskills.train.config import make_config, resolve_auto
    from jaxskills.train.trainer import Trainer
    cfg = resolve_auto(make_config("demo", env="maze_square_bottleneck", algo="valor", num_skills=4, num_envs=4,
                                   batch_size=32, buffer_size=1000, min_replay=40, log_every=80, hidden=(16, 16),
                                   disc_hidden=(16, 16), episode_length=40, seed=5, num_seeds=2))
    tr = Trainer(cfg)
    ts = jax.block_until_ready(tr.init_state())
    for i, seed in enumerate(tr.seeds):  # each seed's state is a lone run's
        for a, b in zip(jax.tree.leaves(tr.seed_state(ts, i)), jax.tree.leaves(tr.init(seed))):
            np.testing.assert_array_equal(np.asarray(a), np.asarray(b))
    # what the report and transfer restore a --num-seeds checkpoint against: the same shapes
    shapes = lambda t: [(x.shape, x.dtype) for x in jax.tree.leaves(t)]
    assert shapes(tr.state_template()) == shapes(ts)
    print("INIT_OK")
''')


def test_valor_num_seeds_init_does_not_hang_on_the_cpu():
    """--algo valor --num-seeds 2 on the CPU: jit(vmap(init)) batched the LSTM decoder's orthogonal
    initialisers' QRs (8 independent batched LAPACK QRs of 64×64), which hangs jaxlib 0.10.2's CPU
    runtime forever (every thread idle); `init_seeds` initialises the seeds one by one. A hang fails
    here by the subprocess timeout instead of blocking the suite."""
    env = {**os.environ, "JAX_PLATFORMS": "cpu"}
    try:
        r = subprocess.run([sys.executable, "-c", VALOR_SEEDS_INIT], cwd=ROOT, env=env, capture_output=True,
                           text=True, timeout=180)
    except subprocess.TimeoutExpired:
        pytest.fail("init_state() of --algo valor --num-seeds 2 hung (> 180 s)")
    assert "INIT_OK" in r.stdout, r.stderr[-3000:]


def test_benchmark_steps_per_sec_times_the_program_past_the_fill_and_its_variants():
    """steps_per_sec times the training chunk after the buffer's fill-up; --variants A/Bs the
    layouts in one process, each row saying what ran."""
    from benchmarks.steps_per_sec import main

    args = ["--env", "maze_open", "--backend", "generalized", "--num-envs", "4", "--batch-size", "32",
            "--hidden", "16", "--num-skills", "4", "--iters-per-chunk", "20", "--chunks", "1", "--utd", "0.25"]
    r = main(args + ["--schedule", "overlap"])
    assert r["env_steps_per_sec"] > 0 and r["updates_per_sec"] > 0 and r["finite"]
    assert r["config"]["schedule"] == "overlap"
    rows = main(args + ["--variants", "separate,one_pass+flat"])["variants"]
    assert rows["separate"]["sac_pass"] == "separate"
    assert rows["one_pass+flat"]["sac_pass"] == "one" and rows["one_pass+flat"]["config"]["flat_params"]


SAVE_ON_TWO = textwrap.dedent('''
    import sys
    sys.path.insert(0, "tests")
    from conftest import tiny
    from jaxskills.train.loop import train
    train(tiny(devices=2, num_envs=8, num_skills=4, total_steps=400, log_every=200, batch_size=32),
          sys.argv[1], quiet=True, evaluate=False)
''')


def test_a_checkpoint_saved_on_other_devices_restores_read_only_here(tmp_path):
    """A run trained on another machine (the GPU; here 2 host devices, envs split across them)
    is read on this one (1 CPU device) by the report and the study's analysis: its arrays come
    back on this machine's device, not on the devices it was saved from (orbax: "Topology
    mismatch"), and its --devices 2 does not refuse the reader ("only 1 local devices")."""
    from jaxskills.analysis.report import load_run
    from jaxskills.train.checkpoint import restore_read_only
    from jaxskills.train.rundir import load_config
    from jaxskills.train.trainer import Trainer
    from jaxskills.train.transfer import load_skills

    run = str(tmp_path / "two")
    env = {**os.environ, "XLA_FLAGS": "--xla_force_host_platform_device_count=2", "JAX_PLATFORMS": "cpu"}
    r = subprocess.run([sys.executable, "-c", SAVE_ON_TWO, run], cwd=ROOT, env=env, capture_output=True,
                       text=True, timeout=600)
    assert r.returncode == 0, r.stderr[-3000:]
    tr = Trainer(dataclasses.replace(load_config(run), devices=1))
    got = restore_read_only(os.path.join(run, "checkpoints"), tr.state_template(), log=print)
    assert got is not None
    for leaf in (jax.tree.leaves(got[1].sac.policy)[0], got[1].env.env.obs):
        assert leaf.sharding.device_set == {jax.devices()[0]}
    cfg, _, step, st, notes = load_run(run, log=lambda m: None)  # the report's loader
    assert cfg.devices == 2 and step == got[0] and not notes
    assert jax.tree.leaves(st.sac.policy)[0].sharding.device_set == {jax.devices()[0]}
    assert load_skills(run)[2] == step  # finetune's and the controller's
