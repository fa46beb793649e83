"""Batched soft-voxel physics: the paper's Voxelyze simulator, re-implemented in taichi.

    from softregen.sim import SimConfig, simulate
    result = simulate([m1, m2, ...], SimConfig.paper_3d())
    result.fitness, result.distance, result.diverged

The physics is that of the Voxelyze build the authors ran (evosoro's fork of Hiller's
Voxelyze 0.9, as configured by the paper's .vxa files): voxels are rigid bodies joined by
Euler-Bernoulli beams with Voxelyze's small- and large-angle formulas and bond damping; a
penalty floor with Coulomb friction; sphere-envelope self-collision between voxels more than
three bonds apart, with the collision horizon; thermal actuation of the muscles. Two details
of that build matter for fidelity and are easy to miss: a voxel never grows past its nominal
size (Voxelyze's GrowthAmplitude is 0), so muscles only contract, for half of each cycle; and
the time step is 0.9 / (2 pi sqrt(max E_link L / m)) per robot. Against Voxelyze's own
results for the reference robots the distances agree to a median of ~1e-6 relative
(``bench/sim_fidelity.py``); only chaotic bodies differ, from rounding.

``SimConfig(precision="f32")`` runs a float32 engine with the same physics, a little faster;
the float64 one is the reference and the default.

Modules: ``config`` (SimConfig and the paper presets), ``layout`` (packing a batch of
morphologies into flat voxel and link arrays), ``kernels`` and ``lanes`` (the taichi step:
links in SIMD packets, then voxels, then per-robot bookkeeping), ``api`` (``simulate`` and
``SimResult``), ``reference`` (Voxelyze's results and the fidelity figures).
"""

from .api import ArchUnavailable, SettingError, SimResult, init_taichi, simulate
from .config import SimConfig

__all__ = ["ArchUnavailable", "SettingError", "SimConfig", "SimResult", "simulate", "init_taichi"]
