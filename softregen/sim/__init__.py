"""Batched soft-voxel physics: the paper's Voxelyze simulator, re-implemented in taichi.

    from softregen.sim import SimConfig, simulate
    result = simulate([m1, m2, ...], SimConfig.paper_3d())
    result.fitness, result.distance, result.diverged

Modules: ``config`` (SimConfig and the paper presets), ``layout`` (packing a batch of
morphologies into flat voxel and link arrays), ``kernels`` (the taichi step), ``api``
(``simulate`` and ``SimResult``).
"""

from .api import SimResult, init_taichi, simulate
from .config import SimConfig

__all__ = ["SimConfig", "SimResult", "simulate", "init_taichi"]
