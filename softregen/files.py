"""Reading the files the package reads: one loader per kind, each failing in one line.

A long run resumes from files on disk, so a file cut short by a full disk or a killed copy is
the likeliest bad input of all. Every loader here turns an empty, truncated, garbled or
wrong-kind file into a ``BadFile``: one line naming the file, what is wrong with it and, for
the files of a run folder, what to do (``fix``). The kinds:

- ``load_npy``   a NumPy .npy array (morphologies, raw genomes)
- ``load_npz``   a NumPy .npz archive with named arrays (checkpoints, results, genomes, trajectories)
- ``load_json``  a JSON object (config.json, provenance.json, target records)
- ``load_csv``   a CSV table (generations.csv)
- ``load_torch`` a torch.save file holding a dict (model.pt, checkpoint.pt)

This module sits below every other (it imports only numpy; pandas and torch on use).
"""

from __future__ import annotations

import json
import zipfile
from pathlib import Path

import numpy as np

NPY_MAGIC = b"\x93NUMPY"
ZIP_MAGIC = b"PK\x03\x04"


class BadFile(ValueError):
    """A file the package cannot use: one line naming the file, the problem and the remedy."""

    def __init__(self, path, problem: str, fix: str = ""):
        self.path, self.problem, self.fix = Path(path), problem, fix
        super().__init__(one_line(f"{path}: {problem}" + (f": {fix}" if fix else "")))


def one_line(text: str, limit: int = 300) -> str:
    """``text`` on one line (whitespace runs joined by a space), cut to ``limit`` characters."""
    text = " ".join(str(text).split())
    return text if len(text) <= limit else text[: limit - 3] + "..."


def sniff(path) -> str:
    """What a file looks like from its first bytes, in words ("a .npy array", "XML text", ...)."""
    with open(path, "rb") as f:
        head = f.read(512)
    if not head:
        return "nothing (the file is empty)"
    if head.startswith(NPY_MAGIC):
        return "a .npy array"
    if head.startswith(ZIP_MAGIC):
        try:
            with zipfile.ZipFile(path) as z:
                names = z.namelist()
        except (zipfile.BadZipFile, OSError, EOFError, ValueError):
            return "a zip archive cut short"
        if any(n.endswith("data.pkl") for n in names):
            return "a torch file"
        if names and all(n.endswith(".npy") for n in names):
            return "a .npz archive"
        return "a zip archive"
    text = head.lstrip()
    if text[:1] == b"<":
        return "XML text"
    if text[:1] in (b"{", b"["):
        return "JSON text"
    try:
        head.decode("utf-8")
    except UnicodeDecodeError:
        return "binary data"
    return "text"


def _exists(path, what: str, fix: str) -> Path:
    path = Path(path)
    if path.is_dir():
        raise BadFile(path, f"a folder, not {what}", fix)
    if not path.exists():
        raise BadFile(path, f"no such file ({what})", fix)
    if path.stat().st_size == 0:
        raise BadFile(path, f"empty (it should be {what})", fix)
    return path


def _starts_with(path: Path, magic: bytes, what: str, fix: str) -> Path:
    """``path`` if it starts as its kind must; a file of another kind is named by what it holds."""
    with open(path, "rb") as f:
        head = f.read(len(magic))
    if not magic.startswith(head):  # a file cut inside the magic number is read (and found cut) below
        raise BadFile(path, f"not {what}: it holds {sniff(path)}", fix)
    return path


def _damaged(path, what: str, magic: bytes, err: Exception, fix: str, own: str = "") -> BadFile:
    """A file that does not read: truncated if it starts as its kind must (and is not a whole
    file of a sibling kind, as a .npz is to a torch file), else not that kind at all."""
    seen = sniff(path)
    with open(path, "rb") as f:
        starts_right = magic.startswith(f.read(len(magic)))  # a file cut inside its magic number too
    if starts_right and seen not in {"a torch file", "a .npz archive", "a zip archive"} - {own}:
        return BadFile(path, f"truncated or damaged ({what} that does not read: {one_line(err, 120)})", fix)
    return BadFile(path, f"not {what}: it holds {seen}", fix)


def _need(path, data, keys, what: str, fix: str) -> None:
    missing = [k for k in keys if k not in data]
    if missing:
        raise BadFile(path, f"not {what} (it lacks {', '.join(map(str, missing))})", fix)


def load_npy(path, *, what: str = "a .npy array", fix: str = "") -> np.ndarray:
    """A .npy array (no pickles)."""
    path = _starts_with(_exists(path, what, fix), NPY_MAGIC, what, fix)
    try:
        return np.load(path, allow_pickle=False)
    except (ValueError, OSError, EOFError) as e:
        raise _damaged(path, what, NPY_MAGIC, e, fix) from None


def load_npz(path, *, what: str = "a .npz archive", keys=(), fix: str = "") -> dict:
    """Every array of a .npz archive, read in full (so a damaged member fails here), as a dict;
    ``keys`` are the arrays the caller needs."""
    path = _starts_with(_exists(path, what, fix), ZIP_MAGIC, what, fix)
    try:
        with np.load(path, allow_pickle=False) as z:
            data = {k: z[k] for k in z.files}
    except (ValueError, OSError, EOFError, zipfile.BadZipFile, KeyError, RuntimeError) as e:
        raise _damaged(path, what, ZIP_MAGIC, e, fix, "a .npz archive") from None
    _need(path, data, keys, what, fix)
    return data


def load_json(path, *, what: str = "a JSON object", keys=(), fix: str = "") -> dict:
    """A JSON object (a dict) with at least ``keys``."""
    path = _exists(path, what, fix)
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except UnicodeDecodeError:
        raise BadFile(path, f"not {what}: it holds {sniff(path)}", fix) from None
    except json.JSONDecodeError as e:
        if path.read_bytes().lstrip()[:1] not in (b"{", b"["):
            raise BadFile(path, f"not {what}: it holds {sniff(path)}", fix) from None
        raise BadFile(path, f"truncated or damaged (JSON error at line {e.lineno} column {e.colno}: {e.msg})",
                      fix) from None
    if not isinstance(data, dict):
        raise BadFile(path, f"not {what} (it holds a JSON {type(data).__name__})", fix)
    _need(path, data, keys, what, fix)
    return data


def load_csv(path, *, what: str = "a CSV table", columns=(), fix: str = ""):
    """A CSV table (a pandas DataFrame) with at least ``columns``."""
    import pandas as pd

    path = _exists(path, what, fix)
    try:
        table = pd.read_csv(path)
    except UnicodeDecodeError:
        raise BadFile(path, f"not {what}: it holds {sniff(path)}", fix) from None
    except (pd.errors.ParserError, pd.errors.EmptyDataError, ValueError) as e:
        raise BadFile(path, f"not {what} or is damaged ({one_line(e, 120)})", fix) from None
    _need(path, table.columns, columns, what, fix)
    return table


def load_torch(path, *, what: str = "a torch file", keys=(), fix: str = "") -> dict:
    """A dict saved by ``torch.save`` (on the CPU) with at least ``keys``."""
    import pickle

    import torch

    path = _exists(path, what, fix)
    try:
        data = torch.load(path, map_location="cpu", weights_only=False)
    except (RuntimeError, OSError, EOFError, ValueError, pickle.UnpicklingError, zipfile.BadZipFile,
            AttributeError, ImportError, IndexError, KeyError, TypeError, UnicodeDecodeError) as e:
        raise _damaged(path, what, ZIP_MAGIC, e, fix, "a torch file") from None
    if not isinstance(data, dict):
        raise BadFile(path, f"not {what} (it holds a {type(data).__name__})", fix)
    _need(path, data, keys, what, fix)
    return data
