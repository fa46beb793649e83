"""Campaigns: the paper's evolution statistics at its own number of runs (Figs. 3b and 4b).

Section 3 of the paper compares the feed-forward and the recurrent (LSTM) growth NCA over many
evolution runs: 10 runs per network of 300 x 500 in 2D (Fig. 3b) and 24 per network of
100 x 300 in 3D (Fig. 4b). A campaign is that design, one run folder per (network, seed) under
``data/evolution/``. It is long (about 12 h of a 2-core machine for Fig. 3b, about 100 h for
Fig. 4b), so it is made to be stopped and started again at any point:

* what is finished is read from each run folder's own records (``provenance.json`` says
  ``complete`` and the best robot's trajectory exists), never from file times, so a fresh
  clone redoes nothing;
* an unfinished run resumes from its checkpoint (``softregen.evolve.run``), and a run stopped
  by SIGTERM ends cleanly after its current generation;
* a process writing a run holds an exclusive lock on the folder (``evolve.run_lock``), so two
  processes never write one run;
* runs are handed out unfinished first, then by seed with the networks alternating, so both
  curves grow alike; one per core (``run_local``, or ``make -f data.mk -j2 paper-fig3b``), or as
  whole runs to a Ray cluster (``run_ray``), in sessions of a few generations whose files come
  back to this machine's folders after each session.

The 3D campaign uses the project's robust fitness (``--fitness-rescore 0.2``: the top 20 % of
each generation rescored at three time-step fractions; ``softregen.evolve.RESCORE_RULE``), in
the reference f64 engine, as the paper-scale runs made before it; the 2D one the paper's
preset as ``2d_ff_p300_g500_s0`` ran it.
"""

from __future__ import annotations

import json
import os
import signal
from dataclasses import dataclass, field
from pathlib import Path

from . import evolve, provenance

NETWORKS = ("ff", "lstm")


@dataclass(frozen=True)
class Campaign:
    """The runs of one figure: every network at seeds 0 .. runs_per_network - 1."""

    name: str  # the figure it makes: "fig3b", "fig4b" (or a test's name)
    dim: int  # 2 (sheets) or 3 (bodies)
    prefix: str  # run folders are <prefix>_<network>_p<population>_g<generations>_s<seed>
    population: int  # individuals per generation
    generations: int  # generations per run
    runs_per_network: int  # the paper's number of runs per network (Fig. 3b: 10; Fig. 4b: 24)
    minimum: int  # runs per network the figure needs before its comparison is read (issue 25)
    fitness_rescore: float = 0.0  # 3D: rescore the top fraction (the robust fitness), 0: single run
    networks: tuple = NETWORKS  # the growth networks compared
    overrides: tuple = field(default=())  # further EvolutionConfig settings, as (name, value) pairs

    @classmethod
    def fig3b(cls) -> "Campaign":
        """Fig. 3b: 10 + 10 2D runs of 300 x 500 (the paper's design)."""
        return cls("fig3b", 2, "2d", 300, 500, runs_per_network=10, minimum=10)

    @classmethod
    def fig4b(cls) -> "Campaign":
        """Fig. 4b: 24 + 24 3D runs of 100 x 300 with the voxel cost and the robust fitness."""
        return cls("fig4b", 3, "robust_3d", 100, 300, runs_per_network=24, minimum=6, fitness_rescore=0.2)

    @classmethod
    def tiny(cls, runs_per_network: int = 2, **overrides) -> "Campaign":
        """A toy campaign for tests: 2D, population 6 x 3 generations, 0.01 s simulated."""
        settings = {"sim_time": 0.01, "settle_time": 0.005, **overrides}
        return cls("tiny", 2, "tiny_2d", 6, 3, runs_per_network=runs_per_network, minimum=runs_per_network,
                   overrides=tuple(sorted(settings.items())))

    def config(self, network: str) -> evolve.EvolutionConfig:
        """The EvolutionConfig of this campaign's runs of ``network``."""
        extra = dict(self.overrides)
        if self.fitness_rescore:
            extra.update(fitness_ensemble=3, fitness_rescore=self.fitness_rescore)
        return evolve.EvolutionConfig.paper(self.dim, network, population=self.population,
                                            generations=self.generations, **extra)

    def folder(self, network: str, seed: int) -> str:
        return f"{self.prefix}_{network}_p{self.population}_g{self.generations}_s{seed}"

    def runs(self, runs_per_network: int | None = None) -> list["Run"]:
        """Every run of the design, seed by seed with the networks alternating."""
        n = self.runs_per_network if runs_per_network is None else runs_per_network
        return [Run(self, net, seed) for seed in range(n) for net in self.networks]


CAMPAIGNS = {"fig3b": Campaign.fig3b, "fig4b": Campaign.fig4b}


def campaign(name: str) -> Campaign:
    if name not in CAMPAIGNS:
        raise ValueError(f"unknown campaign {name!r}; known: {', '.join(CAMPAIGNS)}")
    return CAMPAIGNS[name]()


@dataclass(frozen=True)
class Run:
    """One (network, seed) run of a campaign."""

    campaign: Campaign
    network: str
    seed: int

    @property
    def name(self) -> str:
        return self.campaign.folder(self.network, self.seed)

    def path(self, root) -> Path:
        return Path(root) / self.name

    def config(self) -> evolve.EvolutionConfig:
        return self.campaign.config(self.network)


@dataclass(frozen=True)
class RunState:
    """Where a run folder stands, from its own records."""

    generations_done: int  # rows of generations.csv
    complete: bool  # evolution complete and the best robot's trajectory written
    compute_s: float  # seconds of generation compute so far (generations.csv's wall_s less pauses: compute_walls)
    started: bool


def _generation_walls(path: Path) -> list[float]:
    """The wall_s column of a run's generations.csv (empty when there is none); a damaged file
    raises ``files.BadFile`` naming it."""
    from .files import BadFile, load_csv

    csv = path / "generations.csv"
    if not csv.exists():
        return []
    fix = "restore it from git (the run's checkpoint holds its generations)"
    table = load_csv(csv, what="a run's generations table", columns=("wall_s",), fix=fix)
    if table["wall_s"].isna().any():
        raise BadFile(csv, "truncated (a row is cut short)", fix)
    return [float(v) for v in table["wall_s"]]


PAUSE_FACTOR = 10.0  # a generation this many times its neighbours' median wall time held a pause
PAUSE_WINDOW = 21  # the generations around one (itself included) whose median it is held against


def compute_walls(walls) -> "np.ndarray":
    """Each generation's compute, its wall time less any pause: a generation that took more than
    PAUSE_FACTOR times the median of the PAUSE_WINDOW generations around it (a SIGSTOP while a
    benchmark ran, a suspended machine) is counted at that median. Genuine costs change slowly
    (3D bodies shrink over tens of generations; a rescored generation costs at most 1.4x), so
    the rule leaves them alone."""
    import numpy as np
    import pandas as pd

    w = np.asarray(walls, dtype=float)
    if len(w) == 0:
        return w
    median = pd.Series(w).rolling(PAUSE_WINDOW, center=True, min_periods=1).median().to_numpy()
    return np.where(w > PAUSE_FACTOR * median, median, w)


def run_state(run: Run, root) -> RunState:
    path = run.path(root)
    walls = compute_walls(_generation_walls(path))
    prov = path / "provenance.json"
    evolved = prov.exists() and provenance.read_run_record(prov).get("status") == "complete" \
        and not (path / "checkpoint.npz").exists()
    return RunState(len(walls), evolved and (path / "best_trajectory.npz").exists(), float(sum(walls)),
                    (path / "config.json").exists())


def pending(camp: Campaign, root, runs_per_network: int | None = None) -> list[Run]:
    """The runs still to do, unfinished ones first (most generations done first), then the rest in
    the design's order."""
    todo = [(r, run_state(r, root)) for r in camp.runs(runs_per_network)]
    todo = [(r, s) for r, s in todo if not s.complete]
    started = sorted([x for x in todo if x[1].started], key=lambda x: -x[1].generations_done)
    return [r for r, _ in started] + [r for r, s in todo if not s.started]


def finish(path: Path) -> None:
    """What ``softregen grow RUN --out best.vxa --trajectory best_trajectory.npz`` writes for a
    finished run: its best robot as a .vxa, then its trajectory (the campaign's completion mark),
    simulated at the run's own settings."""
    from . import morphology

    result = evolve.load_run(path)
    body = result.best["morphology"][int(result.best["best_generation"])]
    cfg = result.config
    toy = {k: v for k, v in (("sim_time", cfg.sim_time), ("settle_time", cfg.settle_time)) if v is not None}
    vxa = {"sim_time": 1.25, "settle_time": 1.0} if cfg.dim == 2 else {}
    morphology.write_vxa(body, path / "best.vxa", **{**vxa, **toy})
    evolve.save_trajectory(path / "best_trajectory.npz", body, cfg.dim, **toy)


def run_one(run: Run, root, *, progress: bool = False, stop_after: int | None = None) -> RunState:
    """Run (or resume) one run in this process, under its folder's lock, and finish it."""
    path = run.path(root)
    path.mkdir(parents=True, exist_ok=True)
    with evolve.run_lock(path):
        if not run_state(run, root).complete:
            evolve.run(run.config(), run.seed, path, progress=progress, stop_after=stop_after)
            if json.loads((path / "provenance.json").read_text()).get("status") == "complete":
                finish(path)
    return run_state(run, root)


# --- both cores of this machine ---------------------------------------------------------------

def run_or_skip(run: Run, root) -> RunState | None:
    """``run_one``, or None when another process is writing the run (its lock is held): a
    campaign started twice, or on two machines over one folder, shares the runs out."""
    try:
        return run_one(run, root)
    except evolve.RunBusy:
        return None


def _init_worker(threads: int) -> None:
    os.environ["SOFTREGEN_THREADS"] = str(threads)
    os.environ["OMP_NUM_THREADS"] = "1"
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # the parent forwards a stop as SIGTERM


def run_local(camp: Campaign, root, *, jobs: int = 2, runs: list[Run] | None = None,
              runs_per_network: int | None = None) -> list[RunState | None]:
    """Every pending run, ``jobs`` at a time, one process each (one simulator thread each, or
    ``cpu_count`` threads when ``jobs`` is 1); a run another process is writing is skipped (None
    in its place). A SIGTERM or Ctrl-C is passed to the workers, whose runs stop after their
    current generation with their checkpoints."""
    import multiprocessing as mp
    from concurrent.futures import ProcessPoolExecutor

    if jobs < 1:
        raise ValueError(f"jobs must be >= 1, got {jobs}")
    runs = pending(camp, root, runs_per_network) if runs is None else runs
    if not runs:
        return []
    threads = 1 if jobs > 1 else (os.cpu_count() or 1)
    with ProcessPoolExecutor(max_workers=min(jobs, len(runs)), mp_context=mp.get_context("spawn"),
                             initializer=_init_worker, initargs=(threads,)) as pool:
        def stop(signum, frame):
            for p in list(getattr(pool, "_processes", {}).values()):
                p.terminate()  # SIGTERM: evolve stops after the generation under way

        old = {s: signal.signal(s, stop) for s in (signal.SIGTERM, signal.SIGINT)}
        try:
            return list(pool.map(run_or_skip, runs, [root] * len(runs)))
        finally:
            for s, h in old.items():
                signal.signal(s, h)


# --- whole runs on a Ray cluster --------------------------------------------------------------

SHIPPED = ("config.json", "provenance.json", "generations.csv", "best.npz", "best_genome.npz",
           "checkpoint.npz")  # what a session needs to resume a run


def _session(config: dict, seed: int, files: dict, generations: int) -> dict:
    """Runs on a Ray worker: a run folder rebuilt from ``files``, evolved for up to
    ``generations`` more generations (finished if it completes), and every file of it returned."""
    import tempfile

    with tempfile.TemporaryDirectory() as t:
        out = Path(t) / "run"
        out.mkdir()
        for name, data in files.items():
            (out / name).write_bytes(data)
        evolve.run(evolve.EvolutionConfig.from_dict(config), seed, out, progress=False, stop_after=generations,
                   backend_info={"name": "local", "on": "ray worker (softregen.campaign.run_ray)"})
        if json.loads((out / "provenance.json").read_text()).get("status") == "complete":
            finish(out)
        return {p.name: p.read_bytes() for p in out.iterdir() if p.is_file()}


def _write_back(path: Path, files: dict) -> None:
    """A session's files into the run folder: the checkpoint last, files it no longer has removed."""
    for name in sorted(files, key=lambda n: n == "checkpoint.npz"):
        provenance.atomic_write_bytes(path / name, files[name])
    for name in SHIPPED:
        if name not in files:
            (path / name).unlink(missing_ok=True)


def run_ray(camp: Campaign, root, *, address: str, runs: list[Run] | None = None, session_generations: int = 10,
            runs_per_network: int | None = None, progress: bool = True) -> list[RunState | None]:
    """Every pending run on the Ray cluster at ``address``, as many at once as it has CPUs (one
    CPU and one simulator thread each). Each run goes out in sessions of ``session_generations``
    generations; after each, its files are written into this machine's run folder, so stopping
    the driver loses at most one session per run. The driver holds each run's lock; a run another
    process writes is skipped (None in its place)."""
    from .backends import _import_ray

    if session_generations < 1:
        raise ValueError(f"session_generations must be >= 1, got {session_generations}")
    ray = _import_ray()
    runs = pending(camp, root, runs_per_network) if runs is None else runs
    if not runs:
        return []
    owns = not ray.is_initialized()
    handlers = {s: signal.getsignal(s) for s in (signal.SIGTERM, signal.SIGINT)}  # ray.init installs its own
    if owns:
        ray.init(address=address, log_to_driver=False,
                 runtime_env={"env_vars": {"SOFTREGEN_THREADS": "1", "OMP_NUM_THREADS": "1"}})
    try:
        return _run_on_ray(ray, camp, root, runs, session_generations, progress)
    finally:
        if owns:
            ray.shutdown()
        for s, h in handlers.items():
            signal.signal(s, h)


def _run_on_ray(ray, camp: Campaign, root, runs: list[Run], session_generations: int,
                progress: bool) -> list[RunState | None]:
    import contextlib

    remote = ray.remote(num_cpus=1)(_session)
    skipped = set()
    with contextlib.ExitStack() as locks:
        busy = {}
        for r in runs:
            path = r.path(root)
            try:
                locks.enter_context(evolve.run_lock(path))
            except evolve.RunBusy:  # another process writes it: skipped, as run_local does
                skipped.add(r.name)
                continue
            busy[_submit(remote, r, path, session_generations)] = r
        while busy:
            done, _ = ray.wait(list(busy), num_returns=1)
            r = busy.pop(done[0])
            path = r.path(root)
            _write_back(path, ray.get(done[0]))
            state = run_state(r, root)
            if progress:
                print(f"{r.name}: {state.generations_done} of {camp.generations} generations"
                      + (", complete" if state.complete else ""), flush=True)
            if not state.complete:
                busy[_submit(remote, r, path, session_generations)] = r
    return [None if r.name in skipped else run_state(r, root) for r in runs]


def _submit(remote, r: Run, path: Path, generations: int):
    files = {n: (path / n).read_bytes() for n in SHIPPED if (path / n).exists()}
    return remote.remote(r.config().to_dict(), r.seed, files, generations)


# --- status -----------------------------------------------------------------------------------

PACE_WINDOW = 20  # the generations of an unfinished run whose compute sets its pace in status


def status(camp: Campaign, root, runs_per_network: int | None = None):
    """One row per run of the design: generations done, compute hours spent, the estimate of the
    hours left; and the campaign's total. A run's hours left follow the cost profile of the
    complete runs (3D generations are dearest early, while the bodies are large), scaled to the
    run's own pace: each complete peer's compute after generation g, times the run's compute over
    its last PACE_WINDOW generations over the peer's over the same generations; the median over
    the peers of its network (else of all). A run whose bodies stay larger than its peers' is so
    expected to stay dearer. A run not started: the median total of those peers. Compute is one
    core's (one simulator thread per run), pauses left out (``compute_walls``)."""
    import numpy as np
    import pandas as pd

    rows, walls, paces = [], {}, {}
    for r in camp.runs(runs_per_network):
        s = run_state(r, root)
        if s.started and not s.complete and s.generations_done:
            paces[r.name] = compute_walls(_generation_walls(r.path(root)))[-PACE_WINDOW:]
        rows.append({"campaign": camp.name, "run": r.name, "network": r.network, "seed": r.seed,
                     "state": "complete" if s.complete else "unfinished" if s.started else "not started",
                     "generation": s.generations_done, "of": camp.generations,
                     "hours_spent": round(s.compute_s / 3600, 2)})
        if s.complete:
            walls.setdefault(r.network, []).append(compute_walls(_generation_walls(r.path(root))))
    every = [w for ws in walls.values() for w in ws]
    for row in rows:
        peers = walls.get(row["network"]) or every
        left = None
        if row["state"] == "complete":
            left = 0.0
        elif peers:
            g = row["generation"]
            own = paces.get(row["run"])
            lefts = [w[g:].sum() * own.sum() / w[g - len(own):g].sum()
                     for w in peers if own is not None and w[g - len(own):g].sum() > 0]
            left = float(np.median(lefts if lefts else [w.sum() for w in peers])) / 3600
        row["hours_left"] = None if left is None else round(left, 2)
    return pd.DataFrame(rows)


def summary(table) -> str:
    """One line per campaign: runs complete per network, hours spent and left."""
    lines = []
    for name, t in table.groupby("campaign", sort=False):
        done = t[t["state"] == "complete"].groupby("network").size().reindex(list(t["network"].unique()), fill_value=0)
        per = t.groupby("network").size()
        counts = ", ".join(f"{net} {done[net]} of {per[net]}" for net in done.index)
        left = t["hours_left"]
        est = f"about {left.sum():.0f} core-hours left" if left.notna().all() else \
            f"{left.isna().sum()} runs not yet estimated (no complete run to go by)"
        lines.append(f"campaign {name}: runs complete {counts}; {t['hours_spent'].sum():.1f} core-hours spent, {est}")
    return "\n".join(lines)

