"""Config's fields carry their own help text, which `--help` shows; config.py reads in 100 columns."""
import dataclasses
import os

from jaxskills.train.config import Config


def test_every_config_field_has_help_and_the_cli_shows_it():
    from experiments.common import build_parser

    missing = [f.name for f in dataclasses.fields(Config) if not f.metadata.get("help")]
    assert not missing, missing
    p = build_parser(Config(), "x")
    helps = {}
    for a in p._actions:
        helps.setdefault(a.dest, a.help)
    for f in dataclasses.fields(Config):
        # (--algo's help also lists the registered algorithms after the field's own text)
        assert helps[f.name].startswith(f.metadata["help"].replace("%", "%%")), f.name
    p.format_help()  # every help string formats (a lone % would raise here)


def test_config_source_lines_fit_100_columns():
    path = os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), "jaxskills", "train", "config.py")
    long = [i + 1 for i, line in enumerate(open(path, encoding="utf-8").read().splitlines()) if len(line) > 100]
    assert not long, long


def test_a_checkpoint_with_retired_config_fields_restores(tmp_path):
    """A checkpoint whose metadata holds the retired overlap / interleave fields restores under
    the config that names their schedule; another schedule is still refused."""
    import jax.numpy as jnp

    from jaxskills.train.checkpoint import Checkpointer
    from jaxskills.train.config import config_dict
    from tests.conftest import tiny

    new = config_dict(tiny(schedule="overlap"))
    old = {k: v for k, v in new.items() if k != "schedule"}
    old.update(overlap=True, interleave=False)
    ck = Checkpointer(str(tmp_path / "c"), log=lambda m: None)
    state = {"w": jnp.arange(3.0)}
    ck.save(8, state, old)
    assert ck.restore_latest(state, new)[0] == 8
    ck.close()
    ck = Checkpointer(str(tmp_path / "c"), log=lambda m: None)
    assert ck.restore_latest(state, {**new, "schedule": "serial"}) is None
    ck.close()


def test_a_read_only_checkpointer_falls_back_without_touching_the_run(tmp_path):
    """read_only (the report, finetuning): an unusable newest checkpoint and a save cut short are
    passed over and left where they are; the previous good one is restored."""
    import shutil

    import jax.numpy as jnp

    from jaxskills.train.checkpoint import MANIFEST, Checkpointer

    d, cfg = str(tmp_path / "c"), {"lr": 1.0}
    ck = Checkpointer(d, log=lambda m: None)
    for step in (1, 2):
        ck.save(step, {"w": jnp.full(3, float(step))}, cfg)
    ck.close()
    files = [os.path.join(r, f) for r, _, fs in os.walk(os.path.join(d, "2")) for f in fs if f != MANIFEST]
    big = max(files, key=os.path.getsize)
    with open(big, "r+b") as f:  # cut short: its files no longer match what was written
        f.truncate(os.path.getsize(big) // 2)
    shutil.copytree(os.path.join(d, "1"), os.path.join(d, "3.orbax-checkpoint-tmp-1"))
    before = sorted(os.listdir(d))
    logs = []
    ck = Checkpointer(d, log=logs.append, read_only=True)
    step, st, _ = ck.restore_latest({"w": jnp.zeros(3)}, None)
    ck.close()
    assert step == 1 and float(st["w"][0]) == 1.0 and any("unusable" in m for m in logs), logs
    assert sorted(os.listdir(d)) == before and not os.path.exists(d + "_unusable")


def test_a_config_json_with_retired_fields_is_migrated_once(tmp_path, monkeypatch):
    """load_config on a run dir whose config.json names retired fields (overlap / interleave,
    sac_pass) reads today's Config, rewrites config.json in today's fields and notes the change
    in run_info.json (its sessions kept); a second load changes nothing. A run dir it can't
    write (a read-only copy) is read the same, in memory."""
    import json

    from jaxskills.train.config import config_dict

    from jaxskills.train.rundir import load_config
    from tests.conftest import tiny

    want = config_dict(tiny(schedule="auto"))
    old = {k: v for k, v in want.items() if k != "schedule"}
    old.update(overlap=True, interleave=None, sac_pass="one")
    run = tmp_path / "run"
    run.mkdir()
    (run / "config.json").write_text(json.dumps(old))
    (run / "run_info.json").write_text(json.dumps({"config": old, "sessions": [{"status": "finished"}]}))
    assert config_dict(load_config(str(run))) == want
    assert json.loads((run / "config.json").read_text()) == want
    info = json.loads((run / "run_info.json").read_text())
    assert info["config"] == want and info["sessions"] == [{"status": "finished"}]
    assert info["config_migrated"]["changes"] == [
        "overlap=true interleave=null -> schedule=auto", "sac_pass=one dropped (SAC's losses are taken one by one)"]
    before = {p.name: p.read_bytes() for p in run.iterdir()}
    assert config_dict(load_config(str(run))) == want
    assert {p.name: p.read_bytes() for p in run.iterdir()} == before
    ro = tmp_path / "ro"
    ro.mkdir()
    (ro / "config.json").write_text(json.dumps(old))

    def read_only(path, *a, **k):
        raise PermissionError(13, "Read-only file system", path)

    monkeypatch.setattr("jaxskills.jsonio.write_json", read_only)
    assert config_dict(load_config(str(ro))) == want
    assert json.loads((ro / "config.json").read_text()) == old and not (ro / "run_info.json").exists()


def test_reading_a_run_logs_no_orbax_warnings(tmp_path, caplog):
    """A read-only restore (each seed of the study's analysis, every report) logs nothing at
    WARNING: orbax's three notes on a read-only manager are not problems of the run."""
    import logging

    import jax.numpy as jnp

    from jaxskills.train.checkpoint import Checkpointer, restore_read_only

    d = str(tmp_path / "c")
    ck = Checkpointer(d, log=lambda m: None)
    ck.save(1, {"w": jnp.ones(3)}, {"lr": 1.0})
    ck.close()
    with caplog.at_level(logging.WARNING):
        step, st, _ = restore_read_only(d, {"w": jnp.zeros(3)})
    assert step == 1 and float(st["w"][0]) == 1.0
    assert not [r for r in caplog.records if r.levelno >= logging.WARNING], caplog.text
    logging.getLogger("absl").warning("Given directory is read only=elsewhere")  # outside: not dropped
    assert "elsewhere" in caplog.text
