"""``simulate``: a batch of side-view bodies, each in its own pymunk space, across worker processes."""

from __future__ import annotations

import atexit
import math
import multiprocessing
import os
import signal
import threading
import time
from concurrent.futures import ProcessPoolExecutor
from concurrent.futures.process import BrokenProcessPool

import numpy as np

from ..morphology import largest_component, validate_batch
from ..sim.api import SettingError, SimResult
from .config import SideConfig
from .lattice import build, side_grid
from .world import CHECK_EVERY, World

_POOL: dict = {"workers": 0, "pool": None}


def simulate_one(m, config: SideConfig) -> dict:
    """One body from rest to ``config.sim_time``: distance, divergence, steps, and the trajectory
    if ``config.record_every``. An empty body takes no steps and travels 0. With
    ``config.largest_piece_only`` the body is its largest face-joined piece
    (``morphology.largest_component``: ties go to the first in raster order)."""
    if config.largest_piece_only:
        m = largest_component(m)
    lattice = build(m, voxel_size=config.voxel_size, voxel_mass=config.voxel_mass, bond_damping=config.bond_damping)
    out = {"distance": 0.0, "diverged": False, "voxels": lattice.n_voxels, "dt": 0.0, "steps": 0, "trajectory": None}
    if config.record_every:
        out["trajectory"] = {"t": np.zeros(1), "pos": lattice.position[None].copy(), "quads": lattice.quads,
                             "cell_type": lattice.cell_type}
    if not lattice.n_voxels:
        return out
    world = World(lattice, config)
    n_steps = max(1, math.ceil(config.sim_time / world.dt - 1e-9))
    frames, times = [world.state()[0]], [0.0]
    # the centre of mass is taken at the start of the first step after the settle time, as softregen.sim does
    settled = min(n_steps, math.floor(config.settle_time / world.dt) + 1)
    begin = None
    chunk = config.record_every or CHECK_EVERY
    diverged = False
    while world.steps < n_steps:
        todo = min(chunk - world.steps % chunk, n_steps - world.steps)
        if begin is None:
            if world.steps == settled:
                begin = world.centre_of_mass()
            else:
                todo = min(todo, settled - world.steps)
        world.step(todo)
        if world.steps % chunk and world.steps < n_steps:
            continue  # stopped at the settle time, not at a chunk's end
        if config.record_every:
            frames.append(world.state()[0])
            times.append(world.t)
        if (config.record_every == 0 or world.steps % CHECK_EVERY < chunk) and world.diverged():
            diverged = True
            break
    if not diverged:
        diverged = world.diverged()
    if begin is None:
        begin = world.centre_of_mass()
    out.update(dt=world.dt, steps=world.steps, diverged=diverged,
               distance=0.0 if diverged else float(abs(world.centre_of_mass()[0] - begin[0])))
    if config.record_every:
        out["trajectory"] = {"t": np.array(times), "pos": np.stack(frames), "quads": lattice.quads,
                             "cell_type": lattice.cell_type}
    return out


def _run_chunk(items, config):
    return [(i, simulate_one(m, config)) for i, m in items]


def _worker_start(parent: int):
    """In each worker: leave Ctrl-C and SIGTERM to the parent, and exit within a second of the
    parent's death (a killed notebook kernel runs no atexit, and its workers would otherwise wait
    for work forever, holding the kernel's stdout open)."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_IGN)

    def watch():
        while os.getppid() == parent:
            time.sleep(1.0)
        os._exit(0)

    threading.Thread(target=watch, daemon=True, name="parent-watch").start()


def default_workers() -> int:
    """``SOFTREGEN_THREADS`` if set (as for softregen.sim), else every core."""
    n = os.environ.get("SOFTREGEN_THREADS")
    if n:
        if not (n.isdigit() and int(n) >= 1):
            raise SettingError(f"SOFTREGEN_THREADS={n!r}; use a whole number of CPU threads >= 1")
        return int(n)
    return os.cpu_count() or 1


def _pool(workers: int) -> ProcessPoolExecutor:
    if _POOL["workers"] != workers:
        shutdown()
        # spawn: a fresh interpreter, never a fork of a parent that holds torch or taichi threads
        _POOL["pool"] = ProcessPoolExecutor(workers, mp_context=multiprocessing.get_context("spawn"),
                                            initializer=_worker_start, initargs=(os.getpid(),))
        _POOL["workers"] = workers
    return _POOL["pool"]


def shutdown():
    """Stop the worker processes (they are started again when needed)."""
    if _POOL["pool"] is not None:
        _POOL["pool"].shutdown(cancel_futures=True)
    _POOL.update(workers=0, pool=None)


atexit.register(shutdown)


def _chunks(cost: np.ndarray, n: int) -> list[np.ndarray]:
    """Indices in ``n`` groups of similar total cost: the costliest first, each to the lightest group."""
    groups, load = [[] for _ in range(n)], np.zeros(n)
    for i in np.argsort(-cost, kind="stable"):
        k = int(np.argmin(load))
        groups[k].append(int(i))
        load[k] += cost[i]
    return [np.array(sorted(g)) for g in groups if g]


def simulate(morphologies, config: SideConfig | None = None, *, workers: int | None = None) -> SimResult:
    """Simulate every body of ``morphologies`` ((1, Y, X) sheets, stood up: y is height) in the
    side-view world, each in its own pymunk space; ``workers`` processes share the batch
    (default ``default_workers()``; 1 runs in this process). The results do not depend on
    ``workers`` or on the rest of the batch. A body that diverges gets distance and fitness 0
    with ``diverged`` set; an empty body takes no steps and gets 0.

    Returns the ``softregen.sim`` ``SimResult``: ``distance`` is the centre of mass's travel
    along the floor (|x| from the first step after the settle time to the end), in voxel
    lengths; with ``record_every`` each ``trajectory`` entry holds ``t``, the corner positions
    ``pos`` (frames, corners, 2), ``quads`` (each voxel's four corners) and ``cell_type``."""
    start = time.perf_counter()
    config = config or SideConfig.side_2d()
    ms = validate_batch(morphologies)
    for m in ms:
        side_grid(m)  # refuse a 3D body before any work starts
    workers = default_workers() if workers is None else int(workers)
    if workers < 1:
        raise ValueError(f"workers must be >= 1, got {workers}")
    # cost ~ voxels x steps; bone shortens the step about sqrt(5)-fold
    size = np.array([np.count_nonzero(m) for m in ms], dtype=np.float64)
    cost = size * np.array([math.sqrt(5.0) if (m == 2).any() else 1.0 for m in ms])
    todo = np.flatnonzero(size > 0)
    results: dict = {}
    if workers == 1 or len(todo) < 2:
        results = dict(_run_chunk([(int(i), ms[i]) for i in todo], config))
    else:
        pool = _pool(workers)
        # a few chunks per worker, so that one slow chunk does not leave the others idle
        groups = _chunks(cost[todo], min(len(todo), 4 * workers))
        futures = [pool.submit(_run_chunk, [(int(todo[j]), ms[todo[j]]) for j in g], config) for g in groups]
        try:
            for f in futures:
                results.update(f.result())
        except BrokenProcessPool:
            shutdown()
            raise RuntimeError("softregen.sim2d: a worker process died (a script read from stdin cannot start "
                               "workers: save it to a file, or pass workers=1)") from None
    empty = simulate_one(np.zeros((1, 1, 1), dtype=np.uint8), config)
    rows = [results.get(i, {**empty, "voxels": 0}) for i in range(len(ms))]
    distance = np.array([r["distance"] for r in rows], dtype=np.float64)
    diverged = np.array([r["diverged"] for r in rows], dtype=bool)
    voxels = np.array([r["voxels"] for r in rows], dtype=np.int64)
    fitness = np.where(diverged | (voxels == 0), 0.0, distance - config.voxel_cost * voxels)
    return SimResult(distance=distance, fitness=fitness, diverged=diverged, voxels=voxels,
                     dt=np.array([r["dt"] for r in rows]), steps=np.array([r["steps"] for r in rows], dtype=np.int64),
                     wall_s=time.perf_counter() - start, compile_s=0.0,
                     trajectory=[r["trajectory"] for r in rows] if config.record_every else None, config=config)
