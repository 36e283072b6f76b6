"""A cell trained on one machine and analysed on another: `--export-trained` carries a trained,
unanalysed cell with its checkpoint less the replay buffer; `--continue-from` analyses it there,
with the numbers the analysis in place gives."""
import json
import os
import subprocess
import sys

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def _study(out, *extra, timeout=600):
    p = subprocess.run([sys.executable, "-m", "experiments.study", "--budget", "smoke", "--seeds", "2",
                        "--out", str(out), "--quiet", "--only", "mountain_car", *extra], cwd=ROOT,
                       capture_output=True, text=True, timeout=timeout)
    assert p.returncode == 0, p.stderr[-3000:]
    return p


def test_a_trained_cell_is_analysed_on_another_machine(tmp_path):
    here, moved, there = tmp_path / "here", tmp_path / "moved", tmp_path / "there"
    p = _study(here, "--no-analysis")
    assert "seed(s) x" in p.stderr and "analysing" not in p.stderr, p.stderr[-2000:]
    p = _study(here, "--export-trained", str(moved))
    assert "exported 1 trained cell(s)" in p.stderr and "mountain_car/diayn" in p.stderr, p.stderr[-2000:]
    cell = moved / "cells" / "mountain_car__diayn"
    (step,) = [d for d in os.listdir(cell / "checkpoints") if d.isdigit()]
    with open(cell / "checkpoints" / step / "meta" / "metadata") as f:
        assert json.load(f)["has_buffer"] is False
    # the one checkpoint, less its buffer's rows: where it trained the saved tree holds them as
    # an array, here as nothing (orbax leaves the smoke buffer's zero rows unwritten, so the two
    # differ by less than their metadata does: sizes do not tell them apart)
    def buffer_rows(d):
        with open(d / "state" / "_METADATA") as f:
            return json.load(f)["tree_metadata"]["('buffer', 'data')"]["value_metadata"]["value_type"]

    assert buffer_rows(here / "runs" / "mountain_car__diayn" / "checkpoints" / step) == "jax.Array"
    assert buffer_rows(cell / "checkpoints" / step) != "jax.Array"
    # planned as trained (its analysis left), then analysed there: nothing trained again
    plan = _study(there, "--continue-from", str(moved), "--plan").stdout
    assert "trained (carried from" in plan, plan
    assert not there.exists()
    p = _study(there, "--continue-from", str(moved))
    assert "carried 1 trained cell(s)" in p.stderr and "analysing mountain_car/diayn" in p.stderr, p.stderr[-2000:]
    assert "seed(s) x" not in p.stderr, p.stderr[-2000:]
    # the same numbers as the analysis where it trained
    _study(here)
    got, want = (json.load(open(d / "analysis" / "mountain_car__diayn.json")) for d in (there, here))
    assert got["records"] == want["records"] and got["env_steps"] == want["env_steps"]
    # nothing left to export once analysed
    p = _study(there, "--export-trained", str(tmp_path / "again"))
    assert "exported 0 trained cell(s)" in p.stderr and not (tmp_path / "again").exists()
