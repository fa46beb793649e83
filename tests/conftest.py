"""Shared test fixtures: the Voxelyze reference robots and small hand-made bodies."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

ROOT = Path(__file__).resolve().parents[1]
REFERENCE = ROOT / "reference" / "voxelyze"


def set_generation_walls(run_dir: Path, walls) -> None:
    """Overwrite a run's per-generation wall times (generations.csv's wall_s), one per row."""
    csv = Path(run_dir) / "generations.csv"
    t = pd.read_csv(csv)
    t["wall_s"] = list(walls)
    t.to_csv(csv, index=False)


def reference_robots(name: str) -> list[dict]:
    """Robots of one Voxelyze reference file, e.g. '3d' or '2d_legged'."""
    return json.loads((REFERENCE / f"voxelyze_{name}_calibration.json").read_text())["robots"]


@pytest.fixture
def rng():
    return np.random.default_rng(0)


@pytest.fixture
def l_shape():
    """A small 3-D L-shaped body with every material."""
    m = np.zeros((3, 4, 5), dtype=np.uint8)
    m[0, 0, :] = [1, 2, 3, 4, 1]
    m[1:, 0, 0] = 3
    return m
