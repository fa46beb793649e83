"""Voxelyze's own results for the reference robots (``reference/voxelyze/``), and the fidelity
figures that compare softregen.sim with them (used by bench/sim_fidelity.py and the notebook
fig_sim_fidelity)."""

from __future__ import annotations

import json
import time
from pathlib import Path

import numpy as np

from ..morphology import from_layers
from .config import SimConfig

FILES = ("3d", "3d_legged", "2d", "2d_legged")
# per SimConfig.precision: the least Spearman rho and the largest median relative error over
# the better-moving half that a reference file may show (and no robot may diverge); the fast
# engine must stay as close to Voxelyze as the reference engine is (rho >= 0.99 there)
TARGETS = {"f64": (0.9, 0.15), "f32": (0.99, 0.01)}
REFERENCE = Path(__file__).resolve().parents[2] / "reference" / "voxelyze"


def load(name: str, folder: Path | None = None):
    """(robots, bodies) of one reference file: the JSON records and their morphologies."""
    path = Path(folder or REFERENCE) / f"voxelyze_{name}_calibration.json"
    robots = json.loads(path.read_text())["robots"]
    return robots, [from_layers(r["layers"], r["shape_zyx"]) for r in robots]


def config_for(robots, **overrides) -> SimConfig:
    """The paper preset the file was measured with (3D or 2D), with overrides."""
    return (SimConfig.paper_3d if robots[0]["dim"] == 3 else SimConfig.paper_2d)(**overrides)


def fidelity(ours, theirs) -> dict:
    """Spearman rho of distance over all robots; median relative error over the better-moving
    half (Voxelyze distance at or above the file's median)."""
    from scipy.stats import spearmanr

    ours, theirs = np.asarray(ours, float), np.asarray(theirs, float)
    top = theirs >= np.median(theirs)
    rel = np.abs(ours[top] - theirs[top]) / theirs[top]
    return {"spearman": float(spearmanr(ours, theirs).statistic), "median_rel_err": float(np.median(rel)),
            "n_top": int(top.sum())}


def compare(name: str, *, limit: int | None = None, **overrides) -> dict:
    """Simulate one reference file (or its first ``limit`` robots) as one batch and compare."""
    from .api import simulate

    robots, bodies = load(name)
    robots, bodies = robots[:limit], bodies[:limit]
    cfg = config_for(robots, **overrides)
    t0 = time.perf_counter()
    res = simulate(bodies, cfg)
    wall = time.perf_counter() - t0
    theirs = np.array([r["voxelyze"]["NormFinalDist"] for r in robots])
    out = {"file": name, "robots": len(robots), **fidelity(res.distance, theirs),
           "diverged": int(res.diverged.sum()), "wall_s": wall, "compile_s": res.compile_s,
           "voxel_steps": res.voxel_steps, "voxelyze_wall_s": float(sum(r["voxelyze_wall_s"] for r in robots)),
           "overrides": overrides,
           "per_robot": [{"id": r["id"], "voxels": int(v), "voxelyze": float(t), "ours": float(o),
                          "diverged": bool(d), "steps": int(s)}
                         for r, v, t, o, d, s in zip(robots, res.voxels, theirs, res.distance, res.diverged, res.steps)]}
    rho, err = TARGETS[cfg.precision]
    out["precision"] = cfg.precision
    out["pass"] = bool(out["spearman"] >= rho and out["median_rel_err"] <= err and out["diverged"] == 0)
    return out
