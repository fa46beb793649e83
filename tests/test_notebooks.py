"""Every notebook under notebooks/ executes without a cell error at SCALE=tiny.

Figures go to a temporary folder so a test run never overwrites the paper's figures.
"""

from __future__ import annotations

import os
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
NOTEBOOKS = sorted((ROOT / "notebooks").glob("[ft][ia]*_*.py"))


def test_there_are_notebooks():
    assert NOTEBOOKS, "no notebooks found under notebooks/"


@pytest.mark.notebook
@pytest.mark.parametrize("path", NOTEBOOKS, ids=[p.stem for p in NOTEBOOKS])
def test_notebook_runs_at_tiny_scale(path, tmp_path, monkeypatch):
    sys.path.insert(0, str(ROOT / "tools"))
    try:
        import run_notebook
    finally:
        sys.path.pop(0)
    monkeypatch.setenv("SCALE", "tiny")
    monkeypatch.setenv("SOFTREGEN_FIGURES", str(tmp_path / "figures"))
    monkeypatch.setenv("SOFTREGEN_SCRATCH", str(tmp_path / "scratch"))
    monkeypatch.setenv("MPLBACKEND", "Agg")
    run_notebook.run(path, tmp_path / f"{path.stem}.ipynb", timeout=900)
    produced = list((tmp_path / "figures").glob("*"))
    assert produced, f"{path.name} wrote no figure or table"
