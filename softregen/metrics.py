"""Regeneration metrics of the paper's section 4.2 (Tables 2 and 3): morphology similarity,
locomotion recovery, and bootstrap confidence intervals.

Similarity is the fraction of grid cells whose type matches the target, empty cells
included (the paper's "voxel similarity"). Locomotion recovery is the simulated distance of
a damaged or regrown body divided by the original's, with ``softregen.sim.simulate`` at
``SimConfig.paper_3d()`` (0.55 s, 0.05 s settle, the paper's Voxelyze settings).
"""

from __future__ import annotations

import numpy as np

from . import morphology


def similarity(a, b) -> float:
    """Fraction of cells of two same-shape morphologies with equal type ids (empty included)."""
    a = morphology.validate(a, name="morphology")
    b = morphology.validate(b, name="target")
    if a.shape != b.shape:
        raise morphology.MorphologyError(f"cannot compare shapes {a.shape} and {b.shape}")
    return float(np.mean(a == b))


def sim_available() -> bool:
    """Whether the simulator (``softregen.sim.simulate`` and ``SimConfig``) can be imported."""
    try:
        from .sim import SimConfig, simulate  # noqa: F401
    except ImportError:
        return False
    return True


def distances(bodies, config=None) -> list[float]:
    """Simulated travel distance (voxel lengths) of each body; empty bodies travel 0. A
    ``softregen.sim2d.SideConfig`` walks (1, Y, X) sheets in the side-view world instead."""
    if not sim_available():
        raise ImportError("softregen.sim is not available: locomotion needs the simulator "
                          "(softregen.sim.simulate, SimConfig.paper_3d())")
    from .sim import SimConfig, simulate
    from .sim2d import SideConfig

    if isinstance(config, SideConfig):
        from .sim2d import simulate
    bodies = morphology.validate_batch(bodies, name="bodies")
    config = SimConfig.paper_3d() if config is None else config
    out = [0.0] * len(bodies)
    live = [i for i, m in enumerate(bodies) if m.any()]
    if live:
        res = simulate([bodies[i] for i in live], config)
        for i, d in zip(live, np.asarray(res.distance, dtype=float).ravel()):
            out[i] = float(d)
    return out


def locomotion_recovery(original, damaged, regrown, config=None) -> dict:
    """Distances of original, damaged and regrown bodies and the two ratios to the original."""
    d_orig, d_dam, d_reg = distances([original, damaged, regrown], config)
    ratio = (lambda d: d / d_orig if d_orig > 0 else float("nan"))
    return {"original": d_orig, "damaged": d_dam, "regrown": d_reg,
            "damaged_ratio": ratio(d_dam), "regrown_ratio": ratio(d_reg)}


def bootstrap_ci(values, *, statistic=np.mean, confidence: float = 0.95, n_resamples: int = 2000,
                 seed: int = 0) -> tuple[float, float, float]:
    """(estimate, low, high): percentile bootstrap CI of ``statistic`` over ``values``.

    A sample with a single value, or with no spread, gets the degenerate interval (v, v).
    """
    x = np.asarray(values, dtype=float).ravel()
    if x.size == 0:
        raise ValueError("bootstrap_ci needs at least one value")
    if not 0.0 < confidence < 1.0:
        raise ValueError(f"confidence must be in (0, 1), got {confidence}")
    est = float(statistic(x))
    if x.size == 1 or np.all(x == x[0]):
        return est, est, est
    rng = np.random.default_rng(seed)
    stats = np.array([statistic(x[rng.integers(0, x.size, x.size)]) for _ in range(int(n_resamples))])
    alpha = (1.0 - confidence) / 2.0
    lo, hi = np.quantile(stats, [alpha, 1.0 - alpha])
    return est, float(lo), float(hi)
