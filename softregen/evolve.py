"""Evolution runs: growth NCAs evolved by the GA for locomotion (paper section 3, Figs. 3-4).

One run is an ``EvolutionConfig`` plus a seed. Every generation it grows the whole
population (``softregen.growth``), evaluates the bodies (``softregen.backends``: distance
travelled, minus the voxel cost in 3D; empty bodies 0), logs statistics, and hands the
fitness to the GA (``softregen.ga``). After each generation it writes a checkpoint
atomically; a run killed at any point and started again with the same folder continues from
the last checkpoint and ends with exactly the results of an uninterrupted run.

The simulator is deterministic, so nothing is simulated twice in a generation: identical
bodies (common, since children differ from their parents by small mutations) are simulated
once, and elites keep the results they were evaluated with (``reevaluate_elites`` turns
that off; the results are the same, only slower).

The run folder::

    config.json            the EvolutionConfig, seed, growth settings and fitness function
    provenance.json        code version, machine, backend, wall time of every session
    generations.csv        one row per generation: best, mean, quantiles, counts, timings
    best.npz               per generation: best fitness, distance, morphology and genome id
                           (into a table of distinct genomes); the best-ever development
    best_genome.npz        the best-ever genome with its growth settings (softregen grow)
    checkpoint.npz         everything needed to continue (removed once the run is complete)
    final_population.npz   the last generation: genomes, fitness, morphologies

Presets: ``paper_2d`` (population 300, 500 generations, sigma 0.03) and ``paper_3d``
(population 100, top 20 %, 300 generations, sigma 0.1 as in the authors' code; the paper's
text says 0.03). DESIGN.md leaves two numbers open; we take them from the authors' code:
2D elitism 1 (their 2D GA) and 3D elitism 20 = the whole top 20 % (their 3D GA). The 2D
truncation is not given anywhere for population 300; we use the top 20 % (60), as in 3D.

Empty bodies score 0, as the paper says; the authors' 3D code gave them -20 instead, which
keeps a small 3D population from settling on the empty body when every grown body's voxel
cost exceeds its distance (``empty_fitness=-20`` reproduces that).

Simulation shortcut: by default the simulator ends a body's settling phase as soon as the
body is at rest (``SimConfig.settle_early``), which skips most of the 2D runs' 1 s settle
(the sheets lie on the floor from the start) and changes fitness only at the level of the
residual settling motion; ``settle_early=False`` simulates the full settle as Voxelyze did.
"""

from __future__ import annotations

import contextlib
import io
import json
import os
import time
from dataclasses import asdict, dataclass, fields, replace
from pathlib import Path

import numpy as np

from . import files, ga, growth, provenance
from .backends import WORLDS, Evaluation, LocalBackend, make_fitness

TRUNCATION_FRACTION = 0.2  # top 20 % become parents (paper, 3D; our choice for 2D)
TIMING_COLUMNS = ("grow_s", "eval_s", "wall_s")  # the only columns that differ between reruns


@dataclass(frozen=True)
class EvolutionConfig:
    """One evolution experiment; presets ``paper_2d``, ``paper_3d`` and ``tiny``."""

    dim: int = 2  # 2 (7x7 sheets) or 3 (7x7x7 bodies)
    network: str = "ff"  # growth NCA update network: "ff" or "lstm"
    population: int = 300  # individuals per generation
    generations: int = 500  # generations to run
    truncation: int = 60  # the top T are parents
    elitism: int = 1  # the top M pass on unchanged
    sigma: float = 0.03  # mutation strength over the flattened weights
    init_scale: float = 0.1  # initial weights N(0, 1) * init_scale
    fitness: str = "simulator"  # "simulator" (softregen.sim) or "stand-in" (tests, toys)
    sim_time: float | None = None  # simulator only: override the simulated time (toy runs)
    settle_time: float | None = None  # simulator only: override the settle time (toy runs)
    settle_early: bool = True  # simulator only: end settling once the body rests (sim shortcut)
    empty_fitness: float = 0.0  # fitness of a body with no voxels (paper: 0; authors' 3D code: -20)
    reevaluate_elites: bool = False  # re-simulate elites (the simulator is deterministic)
    fitness_ensemble: int = 1  # simulator only: runs per body at dt_frac 0.9, 0.895, ... (1: the paper's single run)
    fitness_reduce: str = "median"  # simulator only: how an ensemble's runs make the fitness (median, min, mean)
    fitness_rescore: float = 0.0  # simulator only: rescore only the top fraction by the whole ensemble (0: every body)
    sim_precision: str = "f64"  # simulator only: SimConfig.precision, "f64" (the reference) or "f32" (faster)
    world: str = "floor"  # simulator only: "floor" (the paper's: sheets on Voxelyze's floor) or "side" (softregen.sim2d, 2D)

    def __post_init__(self):
        growth.GrowthConfig.paper(self.dim, self.network)  # validates dim and network
        self.ga_params()  # validates the GA numbers
        if self.generations < 0:
            raise ValueError(f"generations must be >= 0, got {self.generations}")
        if self.fitness not in ("simulator", "stand-in"):
            raise ValueError(f"fitness must be 'simulator' or 'stand-in', got {self.fitness!r}")
        if self.fitness_ensemble != 1 or self.fitness_reduce != "median" or self.fitness_rescore != 0:
            if self.fitness != "simulator":
                raise ValueError("fitness_ensemble, fitness_reduce and fitness_rescore apply to the simulator fitness only")
            make_fitness("simulator", self.dim, ensemble=self.fitness_ensemble, reduce=self.fitness_reduce)
        if not 0 <= self.fitness_rescore <= 1:
            raise ValueError(f"fitness_rescore must be a fraction in [0, 1], got {self.fitness_rescore!r}")
        if self.fitness_rescore and self.fitness_ensemble < 2:
            raise ValueError("fitness_rescore needs fitness_ensemble >= 2 (the runs of a rescored body)")
        if self.sim_precision not in ("f64", "f32"):
            raise ValueError(f"sim_precision must be 'f64' or 'f32', got {self.sim_precision!r}")
        if self.sim_precision != "f64" and self.fitness != "simulator":
            raise ValueError("sim_precision applies to the simulator fitness only")
        if self.world not in WORLDS:
            raise ValueError(f"world must be one of {', '.join(WORLDS)}, got {self.world!r}")
        if self.world == "side":
            if self.fitness != "simulator":
                raise ValueError("world applies to the simulator fitness only")
            if self.dim != 2:
                raise ValueError("the side-view world takes 2D bodies only (dim 2)")
            if self.sim_precision != "f64":
                raise ValueError("sim_precision is a setting of the paper's floor world (softregen.sim) only")
            if not self.settle_early:
                raise ValueError("the full settle (settle_early=False) is a setting of the paper's floor world only")

    @staticmethod
    def _selection(dim: int, population: int) -> tuple[int, int]:
        t = max(1, round(TRUNCATION_FRACTION * population))
        m = 1 if dim == 2 else min(t, population - 1)
        return t, min(m, population - 1)

    @classmethod
    def paper_2d(cls, network: str = "ff", population: int = 300, generations: int = 500,
                 **overrides) -> "EvolutionConfig":
        t, m = cls._selection(2, population)
        return cls(dim=2, network=network, population=population, generations=generations,
                   truncation=t, elitism=m, sigma=0.03, **overrides)

    @classmethod
    def paper_3d(cls, network: str = "ff", population: int = 100, generations: int = 300,
                 **overrides) -> "EvolutionConfig":
        t, m = cls._selection(3, population)
        return cls(dim=3, network=network, population=population, generations=generations,
                   truncation=t, elitism=m, sigma=0.1, **overrides)

    @classmethod
    def paper(cls, dim: int, network: str = "ff", population: int | None = None,
              generations: int | None = None, **overrides) -> "EvolutionConfig":
        """The paper preset for ``dim``; a changed population rescales truncation and elitism."""
        if dim not in (2, 3):
            raise ValueError(f"dim must be 2 or 3, got {dim!r}")
        kw = {k: v for k, v in (("population", population), ("generations", generations)) if v is not None}
        return (cls.paper_2d if dim == 2 else cls.paper_3d)(network, **kw, **overrides)

    @classmethod
    def tiny(cls, dim: int = 2, network: str = "ff", fitness: str = "stand-in") -> "EvolutionConfig":
        """A few seconds' run for tests and SCALE=tiny notebooks."""
        return cls.paper(dim, network, population=12, generations=4, fitness=fitness)

    def replace(self, **changes) -> "EvolutionConfig":
        return replace(self, **changes)

    def to_dict(self) -> dict:
        return asdict(self)

    @classmethod
    def from_dict(cls, d: dict) -> "EvolutionConfig":
        known = {f.name for f in fields(cls)}
        unknown = set(d) - known
        if unknown:
            raise ValueError(f"unknown EvolutionConfig fields {sorted(unknown)}")
        return cls(**d)

    def growth_config(self) -> growth.GrowthConfig:
        return growth.GrowthConfig.paper(self.dim, self.network)

    def ga_params(self) -> ga.GAParams:
        return ga.GAParams(population=self.population, truncation=self.truncation,
                           elitism=self.elitism, sigma=self.sigma, init_scale=self.init_scale)

    def make_fitness(self):
        """The fitness every body gets (with ``fitness_rescore``: the single run at dt_frac 0.9)."""
        if self.fitness == "stand-in":
            return make_fitness("stand-in", self.dim)
        ensemble = 1 if self.fitness_rescore else self.fitness_ensemble
        return make_fitness("simulator", self.dim, sim_overrides=self._sim_overrides(), ensemble=ensemble,
                            reduce=self.fitness_reduce, **self._world())

    def _world(self) -> dict:
        return {} if self.world == "floor" else {"world": self.world}

    def _sim_overrides(self) -> dict:
        overrides = {k: v for k, v in (("sim_time", self.sim_time), ("settle_time", self.settle_time))
                     if v is not None}
        if self.world == "side":  # the side-view world has no settling shortcut and one engine
            return overrides
        overrides["settle_early"] = self.settle_early
        if self.sim_precision != "f64":  # the reference engine's runs keep the overrides they had
            overrides["precision"] = self.sim_precision
        return overrides

    def rescore_fitnesses(self) -> list:
        """With ``fitness_rescore``: one single-run fitness per further ensemble member
        (dt_frac 0.895, 0.89, ...), run on the bodies that ``rescore_top`` picks."""
        if not self.fitness_rescore:
            return []
        full = make_fitness("simulator", self.dim, sim_overrides=self._sim_overrides(),
                            ensemble=self.fitness_ensemble, reduce=self.fitness_reduce, **self._world())
        return [make_fitness("simulator", self.dim, sim_overrides={
            **self._sim_overrides(), "dt_frac": full.sim_config(k).dt_frac}, **self._world())
            for k in range(1, self.fitness_ensemble)]

    def rescore_count(self) -> int:
        """How many top-ranked individuals must hold a rescored fitness (0: no rescoring)."""
        return max(1, round(self.fitness_rescore * self.population)) if self.fitness_rescore else 0

    def describe_fitness(self) -> dict:
        """The fitness function as config.json records it, with the rescoring rule if any."""
        d = self.make_fitness().describe()
        if self.fitness_rescore:
            full = make_fitness("simulator", self.dim, sim_overrides=self._sim_overrides(),
                                ensemble=self.fitness_ensemble, reduce=self.fitness_reduce, **self._world())
            d["rescore"] = {
                "fraction": self.fitness_rescore, "top": self.rescore_count(), "runs": self.fitness_ensemble,
                "reduce": self.fitness_reduce,
                "dt_frac": [full.sim_config(k).dt_frac for k in range(self.fitness_ensemble)],
                "rule": RESCORE_RULE}
        return d


RESCORE_RULE = (
    "every body is simulated once at dt_frac 0.9; then, repeatedly, every body ranked in the top "
    "`top` that holds only that single-run fitness is re-simulated at the further dt fractions and "
    "scored by the reduce (median) of all its runs, until the top `top` all hold rescored fitness; "
    "bodies outside it keep their single-run fitness; an elite keeps the fitness (and rescored "
    "status) it was selected with; identical bodies share one score; empty bodies are not rescored")


class RunFolderError(ValueError):
    """The output folder holds something other than this run."""


class RunBusy(RunFolderError):
    """Another process is writing the run folder (it holds the folder's lock)."""


_HELD: dict = {}  # run folder -> [open folder descriptor, depth]: the locks this process holds


@contextlib.contextmanager
def run_lock(out):
    """Hold an exclusive lock on run folder ``out`` (an flock of the folder itself, which the
    system releases when the process ends, however it ends, and which leaves no file behind) for
    as long as the block runs; a second process gets ``RunBusy`` at once. Re-entrant within one
    process."""
    import fcntl

    out = Path(out).resolve()
    if out in _HELD:
        _HELD[out][1] += 1
    else:
        out.mkdir(parents=True, exist_ok=True)
        fd = os.open(out, os.O_RDONLY)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            os.close(fd)
            raise RunBusy(f"{out} is being written by another process (it holds the folder's lock); "
                          "wait for it to finish or stop it (SIGTERM stops a run after its generation)") from None
        _HELD[out] = [fd, 1]
    try:
        yield out
    finally:
        _HELD[out][1] -= 1
        if not _HELD[out][1]:
            fd = _HELD.pop(out)[0]
            fcntl.flock(fd, fcntl.LOCK_UN)
            os.close(fd)


# --- the files of a run folder ---------------------------------------------------------------

def _npz_bytes(**arrays) -> bytes:
    buf = io.BytesIO()
    np.savez_compressed(buf, **arrays)
    return buf.getvalue()


# What to do about a bad file of a run folder (the messages of softregen.files).
RESTART = "delete it to restart the run from generation 0, or restore it from git"
RESTORE = "restore it from git, or start the run again in a new --out folder"
BEST_KEYS = ("generation", "fitness", "distance", "morphology", "genome_id", "genomes")
CHECKPOINT_KEYS = ("generation", "seed", "rows", "best_fitness", "best_distance", "best_morphology",
                   "best_genome_id", "genomes", "elapsed_s")
# A checkpoint holds the GA's state either as the fitness history, from which ga.replay rebuilds
# it exactly (the format runs write: a 300-genome 2D LSTM population is 30 MB, its fitness over
# 500 generations about 1 MB), or whole (the format of runs begun before it, which keep it).
STATE_KEYS = ("population", "fitness", "parents", "elite")


def _load_npz(path: Path, what: str = "a .npz archive", keys=(), fix: str = "") -> dict:
    return files.load_npz(path, what=what, keys=keys, fix=fix)


def load_checkpoint_arrays(out) -> dict:
    """The arrays of a run folder's checkpoint.npz (a bad file raises files.BadFile saying what to do)."""
    path = Path(out) / "checkpoint.npz"
    z = _load_npz(path, "an evolution checkpoint", CHECKPOINT_KEYS, RESTART)
    if "fitness_history" not in z and not all(k in z for k in STATE_KEYS):
        raise files.BadFile(path, "holds neither the GA's fitness history nor its state", RESTART)
    return z


def checkpoint_state(z: dict, config: "EvolutionConfig") -> ga.GAState:
    """The GA state a checkpoint's arrays ``z`` hold, replayed from its fitness history (or read
    whole from a checkpoint of the older format)."""
    path = "checkpoint.npz"
    if "fitness_history" in z:
        hist = np.asarray(z["fitness_history"], dtype=np.float64).reshape(-1, config.population)
        state = ga.replay(config.ga_params(), config.growth_config().num_params, int(z["seed"]), hist)
        if state.generation != int(z["generation"]):
            raise files.BadFile(path, f"its fitness history has {state.generation} generations, "
                                      f"its record {int(z['generation'])}", RESTART)
        return state
    return ga.GAState(generation=int(z["generation"]), population=z["population"], fitness=z["fitness"],
                      parents=z["parents"], elite=z["elite"], seed=int(z["seed"]))


@dataclass
class _Progress:
    """What a run has accumulated: restored from and saved to the checkpoint."""

    state: ga.GAState
    rows: list  # one dict per finished generation
    best_fitness: list
    best_distance: list
    best_morphology: list  # per generation (Z, Y, X) uint8
    best_genome_id: list  # per generation, index into genomes
    genomes: list  # distinct best genomes, (num_params,) float32 each
    elapsed_s: float  # wall time of all sessions so far
    known_distance: np.ndarray | None = None  # (P,) distance of the elites carried over, NaN else
    known_diverged: np.ndarray | None = None  # (P,) their divergence flags
    known_single: np.ndarray | None = None  # (P,) the elites' single-run fitness (fitness_rescore), NaN else
    known_rescored: np.ndarray | None = None  # (P,) does an elite's fitness come from rescoring
    fitness_history: list | None = None  # (P,) fitness told to the GA per generation; None: a run of
    # the older checkpoint format, which keeps writing the whole state


def _genome_id(p: _Progress, genome: np.ndarray) -> int:
    if p.genomes and np.array_equal(p.genomes[-1], genome):
        return len(p.genomes) - 1
    for i in range(len(p.genomes) - 1, -1, -1):
        if np.array_equal(p.genomes[i], genome):
            return i
    p.genomes.append(genome.copy())
    return len(p.genomes) - 1


def _save_checkpoint(out: Path, p: _Progress, shape, num_params: int):
    s = p.state
    if p.fitness_history is not None:
        state = {"fitness_history": np.asarray(p.fitness_history, dtype=np.float64).reshape(-1, len(s.population))}
    else:
        state = {"population": s.population, "fitness": s.fitness, "parents": s.parents, "elite": s.elite}
    data = _npz_bytes(
        generation=np.int64(s.generation), seed=np.int64(s.seed), **state,
        rows=np.frombuffer(json.dumps(p.rows).encode(), dtype=np.uint8),
        best_fitness=np.asarray(p.best_fitness, dtype=np.float64),
        best_distance=np.asarray(p.best_distance, dtype=np.float64),
        best_morphology=np.asarray(p.best_morphology, dtype=np.uint8).reshape(-1, *shape),
        best_genome_id=np.asarray(p.best_genome_id, dtype=np.int64),
        genomes=np.asarray(p.genomes, dtype=np.float32).reshape(-1, num_params),
        elapsed_s=np.float64(p.elapsed_s),
        known_distance=_known(p.known_distance, len(s.population), np.nan),
        known_diverged=_known(p.known_diverged, len(s.population), False),
        known_single=_known(p.known_single, len(s.population), np.nan),
        known_rescored=_known(p.known_rescored, len(s.population), False))
    provenance.atomic_write_bytes(out / "checkpoint.npz", data)


def _load_checkpoint(out: Path, config: "EvolutionConfig") -> _Progress:
    z = load_checkpoint_arrays(out)
    try:
        rows = json.loads(z["rows"].tobytes().decode())
    except (ValueError, UnicodeDecodeError) as e:
        raise files.BadFile(out / "checkpoint.npz", f"its generation table does not read ({e})", RESTART) from None
    state = checkpoint_state(z, config)
    history = list(np.asarray(z["fitness_history"], dtype=np.float64)) if "fitness_history" in z else None
    return _Progress(state=state, rows=rows,
                     best_fitness=list(z["best_fitness"]), best_distance=list(z["best_distance"]),
                     best_morphology=list(z["best_morphology"]),
                     best_genome_id=[int(i) for i in z["best_genome_id"]],
                     genomes=list(z["genomes"]), elapsed_s=float(z["elapsed_s"]),
                     known_distance=z.get("known_distance"), known_diverged=z.get("known_diverged"),
                     known_single=z.get("known_single"), known_rescored=z.get("known_rescored"),
                     fitness_history=history)


def _known(values, n: int, fill):
    return np.full(n, fill) if values is None else np.asarray(values)


def _write_views(out: Path, p: _Progress, gcfg: growth.GrowthConfig):
    """The human-facing files, rewritten from the checkpointed progress."""
    import pandas as pd

    provenance.atomic_write_text(out / "generations.csv", pd.DataFrame(p.rows).to_csv(index=False))
    arrays = dict(generation=np.arange(len(p.best_fitness)),
                  fitness=np.asarray(p.best_fitness, dtype=np.float64),
                  distance=np.asarray(p.best_distance, dtype=np.float64),
                  morphology=np.asarray(p.best_morphology, dtype=np.uint8).reshape(-1, *gcfg.body_shape),
                  genome_id=np.asarray(p.best_genome_id, dtype=np.int64),
                  genomes=np.asarray(p.genomes, dtype=np.float32).reshape(-1, gcfg.num_params))
    if p.best_fitness:
        g = int(np.argmax(p.best_fitness))  # first generation reaching the best-ever fitness
        dev = growth.grow_one(p.genomes[p.best_genome_id[g]], gcfg, history=True)
        arrays.update(best_generation=np.int64(g), best_genome=p.genomes[p.best_genome_id[g]],
                      history_types=dev.types[0], history_alpha=dev.alpha[0])
        save_genome(out / "best_genome.npz", p.genomes[p.best_genome_id[g]], gcfg,
                    fitness=p.best_fitness[g], generation=g)
    provenance.atomic_write_bytes(out / "best.npz", _npz_bytes(**arrays))


def save_genome(path, genome, gcfg: growth.GrowthConfig, **info) -> Path:
    """A self-describing genome file: the weights plus the growth settings they belong to."""
    return provenance.atomic_write_bytes(Path(path), _npz_bytes(
        genome=np.asarray(genome, dtype=np.float32),
        growth=np.frombuffer(json.dumps(gcfg.to_dict()).encode(), dtype=np.uint8),
        info=np.frombuffer(json.dumps(provenance.to_jsonable(info)).encode(), dtype=np.uint8)))


def load_genome(path) -> tuple[np.ndarray, growth.GrowthConfig, dict]:
    """Read a genome file written by ``save_genome`` (e.g. a run's best_genome.npz)."""
    path = Path(path)
    if not path.exists():
        raise FileNotFoundError(f"{path}: no such genome file")
    z = _load_npz(path, "a genome file written by softregen evolve", ("genome", "growth"))
    try:
        gcfg = growth.GrowthConfig(**json.loads(z["growth"].tobytes().decode()))
        info = json.loads(z["info"].tobytes().decode()) if "info" in z else {}
        genome = z["genome"]
    except (KeyError, ValueError, TypeError, OSError) as e:
        raise ValueError(f"{path}: not a genome file written by softregen evolve ({e})") from None
    if genome.shape != (gcfg.num_params,):
        raise ValueError(f"{path}: genome has {genome.shape} weights, its growth settings need {gcfg.num_params}")
    return genome, gcfg, info


def _stats_row(gen: int, ev: Evaluation, bodies: np.ndarray, best_so_far: float, n_eval: int,
               n_unique: int, grow_s: float, eval_s: float, wall_s: float) -> dict:
    f = ev.fitness
    voxels = (bodies.reshape(len(bodies), -1) > 0).sum(1)
    b = int(ga.ranking(f)[0])
    q = np.quantile(f, [0.1, 0.25, 0.5, 0.75, 0.9])
    return {"generation": gen, "best": float(f[b]), "mean": float(f.mean()), "std": float(f.std()),
            "min": float(f.min()), "q10": float(q[0]), "q25": float(q[1]), "median": float(q[2]),
            "q75": float(q[3]), "q90": float(q[4]), "best_so_far": float(max(best_so_far, f[b])),
            "best_distance": float(ev.distance[b]), "best_voxels": int(voxels[b]),
            "mean_voxels": float(voxels.mean()), "empty": int((voxels == 0).sum()),
            "diverged": int(ev.diverged.sum()), "simulated": int(n_eval), "distinct_bodies": int(n_unique),
            "grow_s": round(grow_s, 4), "eval_s": round(eval_s, 4), "wall_s": round(wall_s, 4)}


def evaluate_population(bodies: np.ndarray, known: np.ndarray, backend,
                        empty_fitness: float | None = None, known_distance=None,
                        known_diverged=None) -> tuple[Evaluation, int, int]:
    """Fitness of every body; bodies with known fitness (elites) and duplicates are not re-run.

    Returns the evaluation, the number of bodies actually evaluated and the number of
    distinct bodies. Elites keep the fitness (and, if given, the distance and divergence)
    they were evaluated with in the previous generation.
    ``empty_fitness``, if given, replaces the fitness of bodies without voxels.
    """
    n = len(bodies)
    flat = bodies.reshape(n, -1)
    todo = np.flatnonzero(np.isnan(known))
    _, first, inverse = np.unique(flat, axis=0, return_index=True, return_inverse=True)
    inverse = inverse.reshape(-1)
    # Evaluate each distinct body once, if any individual with that body needs it.
    need = np.unique(inverse[todo])
    reps = first[need]
    ev = backend.evaluate(bodies[reps]) if len(reps) else Evaluation.empty(0)
    out = Evaluation.empty(n)
    slot = np.full(len(first), -1)
    slot[need] = np.arange(len(need))
    s = slot[inverse]
    has = s >= 0
    out.fitness[has], out.distance[has], out.diverged[has] = ev.fitness[s[has]], ev.distance[s[has]], ev.diverged[s[has]]
    elite = ~np.isnan(known)
    out.fitness[elite] = known[elite]
    if known_distance is not None:
        out.distance[elite] = np.nan_to_num(np.asarray(known_distance, dtype=np.float64)[elite])
    if known_diverged is not None:
        out.diverged[elite] = np.asarray(known_diverged, dtype=bool)[elite]
    if empty_fitness is not None:
        out.fitness[~flat.any(axis=1) & ~elite] = empty_fitness
    return out, len(reps), len(first)


def rescore_top(bodies: np.ndarray, ev: Evaluation, single: np.ndarray, rescored: np.ndarray, top: int,
                members: list, backend, reduce: str = "median") -> tuple[Evaluation, np.ndarray, int, int]:
    """Selection fitness robust to chaotic trajectories, at a fraction of an ensemble's cost.

    ``ev`` holds each body's fitness so far: its single run at the paper's settings
    (``single``), or, where ``rescored``, an ensemble score (an elite keeps the score it was
    selected with). The rule (``RESCORE_RULE``): while some body ranked in the top ``top``
    holds only its single-run fitness, every such body is simulated once more by each of
    ``members`` (the further time-step fractions of the ensemble) and scored by ``reduce``
    over its runs. A rescored hopper can fall below bodies that were never rescored; those
    that then rank in the top are rescored in turn, so no body is selected on one lucky
    run while a rescored one drops out. Identical bodies share one score; empty bodies are
    final as they are (nothing to simulate).

    Returns the evaluation with the selection fitness, the rescored mask, the number of
    distinct bodies re-simulated (each by every member) and the rounds taken.
    """
    from .backends import REDUCTIONS

    n = len(bodies)
    flat = bodies.reshape(n, -1)
    _, inverse = np.unique(flat, axis=0, return_inverse=True)
    inverse = inverse.reshape(-1)
    fitness, distance, diverged = ev.fitness.copy(), ev.distance.copy(), ev.diverged.copy()
    done = np.asarray(rescored, dtype=bool).copy()
    final = done | ~flat.any(axis=1)
    # A body already rescored (an elite) gives its score to every copy of itself.
    for i in np.flatnonzero(done):
        same = (inverse == inverse[i]) & ~final
        fitness[same], distance[same], diverged[same] = fitness[i], distance[i], diverged[i]
        done[same] = final[same] = True
    single = np.asarray(single, dtype=np.float64)
    single_distance = ev.distance
    fn = REDUCTIONS[reduce]
    n_sim = rounds = 0
    while True:
        order = ga.ranking(fitness)[:top]
        new = order[~final[order]]
        if not len(new):
            break
        rounds += 1
        _, first = np.unique(inverse[new], return_index=True)
        reps = new[np.sort(first)]
        runs = [backend.evaluate(bodies[reps], fitness=m) for m in members]
        f = fn(np.stack([single[reps]] + [r.fitness for r in runs]), axis=0)
        d = fn(np.stack([single_distance[reps]] + [r.distance for r in runs]), axis=0)
        dv = diverged[reps] | np.any(np.stack([r.diverged for r in runs]), axis=0)
        for j, i in enumerate(reps):
            same = (inverse == inverse[i]) & ~final
            fitness[same], distance[same], diverged[same] = f[j], d[j], dv[j]
            done[same] = final[same] = True
        n_sim += len(reps)
    return Evaluation(fitness, distance, diverged), done, n_sim, rounds


def _with_rescore(row: dict, cols: dict) -> dict:
    """A generations.csv row with the rescoring columns before the timings."""
    timing = {k: row.pop(k) for k in TIMING_COLUMNS}
    return {**row, **cols, **timing}


def _read_config(out: Path) -> tuple[EvolutionConfig, int]:
    path = out / "config.json"
    d = files.load_json(path, what="an evolution run's config.json", keys=("config", "seed"), fix=RESTORE)
    try:
        return EvolutionConfig.from_dict(d["config"]), int(d["seed"])
    except (TypeError, ValueError, AttributeError) as e:
        raise files.BadFile(path, f"not an evolution run's config ({files.one_line(e, 120)})", RESTORE) from None



def run(config: EvolutionConfig, seed: int, out, *, backend=None, progress: bool = True,
        stop_after: int | None = None, backend_info: dict | None = None) -> Path:
    """Run (or continue) an evolution in folder ``out``; returns the folder.

    ``backend`` evaluates bodies (default: this process, with the config's fitness
    function). ``stop_after`` ends the session after that many generations, as a kill
    would (tests use it); calling ``run`` again continues. The folder is locked while the run
    writes it (``run_lock``): a second process on the same folder gets ``RunBusy``.
    """
    out = Path(out)
    with run_lock(out):
        return _run_locked(config, seed, out, backend, progress, stop_after, backend_info)


def _run_locked(config, seed, out: Path, backend, progress, stop_after, backend_info) -> Path:
    from tqdm.auto import tqdm

    gcfg, params = config.growth_config(), config.ga_params()
    if (out / "config.json").exists():
        old_cfg, old_seed = _read_config(out)
        if old_cfg != config or old_seed != seed:
            raise RunFolderError(
                f"{out} holds a run with a different config or seed (seed {old_seed}, "
                f"{old_cfg}); use another --out folder")
    else:
        if any(out.iterdir()):
            raise RunFolderError(f"{out} is not empty and holds no evolution run; use an empty or new folder")
        provenance.atomic_write_json(out / "config.json", {
            "config": config.to_dict(), "seed": seed, "growth": gcfg.to_dict(),
            "num_params": gcfg.num_params, "fitness": config.describe_fitness()})

    prov_path = out / "provenance.json"
    prov = provenance.read_run_record(prov_path) if prov_path.exists() else provenance.record(config, seed)
    if prov.get("status") == "complete" and not (out / "checkpoint.npz").exists():
        return out  # nothing left to do
    session = {"started": time.strftime("%Y-%m-%dT%H:%M:%S%z"), "code_version": provenance.code_version(),
               "machine": provenance.machine(), "backend": backend_info or {"name": getattr(backend, "name", "local")}}
    if (out / "checkpoint.npz").exists():  # read before anything is written: a bad one changes nothing
        p = _load_checkpoint(out, config)
    else:
        p = _Progress(state=ga.init(params, gcfg.num_params, seed), rows=[], best_fitness=[],
                      best_distance=[], best_morphology=[], best_genome_id=[], genomes=[], elapsed_s=0.0,
                      fitness_history=[])
    _close_killed_session(prov, p)
    prov.setdefault("sessions", []).append(session)
    prov["status"] = "running"
    provenance.atomic_write_json(prov_path, prov)
    start = p.state.generation
    own_backend = backend is None
    backend = backend or LocalBackend(config.make_fitness())
    t_session = time.perf_counter()
    bar = tqdm(total=config.generations, initial=start, disable=not progress, unit="gen",
               desc=f"evolve {config.dim}D {config.network} seed {seed}")
    def record_session():  # after every checkpoint
        provenance.record_session(prov_path, prov, session, [start, p.state.generation],
                                  time.perf_counter() - t_session, p.elapsed_s)

    try:
        with provenance.sigterm_requests() as interrupted:  # a SIGTERM stops after this generation
            _generations(config, p, out, gcfg, params, backend, bar, stop_after, interrupted, record_session)
    finally:
        bar.close()
        if own_backend:
            backend.close()

    if interrupted:
        session["stopped_by"] = "SIGTERM"
    if p.state.generation >= config.generations:
        if config.generations == 0:
            _write_views(out, p, gcfg)
        (out / "checkpoint.npz").unlink(missing_ok=True)
        prov["status"] = "complete"
    else:
        prov["status"] = "stopped"
    record_session()
    return out


def _close_killed_session(prov: dict, p: _Progress) -> None:
    """Complete the records of sessions that never ended cleanly (the machine shut down, a
    SIGKILL, a crash): a session's generations run from where the one before it ended to where
    the next one began (for the last, to the checkpoint's generation), and its wall time is at
    least those generations' compute from the table. Clean records are left as they are."""
    sessions = prov.get("sessions", [])
    for i, s in enumerate(sessions):
        last = i == len(sessions) - 1
        unended = "generations" not in s or (last and prov.get("status") == "running")
        if not unended:
            continue
        if "generations" in s:
            begun = s["generations"][0]
        elif i == 0:
            begun = 0
        else:
            begun = sessions[i - 1].get("generations", [None, None])[1]
        end = p.state.generation if last else sessions[i + 1].get("generations", [None])[0]
        if begun is None or end is None:
            continue  # its neighbours' records are missing too: nothing to recover it from
        s["generations"] = [begun, end]
        table_s = sum(float(r.get("wall_s", 0.0)) for r in p.rows[begun:end])
        s["wall_s"] = round(max(float(s.get("wall_s", 0.0)), table_s), 3)
        s["stopped_by"] = "no clean stop (killed or crashed); its record was completed from the checkpoint"
    prov["wall_s"] = round(sum(s.get("wall_s", 0.0) for s in sessions), 3)


def _generations(config, p: _Progress, out: Path, gcfg, params, backend, bar, stop_after, interrupted,
                 record_session) -> None:
    """The generations of one session, each checkpointed and recorded; ``p`` advances in place."""
    done = 0
    while p.state.generation < config.generations:
        if (stop_after is not None and done >= stop_after) or interrupted:
            break
        t0 = time.perf_counter()
        genomes = ga.ask(p.state)
        bodies = growth.grow(genomes, gcfg, threads=1).morphology
        t1 = time.perf_counter()
        known = p.state.fitness if not config.reevaluate_elites else np.full(len(genomes), np.nan)
        reuse = not config.reevaluate_elites
        ev, n_eval, n_unique = evaluate_population(
            bodies, known, backend, config.empty_fitness,
            known_distance=p.known_distance if reuse else None,
            known_diverged=p.known_diverged if reuse else None)
        rescore_cols = {}
        if config.fitness_rescore:
            single = ev.fitness.copy()
            verified = np.zeros(len(genomes), dtype=bool)
            if reuse and p.known_single is not None:
                elite = ~np.isnan(known)
                single[elite] = p.known_single[elite]
                verified[elite] = p.known_rescored[elite]
            ev, verified, n_rescored, rounds = rescore_top(
                bodies, ev, single, verified, config.rescore_count(), config.rescore_fitnesses(),
                backend, config.fitness_reduce)
        t2 = time.perf_counter()
        gen = p.state.generation
        b = int(ga.ranking(ev.fitness)[0])
        if config.fitness_rescore:  # the raw (single-run) best beside the robust one
            rescore_cols = {"best_single_run": float(single[b]), "top_single_run": float(single.max()),
                            "rescored": int(n_rescored), "rescore_rounds": int(rounds)}
        best_so_far = max(p.best_fitness) if p.best_fitness else -np.inf
        p.best_fitness.append(float(ev.fitness[b]))
        p.best_distance.append(float(ev.distance[b]))
        p.best_morphology.append(bodies[b])
        p.best_genome_id.append(_genome_id(p, genomes[b]))
        p.state = ga.tell(p.state, params, ev.fitness)
        if p.fitness_history is not None:
            p.fitness_history.append(np.asarray(ev.fitness, dtype=np.float64).copy())
        carried = p.state.parents[p.state.elite]  # elites' indices in the evaluated generation
        p.known_distance = np.full(len(genomes), np.nan)
        p.known_distance[p.state.elite] = ev.distance[carried]
        p.known_diverged = np.zeros(len(genomes), dtype=bool)
        p.known_diverged[p.state.elite] = ev.diverged[carried]
        if config.fitness_rescore:
            p.known_single = np.full(len(genomes), np.nan)
            p.known_single[p.state.elite] = single[carried]
            p.known_rescored = np.zeros(len(genomes), dtype=bool)
            p.known_rescored[p.state.elite] = verified[carried]
        t3 = time.perf_counter()
        row = _stats_row(gen, ev, bodies, best_so_far, n_eval, n_unique, t1 - t0, t2 - t1, t3 - t0)
        p.rows.append(_with_rescore(row, rescore_cols) if rescore_cols else row)
        p.elapsed_s += t3 - t0
        if gen == config.generations - 1:  # written before the checkpoint that ends the run
            provenance.atomic_write_bytes(out / "final_population.npz", _npz_bytes(
                generation=np.int64(gen), population=genomes, fitness=ev.fitness,
                distance=ev.distance, diverged=ev.diverged, morphology=bodies))
        _write_views(out, p, gcfg)
        _save_checkpoint(out, p, gcfg.body_shape, gcfg.num_params)
        record_session()
        done += 1
        bar.update(1)
        bar.set_postfix(best=f"{p.rows[-1]['best']:.3f}", mean=f"{p.rows[-1]['mean']:.3f}")


# --- reading a run back ------------------------------------------------------------------------

@dataclass(frozen=True)
class RunResult:
    """A finished (or stopped) run folder, loaded."""

    path: Path
    config: EvolutionConfig
    seed: int
    generations: "object"  # pandas DataFrame, one row per generation
    best: dict  # arrays of best.npz

    @property
    def best_genome(self) -> np.ndarray:
        return self.best["best_genome"]

    def best_of(self, generation: int) -> tuple[np.ndarray, np.ndarray]:
        """(genome, morphology) of the best individual of one generation."""
        n = len(self.best["fitness"])
        if not -n <= generation < n:
            raise IndexError(f"generation {generation} not in this run (0..{n - 1})")
        return self.best["genomes"][self.best["genome_id"][generation]], self.best["morphology"][generation]


def load_run(path) -> RunResult:
    path = Path(path)
    if not (path / "config.json").exists():
        raise FileNotFoundError(f"{path} is not an evolution run folder (no config.json)")
    import pandas as pd

    config, seed = _read_config(path)
    fix = "restore it from git, or delete it and resume the run to write it again" \
        if (path / "checkpoint.npz").exists() else "restore it from git"
    table = files.load_csv(path / "generations.csv", what="a table of generations", columns=("generation",),
                           fix=fix) if (path / "generations.csv").exists() else pd.DataFrame()
    best = _load_npz(path / "best.npz", "the best individuals of a run", BEST_KEYS, fix) \
        if (path / "best.npz").exists() else {}
    if best and len(table) != len(best["fitness"]):  # both are written from the same checkpoint
        raise files.BadFile(path / "generations.csv", f"truncated or damaged: {len(table)} generations where "
                                                      f"best.npz has {len(best['fitness'])}", fix)
    return RunResult(path=path, config=config, seed=seed, generations=table, best=best)


# --- locomotion of an evolved robot ------------------------------------------------------------

def simulate_trajectory(body: np.ndarray, dim: int, *, record_every: int = 250,
                        settle_early: bool = True, **sim_overrides) -> dict:
    """Simulate one grown body at the paper's settings, recording its voxels' positions.

    Returns ``t`` (F,) s, ``pos`` (F, voxels, 3) in voxel lengths, ``material`` (voxels,) in
    the raster order of ``body``'s non-empty voxels, and the run's distance and fitness. An
    empty body is not simulated: one frame with no voxels, distance and fitness 0.
    """
    from .sim import SimConfig, simulate

    body = np.asarray(body, dtype=np.uint8)
    base = SimConfig.paper_3d if dim == 3 else SimConfig.paper_2d
    config = base(record_every=record_every, settle_early=settle_early, **sim_overrides)
    if not body.any():  # nothing to simulate: one frame of no voxels, distance 0
        return {"t": np.zeros(1), "pos": np.zeros((1, 0, 3), np.float32), "material": np.zeros(0, np.uint8),
                "morphology": body, "distance": 0.0, "fitness": 0.0, "diverged": False,
                "settle_time": config.settle_time}
    res = simulate([body], config)
    traj = res.trajectory[0]
    return {"t": np.asarray(traj["t"]), "pos": np.asarray(traj["pos"], dtype=np.float32),
            "material": body[body > 0].astype(np.uint8), "morphology": body,
            "distance": float(res.distance[0]), "fitness": float(res.fitness[0]),
            "diverged": bool(res.diverged[0]), "settle_time": config.settle_time}


def save_trajectory(path, body: np.ndarray, dim: int, **kwargs) -> dict:
    """``simulate_trajectory`` written to an .npz (atomically); returns a short summary."""
    tr = simulate_trajectory(body, dim, **kwargs)
    provenance.atomic_write_bytes(Path(path), _npz_bytes(**{k: np.asarray(v) for k, v in tr.items()}))
    return {"frames": len(tr["t"]), "distance": tr["distance"], "fitness": tr["fitness"]}


def fitness_curve(tables, column: str = "best_so_far", confidence: float = 0.95) -> "object":
    """Mean over runs of one generations.csv column, with a bootstrapped confidence interval
    (``softregen.comparison.bootstrap_band``: 10,000 resamples of the runs, seeded).

    ``tables`` are the runs' generation tables (pandas DataFrames); runs of different
    lengths are cut to the shortest. Returns a DataFrame: generation, mean, low, high, runs.
    """
    import pandas as pd

    from .comparison import bootstrap_band, curves

    try:
        values = curves(tables, column)
    except ValueError:
        raise ValueError("fitness_curve needs at least one run with a finished generation") from None
    mean, low, high = bootstrap_band(values, confidence=confidence)
    return pd.DataFrame({"generation": np.arange(values.shape[1]), "mean": mean, "low": low, "high": high,
                         "runs": len(values)})
