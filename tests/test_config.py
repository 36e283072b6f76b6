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
    for a in p._actions:  # (the first: --overlap and --interleave are --schedule's aliases)
        helps.setdefault(a.dest, a.help)
    for f in dataclasses.fields(Config):
        # (--algo's help also lists the registered algorithms after the field's own text)
        assert helps[f.name].startswith(f.metadata["help"].replace("%", "%%")), f.name
    p.format_help()  # every help string formats (a lone % would raise here)


def test_config_source_lines_fit_100_columns():
    path = os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), "jaxskills", "train", "config.py")
    long = [i + 1 for i, line in enumerate(open(path, encoding="utf-8").read().splitlines()) if len(line) > 100]
    assert not long, long


def test_a_checkpoint_from_before_schedule_restores(tmp_path):
    """A checkpoint whose config has --overlap / --interleave (before --schedule) restores under
    the config that names their schedule; another schedule is still refused."""
    import jax.numpy as jnp

    from jaxskills.train.checkpoint import Checkpointer
    from jaxskills.train.loop import config_dict
    from tests.conftest import tiny

    new = config_dict(tiny(overlap=True))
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
