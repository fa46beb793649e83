"""``simulate``: many robots of different shapes through the paper's Voxelyze physics at once."""

from __future__ import annotations

import os
import time
from dataclasses import dataclass, field

import numpy as np

from ..morphology import validate_batch
from .config import SimConfig
from .layout import pack

_TAICHI = {"arch": None, "compile_s": 0.0}
_ENGINES: dict = {}


@dataclass
class SimResult:
    """Per-robot results of one ``simulate`` call (arrays indexed like the input robots)."""

    distance: np.ndarray  # voxel lengths the centre of mass moved in x-y from settle time to end
    fitness: np.ndarray  # distance - voxel_cost * voxels; 0 for empty or diverged robots
    diverged: np.ndarray  # bool: non-finite state or an axial strain above divergence_strain
    voxels: np.ndarray  # int: non-empty voxels
    dt: np.ndarray  # s, each robot's time step
    steps: np.ndarray  # int: steps taken
    wall_s: float = 0.0  # wall time of the call
    compile_s: float = 0.0  # taichi compile time spent in this call
    trajectory: list | None = None  # per robot: {"t": (F,), "pos": (F, n_voxels, 3)} in voxel lengths
    config: SimConfig | None = None
    notes: list = field(default_factory=list)

    def __len__(self):
        return len(self.distance)

    @property
    def voxel_steps(self) -> int:
        return int(np.sum(self.voxels.astype(np.int64) * self.steps))


def init_taichi(arch: str | None = None) -> str:
    """Initialise taichi once per process: CPU by default, ``SOFTREGEN_ARCH=cuda`` (or arch) for a GPU."""
    import taichi as ti

    want = (arch or os.environ.get("SOFTREGEN_ARCH", "cpu")).lower()
    if _TAICHI["arch"] is not None:
        return _TAICHI["arch"]
    archs = {"cpu": ti.cpu, "cuda": ti.cuda, "gpu": ti.gpu, "vulkan": ti.vulkan}
    if want not in archs:
        raise ValueError(f"SOFTREGEN_ARCH={want!r}; use one of {', '.join(archs)}")
    ti.init(arch=archs[want], default_fp=ti.f64, default_ip=ti.i32, offline_cache=True,
            log_level=ti.WARN, random_seed=0, fast_math=False)
    _TAICHI["arch"] = want
    return want


def _bucket(n: int, lo: int) -> int:
    return max(lo, 1 << max(0, int(n - 1).bit_length()))


def _engine(batch):
    """An Engine whose capacity holds the batch (kernels compile once per capacity bucket)."""
    from .kernels import Engine

    key = (_bucket(batch.n_robots, 64), _bucket(batch.n_voxels, 4096),
           _bucket(batch.n_links, 8192), _bucket(len(batch.surf_list), 4096))
    if key not in _ENGINES:
        _ENGINES[key] = Engine(*key)
    return _ENGINES[key]


def simulate(morphologies, config: SimConfig | None = None) -> SimResult:
    """Simulate every robot in ``morphologies`` (``m[z, y, x]`` arrays, any mix of shapes).

    Each robot is placed with its lattice cell (x, y, z) at ((x, y, z) + 0.5) voxel sizes, as
    Voxelyze places it, so a body whose lowest layer is empty starts above the floor and falls.
    Robots never interact. A robot with no voxels gets distance and fitness 0 and takes no
    steps; a robot that diverges (non-finite state or axial strain above
    ``config.divergence_strain``) stops there with distance and fitness 0 and ``diverged``
    set, and never disturbs the rest of the batch.

    Differences from Voxelyze, all deliberate: a robot without any link (a lone voxel, or
    several lone voxels) steps with k = E * L like every other robot rather than Voxelyze's
    k = E, which would make its step 30x shorter; with ``settle_early`` a robot that is at
    rest before the settle time jumps its clock there.
    """
    start = time.perf_counter()
    config = config or SimConfig.paper_3d()
    ms = validate_batch(morphologies)
    batch = pack(ms, config)
    R = batch.n_robots
    voxels = batch.vox_count.astype(np.int64)
    steps = np.zeros(R, dtype=np.int64)
    distance = np.zeros(R)
    diverged = np.zeros(R, dtype=bool)
    trajectory = None
    compile_s = 0.0

    if batch.n_voxels:
        init_taichi()
        import taichi as ti
        from .kernels import load

        engine = _engine(batch)
        load(engine, batch, config)
        record = config.record_every
        frames, times = [], []

        def snapshot():
            frames.append(engine.pose.to_numpy()[: batch.n_voxels, :3])
            times.append(engine.r_t.to_numpy()[:R])

        if record:
            snapshot()
        k = 0
        while True:
            if k == 0 and not getattr(engine, "compiled", False):  # taichi compiles on the first call
                t0 = time.perf_counter()
                engine.step()
                ti.sync()
                compile_s = time.perf_counter() - t0
                engine.compiled = True
            else:
                engine.step()
            k += 1
            if record and k % record == 0:
                snapshot()
            if k % 64 == 0 and not engine.r_active.to_numpy()[:R].any():
                break

        steps = engine.r_steps.to_numpy()[:R].astype(np.int64)
        diverged = engine.r_diverged.to_numpy()[:R].astype(bool)
        ini = engine.r_ini_cm.to_numpy()[:R]
        end = engine.r_cm.to_numpy()[:R]
        distance = np.hypot(end[:, 0] - ini[:, 0], end[:, 1] - ini[:, 1]) / config.voxel_size
        distance = np.where(diverged | (voxels == 0), 0.0, distance)
        if record:  # frames after a robot stopped repeat its last state: drop them
            pos, tt = np.stack(frames) / config.voxel_size, np.stack(times)
            trajectory = []
            for r in range(R):
                s, n = batch.vox_start[r], batch.vox_count[r]
                keep = np.r_[True, np.diff(tt[:, r]) > 0]
                trajectory.append({"t": tt[keep, r], "pos": pos[keep, s:s + n]})

    fitness = np.where(diverged | (voxels == 0), 0.0, distance - config.voxel_cost * voxels)
    return SimResult(distance=distance, fitness=fitness, diverged=diverged, voxels=voxels,
                     dt=batch.dt, steps=steps, wall_s=time.perf_counter() - start,
                     compile_s=compile_s, trajectory=trajectory, config=config)
