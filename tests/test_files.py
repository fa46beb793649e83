"""softregen.files: each loader reads its kind back and turns every bad file into one BadFile line."""

from __future__ import annotations

import io
import json

import numpy as np
import pytest

from softregen import files


def _npy_bytes():
    buf = io.BytesIO()
    np.save(buf, np.arange(60, dtype=np.uint8).reshape(3, 4, 5))
    return buf.getvalue()


def _npz_bytes():
    buf = io.BytesIO()
    np.savez_compressed(buf, a=np.arange(100.0), b=np.int64(3))
    return buf.getvalue()


def _torch_bytes():
    import torch

    buf = io.BytesIO()
    torch.save({"config": {"x": 1}, "state_dict": {"w": torch.zeros(3)}}, buf)
    return buf.getvalue()


GOOD = {
    "npy": (_npy_bytes, lambda p: files.load_npy(p)),
    "npz": (_npz_bytes, lambda p: files.load_npz(p, what="an archive", keys=("a", "b"))),
    "json": (lambda: json.dumps({"config": {}, "seed": 1}).encode(),
             lambda p: files.load_json(p, what="a config", keys=("config", "seed"))),
    "csv": (lambda: b"generation,best\n0,1.5\n1,2.5\n", lambda p: files.load_csv(p, columns=("best",))),
    "pt": (_torch_bytes, lambda p: files.load_torch(p, what="a model", keys=("config", "state_dict"))),
}


@pytest.mark.parametrize("kind", sorted(GOOD))
def test_a_good_file_reads_back(kind, tmp_path):
    make, load = GOOD[kind]
    path = tmp_path / f"f.{kind}"
    path.write_bytes(make())
    data = load(path)
    assert len(data) > 0


def _bad_variants(kind):
    good = GOOD[kind][0]()
    yield "empty", b"", "empty"
    # Binary kinds are cut at several lengths, JSON inside its object (a CSV cut at a line
    # break is a shorter table: its readers check the rows they need).
    cuts = (1, 7, len(good) // 2, len(good) - 1) if kind in ("npy", "npz", "pt") else \
        (len(good) // 2,) if kind == "json" else ()
    for n in cuts:
        yield f"cut at {n}", good[:n], "truncated" if n >= 6 and kind != "json" else ""
    yield "random", np.random.default_rng(1).bytes(300), "not"
    for other in sorted(GOOD):
        if other != kind and not {kind, other} <= {"npz", "pt"} | {kind}:
            yield f"a {other} file", GOOD[other][0](), "not"


CASES = [(kind, label, data, word) for kind in sorted(GOOD) for label, data, word in _bad_variants(kind)]


@pytest.mark.parametrize("kind,label,data,word", CASES, ids=[f"{c[0]}-{c[1]}" for c in CASES])
def test_a_bad_file_is_one_line_naming_the_file(kind, label, data, word, tmp_path):
    path = tmp_path / f"bad.{kind}"
    path.write_bytes(data)
    with pytest.raises(files.BadFile) as e:
        GOOD[kind][1](path)
    msg = str(e.value)
    assert "\n" not in msg and msg.startswith(str(path))
    assert word in msg


def test_the_fix_is_part_of_the_line_and_a_missing_file_says_so(tmp_path):
    path = tmp_path / "checkpoint.npz"
    path.write_bytes(_npz_bytes()[:40])
    with pytest.raises(files.BadFile, match=r"checkpoint.npz: truncated .*: delete it to restart"):
        files.load_npz(path, what="a checkpoint", fix="delete it to restart")
    with pytest.raises(files.BadFile, match="no such file"):
        files.load_json(tmp_path / "nothing.json")
    with pytest.raises(files.BadFile, match="a folder"):
        files.load_npy(tmp_path)


def test_wrong_kind_names_what_the_file_holds(tmp_path):
    (tmp_path / "a.npz").write_bytes(_npy_bytes())
    with pytest.raises(files.BadFile, match=r"not a checkpoint: it holds a \.npy array"):
        files.load_npz(tmp_path / "a.npz", what="a checkpoint")
    (tmp_path / "b.npz").write_bytes(_npz_bytes())
    with pytest.raises(files.BadFile, match=r"lacks genome"):
        files.load_npz(tmp_path / "b.npz", what="a genome file", keys=("a", "genome"))
    (tmp_path / "c.json").write_text("[1, 2]")
    with pytest.raises(files.BadFile, match="holds a JSON list"):
        files.load_json(tmp_path / "c.json")
    (tmp_path / "d.pt").write_bytes(_npz_bytes())
    with pytest.raises(files.BadFile, match="not a model|lacks"):
        files.load_torch(tmp_path / "d.pt", what="a model", keys=("config",))
