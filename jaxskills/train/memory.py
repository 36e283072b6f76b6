"""Whether a run's training state fits: its size from the shapes alone, against the memory free
on the accelerators (or the host) before anything is allocated."""
from __future__ import annotations

import os

import jax
import numpy as np

from jaxskills.train.errors import ConfigError


def state_bytes(ts, with_buffer=True) -> int:
    """Bytes of a TrainState, or of its shapes (`Trainer.state_template`)."""
    parts = ts if with_buffer else ts.replace(buffer=ts.buffer.replace(data=()))
    return int(sum(int(np.prod(x.shape)) * np.dtype(x.dtype).itemsize for x in jax.tree.leaves(parts)))


def fmt_bytes(n: float) -> str:
    for unit, size in (("TB", 1e12), ("GB", 1e9), ("MB", 1e6)):
        if n >= size:
            return f"{n / size:,.1f} {unit}"
    return f"{n / 1e3:,.1f} kB"


def available_memory(devices=None) -> tuple[int | None, str]:
    """(bytes free for the training state, where): the accelerators' free memory where jax reports
    it (bytes_limit - bytes_in_use, summed over `devices`), else the host's MemAvailable
    (/proc/meminfo; os.sysconf's free pages elsewhere). None where neither is known."""
    devs = devices or jax.local_devices()[:1]
    if devs[0].platform != "cpu":
        try:
            stats = [d.memory_stats() or {} for d in devs]
            if all("bytes_limit" in st for st in stats):
                free = sum(st["bytes_limit"] - st.get("bytes_in_use", 0) for st in stats)
                return int(free), f"{devs[0].platform.upper()} memory ({len(devs)} device(s))"
        except Exception:  # noqa: BLE001 - a backend without memory_stats: the host's figure
            pass
    return host_memory()


def host_memory() -> tuple[int | None, str]:
    try:
        with open("/proc/meminfo") as f:
            for line in f:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024, "host memory (MemAvailable)"
    except OSError:
        pass
    try:
        return os.sysconf("SC_AVPHYS_PAGES") * os.sysconf("SC_PAGE_SIZE"), "host memory (free pages)"
    except (ValueError, OSError, AttributeError):
        return None, "host memory"


def check_memory(tr, checkpoints: bool = True) -> None:
    """Before anything is allocated: a one-line ConfigError where the training state (from its
    shapes; networks, optimisers, env states and the replay buffer of every seed) cannot fit in
    the memory free on the device, or on the host that checkpoints copy it to. An allocation
    that cannot be met may otherwise hang or be killed with nothing saved."""
    tmpl = tr.state_template()
    need = state_bytes(tmpl)
    buf = need - state_bytes(tmpl, with_buffer=False)
    nd = tr.cfg.devices or jax.local_device_count()
    places = [available_memory(jax.local_devices()[:nd])]
    if checkpoints and places[0][1].startswith(("GPU", "TPU")):
        places.append(host_memory())
    for free, where in places:
        if free is not None and need > free:
            c = tr.cfg
            seeds = f" x --num-seeds {c.num_seeds}" if c.num_seeds > 1 else ""
            what = f"--buffer-size {c.buffer_size:,}" if 2 * buf >= need else \
                f"--num-envs {c.num_envs:,}, --num-seeds {c.num_seeds}"
            raise ConfigError(
                f"{what}: the training state needs {fmt_bytes(need)} ({fmt_bytes(buf)} "
                f"of it the replay buffer: {c.buffer_size:,} rows{seeds}), more than the {fmt_bytes(free)} of "
                f"{where} free; lower {what.split()[0]}{' or --num-seeds' if c.num_seeds > 1 else ''}")
