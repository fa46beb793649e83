"""softregen.paper: the notebooks' cached-result readers fail with the command that rebuilds."""

from __future__ import annotations

import json

import pytest

from softregen import paper


def test_read_regen_names_the_rebuild_command(tmp_path):
    run = tmp_path / "legged-038"
    run.mkdir()
    with pytest.raises(paper.CacheError, match=r"make -f data.mk data/regen/legged-038/eval.json"):
        paper.read_regen({"legged-038": run}, "eval.json")
    (run / "eval.json").write_text("{not json")
    with pytest.raises(paper.CacheError, match="legged-038/eval.json"):
        paper.read_regen({"legged-038": run}, "eval.json")
    (run / "eval.json").write_text(json.dumps({"trials": 8}))
    assert paper.read_regen({"legged-038": run}, "eval.json") == {"legged-038": {"trials": 8}}
    with pytest.raises(paper.CacheError, match="model.pt"):
        paper.read_regen({"legged-038": run}, "model.pt")


def test_regen_runs_lists_the_cached_bodies(monkeypatch, tmp_path):
    monkeypatch.setenv("SOFTREGEN_DATA", str(tmp_path))
    runs = paper.regen_runs("cached")
    assert set(runs) == {"legged-038", "legged-025", "walker-047"}
    assert all(p.parent == tmp_path / "regen" for p in runs.values())
