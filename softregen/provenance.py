"""Run records and safe writes shared by every long experiment.

Each result the project writes says what made it: the config, the seed, the code version
(``git describe``), the machine and the wall time. Files are written atomically (a temporary
file in the same folder, then ``os.replace``), so a run killed mid-write never leaves a
half-written checkpoint behind.
"""

from __future__ import annotations

import contextlib
import dataclasses
import json
import os
import platform
import socket
import subprocess
import sys
import time
from pathlib import Path

_ROOT = Path(__file__).resolve().parents[1]


def code_version() -> str:
    """``git describe --always --dirty`` of the source tree, or the package version outside git."""
    try:
        out = subprocess.run(["git", "describe", "--always", "--dirty", "--tags"], cwd=_ROOT,
                             capture_output=True, text=True, timeout=10)
        if out.returncode == 0 and out.stdout.strip():
            return out.stdout.strip()
    except (OSError, subprocess.SubprocessError):
        pass
    from . import __version__

    return f"softregen-{__version__}"


def machine() -> dict:
    """What the numbers were measured on."""
    import numpy as np

    info = {"host": socket.gethostname(), "platform": platform.platform(),
            "processor": platform.processor() or platform.machine(), "cpus": os.cpu_count(),
            "python": sys.version.split()[0], "numpy": np.__version__}
    for mod in ("torch", "taichi"):
        if mod in sys.modules:
            info[mod] = getattr(sys.modules[mod], "__version__", "?")
    return info


def to_jsonable(obj):
    """Dataclasses, numpy scalars/arrays, paths and tuples as plain JSON values."""
    import numpy as np

    if dataclasses.is_dataclass(obj) and not isinstance(obj, type):
        return {f.name: to_jsonable(getattr(obj, f.name)) for f in dataclasses.fields(obj)}
    if isinstance(obj, dict):
        return {str(k): to_jsonable(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [to_jsonable(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    if isinstance(obj, np.generic):
        return obj.item()
    if isinstance(obj, Path):
        return str(obj)
    return obj


def record(config=None, seed: int | None = None, **extra) -> dict:
    """A provenance record: config, seed, code version, machine, start time, plus ``extra``."""
    rec = {"config": to_jsonable(config), "seed": seed, "code_version": code_version(),
           "machine": machine(), "started": time.strftime("%Y-%m-%dT%H:%M:%S%z")}
    rec.update(to_jsonable(extra))
    return rec


def read_run_record(path) -> dict:
    """A run folder's provenance.json (its sessions so far); a bad file raises files.BadFile."""
    from .files import load_json

    return load_json(path, what="a run's provenance record", keys=("sessions",),
                     fix="restore it from git, or delete it (the run resumes without the record of its "
                         "earlier sessions)")


def atomic_write_bytes(path, data: bytes) -> Path:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    try:
        with open(tmp, "wb") as f:
            f.write(data)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:  # a full disk or a kill mid-write: the old file stays, no temporary is left
        tmp.unlink(missing_ok=True)
        raise
    return path


def atomic_write_text(path, text: str) -> Path:
    return atomic_write_bytes(path, text.encode("utf-8"))


def atomic_write_json(path, obj) -> Path:
    return atomic_write_text(path, json.dumps(to_jsonable(obj), indent=2, sort_keys=False) + "\n")


def record_session(path, prov: dict, session: dict, generations, session_s: float, generation_s_total: float) -> Path:
    """Write a run's provenance with its current session's generations [start, end) and wall time,
    and the run's totals. Runs call it after every checkpoint, so a hard kill loses at most one
    generation's record."""
    session["generations"] = list(generations)
    session["wall_s"] = round(session_s, 3)
    prov["wall_s"] = round(sum(s.get("wall_s", 0.0) for s in prov["sessions"]), 3)
    prov["generation_s_total"] = round(generation_s_total, 3)
    return atomic_write_json(path, prov)


def atomic_torch_save(obj, path) -> Path:
    """``torch.save`` to a temporary file, then rename into place."""
    import io

    import torch

    buf = io.BytesIO()
    torch.save(obj, buf)
    return atomic_write_bytes(path, buf.getvalue())


@contextlib.contextmanager
def sigterm_requests():
    """A list that each SIGTERM (``kill PID``) appends to while the block runs: a long run checks
    it between units of work and stops cleanly, its checkpoint and records written, instead of
    dying mid-write. Outside the main thread (where no handler can be installed) it stays empty."""
    import signal
    import threading

    requests: list = []
    if threading.current_thread() is not threading.main_thread():
        yield requests
        return
    previous = signal.signal(signal.SIGTERM, lambda *_: requests.append(True))
    try:
        yield requests
    finally:
        signal.signal(signal.SIGTERM, previous)
