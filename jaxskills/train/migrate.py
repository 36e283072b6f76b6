"""Retired config fields and flags, and what a saved config that names them means.

A run's config.json and each checkpoint's metadata hold the Config as it was when they were
written. The fields retired since, and what they map to:

- `overlap` / `interleave` (booleans) → `schedule`: overlap false: serial; overlap true: overlap,
  or auto where interleave was null (the `fast` preset's "where it can run"); interleave true:
  interleave.
- `sac_pass` → dropped: SAC's losses are taken one by one. Its other value, `one` (all losses in
  one forward/backward pass), trains the same to float rounding and is slower on a GPU
  (docs/PERFORMANCE.md); `benchmarks/sac_one_pass.py` keeps it for measurements.

`load_config` migrates a run's config.json once (rewritten atomically, the change recorded in
run_info.json under "config_migrated"); the checkpoint reader applies the same mapping to the
metadata it compares. On the command line the retired flags are refused in one line that names
the flag to use (`retired_flag`).
"""
from __future__ import annotations

import json
import os
import time

RETIRED_FLAGS = {
    "--overlap": "use --schedule overlap",
    "--no-overlap": "use --schedule serial",
    "--interleave": "use --schedule interleave",
    "--no-interleave": "use --schedule overlap (or serial)",
    "--sac-pass": "SAC's losses are always taken one by one; drop the flag",
}


def retired_flag(arg: str) -> str | None:
    """The one-line refusal of a command-line argument that is a retired flag, else None."""
    flag = arg.split("=")[0]
    if flag in RETIRED_FLAGS:
        return f"{flag} is retired: {RETIRED_FLAGS[flag]}"
    return None


def migrate_config(d: dict) -> tuple[dict, list]:
    """A saved config dict in today's fields, and one note per change ([]: it had nothing retired)."""
    d, notes = dict(d), []
    if "overlap" in d or "interleave" in d:
        overlap, interleave = d.pop("overlap", False), d.pop("interleave", False)
        if "schedule" not in d:
            d["schedule"] = ("interleave" if interleave else
                             "serial" if not overlap else "auto" if interleave is None else "overlap")
        notes.append(f"overlap={json.dumps(overlap)} interleave={json.dumps(interleave)} -> "
                     f"schedule={d['schedule']}")
    if "sac_pass" in d:
        notes.append(f"sac_pass={d.pop('sac_pass')} dropped (SAC's losses are taken one by one)")
    return d, notes


def migrate_run_dir(run_dir: str) -> dict:
    """run_dir's config.json in today's fields. One with retired fields is rewritten once, and
    run_info.json records what changed; where the run dir can't be written (a read-only copy),
    the migration is only in memory."""
    from jaxskills.jsonio import write_json

    path = os.path.join(run_dir, "config.json")
    with open(path) as f:
        old = json.load(f)
    new, notes = migrate_config(old)
    if not notes:
        return new
    info_path = os.path.join(run_dir, "run_info.json")
    try:
        info = {}
        if os.path.exists(info_path):
            with open(info_path) as f:
                info = json.load(f)
        if "config" in info:
            info["config"] = migrate_config(info["config"])[0]
        info["config_migrated"] = {"time": time.strftime("%Y-%m-%dT%H:%M:%S%z"), "changes": notes}
        write_json(info_path, info)  # the note first: cut short here, the next load redoes both
        write_json(path, new)
    except OSError:  # e.g. a run copied read-only: readers still get today's fields
        pass
    return new
