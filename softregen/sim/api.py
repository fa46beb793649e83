"""``simulate``: many robots of different shapes through the paper's Voxelyze physics at once."""

from __future__ import annotations

import contextlib
import io
import os
import time
import warnings
from dataclasses import dataclass

import numpy as np

from ..morphology import MorphologyError, validate_batch
from .config import SimConfig
from .layout import PRECISIONS, pack

_STATE = {"arch": None}
COMPILE_MODES = ("fast", "full")  # SOFTREGEN_COMPILE: taichi's advanced_optimization off (fast) or on
_ENGINES: dict = {}  # (precision, capacity bucket) -> Engine (its kernels compile once)


@dataclass
class SimResult:
    """Per-robot results of one ``simulate`` call, indexed like the input robots."""

    distance: np.ndarray  # voxel lengths the centre of mass moved in x-y, settle time to end
    fitness: np.ndarray  # distance - voxel_cost * voxels; 0 for an empty or diverged robot
    diverged: np.ndarray  # bool: non-finite state, or an axial strain above divergence_strain
    voxels: np.ndarray  # int: non-empty voxels
    dt: np.ndarray  # s, each robot's time step
    steps: np.ndarray  # int: steps taken
    wall_s: float = 0.0  # wall time of the call
    compile_s: float = 0.0  # of which spent compiling taichi kernels (first call per capacity)
    trajectory: list | None = None  # with record_every: per robot {"t": (F,), "pos": (F, voxels, 3)}, voxel lengths
    config: SimConfig | None = None

    def __len__(self) -> int:
        return len(self.distance)

    @property
    def voxel_steps(self) -> int:
        """Sum over robots of voxels x steps: the work done."""
        return int(np.sum(self.voxels * self.steps))


class ArchUnavailable(RuntimeError):
    """SOFTREGEN_ARCH asks for a GPU that taichi cannot use here."""


class SettingError(ValueError):
    """SOFTREGEN_ARCH, SOFTREGEN_COMPILE or SOFTREGEN_THREADS holds a value it does not take."""


def init_taichi(arch: str | None = None) -> str:
    """Initialise taichi once per process: ``cpu`` unless ``arch`` or ``SOFTREGEN_ARCH`` says
    ``cuda`` (or ``gpu``). Later calls return the arch in use and change nothing.

    ``SOFTREGEN_COMPILE``: ``fast`` (the default) compiles without taichi's advanced_optimization
    passes, ``full`` with them (the compile before they were turned off, kept to measure it);
    both give bit-identical results at the same speed to within a few percent. ``SOFTREGEN_THREADS``: the CPU threads
    the simulator may use (default: every core); results do not depend on it (each robot steps
    in one thread), so two long runs side by side can take one core each."""
    if _STATE["arch"] is not None:
        return _STATE["arch"]
    want = (arch or os.environ.get("SOFTREGEN_ARCH") or "cpu").lower()
    if want not in ("cpu", "cuda", "gpu"):
        raise SettingError(f"SOFTREGEN_ARCH={want!r}; use cpu, cuda or gpu")
    # taichi prints a banner on import and on init: keep stdout clean for --json output (and
    # no print buffer, which would wrap every kernel call when stdout is redirected)
    os.environ.setdefault("ENABLE_TAICHI_HEADER_PRINT", "false")
    os.environ.setdefault("TI_ENABLE_PYBUF", "0")
    import taichi as ti

    compile_mode = os.environ.get("SOFTREGEN_COMPILE", "fast").lower()
    if compile_mode not in COMPILE_MODES:
        raise SettingError(f"SOFTREGEN_COMPILE={compile_mode!r}; use one of {COMPILE_MODES}")
    threads = {}
    if os.environ.get("SOFTREGEN_THREADS"):
        n = os.environ["SOFTREGEN_THREADS"]
        if not (n.isdigit() and int(n) >= 1):
            raise SettingError(f"SOFTREGEN_THREADS={n!r}; use a whole number of CPU threads >= 1")
        threads = {"cpu_max_num_threads": int(n)}
    with contextlib.redirect_stdout(io.StringIO()):
        # fast_math stays off: the kernels test for NaN and rely on IEEE comparisons.
        # advanced_optimization (taichi's own IR optimisations before LLVM's) is off unless
        # SOFTREGEN_COMPILE=full: it triples the cold compile of Engine.run and, LLVM
        # optimising the same code afterwards, changes no bit of the results and the speed
        # by less than this machine's noise (bench/sim_compile.py, bench/sim_throughput.py)
        ti.init(arch=getattr(ti, want), default_fp=ti.f64, default_ip=ti.i32, fast_math=False,
                advanced_optimization=compile_mode == "full", **threads,
                offline_cache=True, log_level=ti.ERROR if want != "cpu" else ti.WARN, random_seed=0)
    got = ti.lang.impl.current_cfg().arch
    if want != "cpu" and got in (ti.x64, ti.arm64):  # taichi falls back to the CPU without a GPU
        raise ArchUnavailable(f"SOFTREGEN_ARCH={want}: taichi found no usable GPU on this machine (it would run on "
                           f"the CPU instead); unset SOFTREGEN_ARCH to use the CPU")
    _STATE["arch"] = want
    return want


def _bucket(n: int, lo: int) -> int:
    return max(lo, 1 << max(0, int(n - 1).bit_length()))


def _engine(batch, precision: str = "f64"):
    """An Engine with room for the batch: the smallest one already built that fits (and is
    not 16 times larger: loading copies an engine's whole fields), else a new one.

    New capacities are powers of two in robots and voxels only (links and surface voxels are
    bounded by the voxels). Each new engine compiles the kernels once per process (about 1 s
    from the offline cache, 3-4 s cold: bench/sim_compile.py), so an evolution run, whose batches wander across a
    few sizes, builds each size once and runs smaller batches on a larger engine already
    built. Which engine runs a batch does not change its numbers.
    """
    from .kernels import Engine

    LANES = PRECISIONS[precision]

    def fits(key):
        p, r, v, links, surface = key
        return (p == precision and batch.n_robots <= r and batch.n_voxels <= v and batch.n_links + LANES <= links
                and len(batch.surf_list) <= surface)

    robots, voxels = _bucket(batch.n_robots, 64), _bucket(batch.n_voxels, 4096)
    built = sorted((k for k in _ENGINES if fits(k) and k[1] * k[2] <= 16 * robots * voxels),
                   key=lambda k: (k[1] * k[2], k))
    if built:
        return _ENGINES[built[0]]
    key = capacity(batch.n_robots, batch.n_voxels, precision)
    assert fits(key)
    _ENGINES[key] = Engine(*key[1:], precision=precision)
    return _ENGINES[key]


def capacity(n_robots: int, n_voxels: int, precision: str = "f64") -> tuple:
    """(precision, robots, voxels, links, surface voxels) of an engine with room for any
    ``n_robots`` bodies of ``n_voxels`` voxels in all: powers of two in robots and voxels."""
    LANES = PRECISIONS[precision]
    robots, voxels = _bucket(n_robots, 64), _bucket(n_voxels, 4096)
    # a voxel owns at most its three positive-side links; each robot pads each axis to whole
    # packets; one zero packet more, which missing links read
    links = 3 * voxels + 3 * (LANES - 1) * robots + LANES
    links += -links % LANES
    return (precision, robots, voxels, links, voxels)


def _check_fixed(fixed, ms):
    if fixed is None:
        return None
    fixed = list(fixed)
    if len(fixed) != len(ms):
        raise MorphologyError(f"fixed has {len(fixed)} entries for {len(ms)} morphologies")
    for i, (f, m) in enumerate(zip(fixed, ms)):
        if f is not None and np.shape(f) != m.shape:
            raise MorphologyError(f"fixed[{i}] has shape {np.shape(f)}, its morphology {m.shape}")
    return fixed


DRIVERS = ("robot", "batch")


def simulate(morphologies, config: SimConfig | None = None, *, fixed=None, driver: str | None = None) -> SimResult:
    """Simulate every robot of ``morphologies`` (``m[z, y, x]`` arrays, any mix of shapes).

    A robot's lattice cell (x, y, z) starts at ((x, y, z) + 0.5) voxel sizes, as in Voxelyze,
    so a body whose lowest layers are empty falls onto the floor first. Robots never interact.
    An empty robot takes no steps and gets distance and fitness 0. A robot that diverges
    (non-finite state, or an axial strain above ``config.divergence_strain``) stops there
    with distance and fitness 0 and ``diverged`` set; the rest of the batch carries on.
    ``fixed`` (optional, per robot None or a boolean array of the morphology's shape) clamps
    voxels in place, like Voxelyze's fixed regions. ``driver`` picks how the kernels step the
    batch: ``"robot"`` (one robot per thread for many steps, the default on CPU) or
    ``"batch"`` (one step of the whole batch at a time, parallel over links and voxels, the
    default on GPU); both give the same numbers.

    ``config.precision`` picks the engine: ``"f64"`` (the default) is the reference, the engine
    every cached result of the package was made with; ``"f32"`` keeps voxel and link state in
    float32 and steps links in packets of 8, for 1.2-1.35x the speed on an AVX2 CPU
    (``bench/sim_throughput.py``). Both take the same time steps; their distances agree to
    float32 rounding on a steady body and differ like any two runs on a chaotic one
    (``bench/sim_fidelity.py`` compares both with Voxelyze).

    Deliberate differences from Voxelyze: a robot without any link (lone voxels) steps with
    k = E L like any other rather than Voxelyze's k = E, which would make its step 30x
    shorter; with ``config.settle_early`` a robot at rest before the settle time jumps its
    clock to the settle time. Results are bit-identical for the same robots and config on
    the same machine and thread count, whatever else is in the batch (with the default
    per-robot time step).
    """
    start = time.perf_counter()
    config = config or SimConfig.paper_3d()
    if driver is not None and driver not in DRIVERS:
        raise ValueError(f"driver={driver!r}; use one of {DRIVERS} or None")
    ms = validate_batch(morphologies)
    batch = pack(ms, config, _check_fixed(fixed, ms))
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

        from .kernels import MAX_CANDIDATES, load

        engine = _engine(batch, config.precision)
        load(engine, batch, config)
        frames, times = [], []

        def snapshot():
            pose = engine.pose.to_numpy()  # two copies: each robot's current one is steps % 2
            current = engine.r_steps.to_numpy()[batch.robot] & 1
            frames.append(pose[current, np.arange(batch.n_voxels), :3].astype(np.float64))
            times.append(engine.r_t.to_numpy()[:R])

        if config.record_every:
            snapshot()
        # CPUs step each robot in one thread for a chunk of steps (Engine.run); wide devices
        # step the whole batch a step at a time (Engine.step)
        chunk = config.record_every or 2048
        wide = (driver or ("robot" if _STATE["arch"] == "cpu" else "batch")) == "batch"
        done = 0  # steps of the current chunk already taken
        compiled = engine.__dict__.setdefault("compiled", set())  # drivers whose kernels are built
        if wide not in compiled:  # the first call of a driver compiles its kernels
            t0 = time.perf_counter()
            if wide:
                engine.step()
                done = 1
            else:
                engine.run(0)
            ti.sync()
            compile_s = time.perf_counter() - t0
            compiled.add(wide)
        while True:
            if wide:
                for _ in range(chunk - done):
                    engine.step()
            else:
                engine.run(chunk - done)
            done = 0
            if config.record_every:
                snapshot()
            if not engine.r_active.to_numpy()[:R].any():
                break

        if config.record_every:
            snapshot()  # the final state, whatever the step count
        steps = engine.r_steps.to_numpy()[:R].astype(np.int64)
        diverged = engine.r_diverged.to_numpy()[:R].astype(bool)
        ini, end = engine.r_ini_cm.to_numpy()[:R], engine.r_cm.to_numpy()[:R]
        distance = np.hypot(end[:, 0] - ini[:, 0], end[:, 1] - ini[:, 1]) / config.voxel_size
        distance = np.where(diverged, 0.0, distance)
        if engine.r_overflow.to_numpy()[:R].any():  # never seen on paper-sized bodies
            warnings.warn(f"some voxels had more than {MAX_CANDIDATES} self-collision partners; "
                          "the extra ones were ignored", RuntimeWarning, stacklevel=2)
        if config.record_every:  # a stopped robot's later frames repeat its last state: drop them
            pos, tt = np.stack(frames) / config.voxel_size, np.stack(times)
            trajectory = []
            for r in range(R):
                s, n = batch.vox_start[r], batch.vox_count[r]
                keep = np.r_[True, np.diff(tt[:, r]) > 0]
                trajectory.append({"t": tt[keep, r], "pos": pos[keep, s:s + n]})
    elif config.record_every:
        trajectory = [{"t": np.zeros(1), "pos": np.zeros((1, 0, 3))} for _ in range(R)]

    fitness = np.where(diverged | (voxels == 0), 0.0, distance - config.voxel_cost * voxels)
    return SimResult(distance=distance, fitness=fitness, diverged=diverged, voxels=voxels,
                     dt=batch.dt, steps=steps, wall_s=time.perf_counter() - start,
                     compile_s=compile_s, trajectory=trajectory, config=config)
