"""Evolutionary regeneration: a second growth NCA evolved to regrow a damaged body (paper
section 4.1, Table 1 and Fig. 5).

The paper first tried to make its robots regenerate with evolution alone. A body is damaged
by removing one side ("left": the cells' types become empty and their alpha 0; an LSTM's
memory there is reset to zero). A *second* growth NCA, of the same architecture as the
evolved growth NCAs (``softregen.growth``), then runs 10 development steps starting from the
damaged body instead of from the seed. Its fitness is the number of cells of the 9x9x9 growth
grid whose type matches the original body (729 at most; the grid's one-cell border is never
updated and always matches). The GA is the paper's (``softregen.ga``): population 1000,
1000 generations, parents from the top 20 %.

When the target was grown by a known genome, the damaged start keeps the alphas that growth
left in the surviving cells (``start_from_growth``); for any other body every voxel starts
with alpha 1 (``start_from_body``).

A run checkpoints atomically every ``checkpoint_every`` generations and, killed and started
again with the same folder, ends exactly as an uninterrupted run.

Cost: nearly all of a generation is the regrowth, which is batched over the population
(``growth.grow``) and costs about what growing as many genomes from the seed costs (every
cell of the 7x7x7 region is alive from the first steps in both); the similarity is one
vectorised comparison. Elites are not regrown: they keep the fitness the GA carries over
(bench/regen_evolve_speed.py times this against regrowing everyone).
"""

from __future__ import annotations

import json
import time
from dataclasses import asdict, dataclass, fields, replace
from pathlib import Path

import numpy as np

from . import damage, files, ga, growth, morphology, provenance


@dataclass(frozen=True)
class RegenEvolutionConfig:
    """One evolutionary-regeneration experiment; presets ``paper`` and ``tiny``."""

    network: str = "ff"  # the regeneration NCA's update network: "ff" or "lstm"
    dim: int = 3  # 3: the paper's 7x7x7 bodies; 2: 7x7 sheets (the paper's 2D growth, e.g. side-view walkers)
    population: int = 1000  # individuals per generation (paper: 1000)
    generations: int = 1000  # generations (paper: 1000)
    truncation: int = 200  # parents are the top T (paper: top 20 %)
    elitism: int = 200  # the top M pass on unchanged (as in the 3D locomotion GA)
    sigma: float = 0.1  # mutation strength (the authors' 3D GA)
    init_scale: float = 0.1  # initial weights N(0, 1) * init_scale
    steps: int = 10  # development steps of the regrowth (paper: 10)
    damage: str = "left"  # which side is removed (paper: left); any of damage.CUTS
    checkpoint_every: int = 20  # generations between checkpoints (a checkpoint holds the population)

    def __post_init__(self):
        self.growth_config()  # validates network, dim and steps
        self.ga_params()
        if self.damage not in damage.CUTS:
            raise ValueError(f"unknown damage {self.damage!r}; choose one of {', '.join(damage.CUTS)}")
        if self.generations < 1 or self.checkpoint_every < 1:  # a run of no generation has no best to report
            raise ValueError(f"generations and checkpoint_every must be >= 1, got {self.generations} and "
                             f"{self.checkpoint_every}")

    @classmethod
    def paper(cls, network: str = "ff", **overrides) -> "RegenEvolutionConfig":
        return cls(network=network, **overrides)

    @classmethod
    def tiny(cls, network: str = "ff", **overrides) -> "RegenEvolutionConfig":
        """A few seconds' run for tests and SCALE=tiny notebooks."""
        kw = dict(population=16, generations=5, truncation=4, elitism=2, checkpoint_every=2)
        kw.update(overrides)
        return cls(network=network, **kw)

    def ga_params(self) -> ga.GAParams:
        return ga.GAParams(population=self.population, truncation=self.truncation,
                           elitism=self.elitism, sigma=self.sigma, init_scale=self.init_scale)

    def growth_config(self) -> growth.GrowthConfig:
        return replace(growth.GrowthConfig.paper(self.dim, self.network), steps=self.steps, prune_unattached=False)

    @classmethod
    def from_dict(cls, d: dict) -> "RegenEvolutionConfig":
        unknown = set(d) - {f.name for f in fields(cls)}
        if unknown:
            raise ValueError(f"unknown RegenEvolutionConfig fields {sorted(unknown)}")
        return cls(**d)


@dataclass(frozen=True)
class RegenTask:
    """What to regrow: the original body, and the damaged state regrowth starts from."""

    target: np.ndarray  # (7, 7, 7) uint8 (a 2D sheet: (1, 7, 7)): the original morphology
    start_types: np.ndarray  # the damaged body, of the target's shape
    start_alpha: np.ndarray  # float32: its alphas (0 in the removed cells)

    @property
    def grid_cells(self) -> int:
        """Cells of the whole growth grid: 9^3 = 729 for a 7^3 body with its border; a 2D sheet's
        7x7 grid has no border (49)."""
        if self.target.shape[0] == 1:
            return int(self.target.size)
        return int(np.prod([s + 2 for s in self.target.shape]))


def start_from_body(target, kind: str = "left") -> RegenTask:
    """Damage a body given only as a morphology: every surviving voxel starts with alpha 1."""
    target = morphology.validate(target, name="target")
    mask = damage.cut_mask(target.shape, kind)
    types = damage.apply(target, mask)
    return RegenTask(target, types, (types > 0).astype(np.float32))


def start_from_growth(genome, gcfg: growth.GrowthConfig, kind: str = "left") -> RegenTask:
    """Grow ``genome`` and damage the result, keeping the alphas growth left in surviving cells."""
    dev = growth.grow_one(genome, gcfg, history=True)
    target = dev.morphology[0]
    mask = damage.cut_mask(target.shape, kind)
    alpha = np.where(mask, 0.0, dev.alpha[0, -1]).astype(np.float32)
    types = damage.apply(dev.types[0, -1], mask)
    return RegenTask(target, types, alpha)


def regrow(genomes, config: RegenEvolutionConfig, task: RegenTask) -> np.ndarray:
    """(P, 7, 7, 7) (2D: (P, 1, 7, 7)) bodies regrown by each regeneration genome from the task's damaged start."""
    return growth.grow(genomes, config.growth_config(), threads=1,
                       start=(task.start_types, task.start_alpha)).morphology


def matches(bodies: np.ndarray, task: RegenTask) -> np.ndarray:
    """Fitness: cells of the whole growth grid whose type matches the target (max 729; 49 in 2D)."""
    if bodies.shape[1:] != task.target.shape:
        raise ValueError(f"regrown bodies of shape {bodies.shape[1:]} for a target of shape {task.target.shape}")
    border = task.grid_cells - task.target.size  # never updated, empty in both
    flat = bodies.reshape(len(bodies), -1)
    return border + (flat == task.target.reshape(1, -1)).sum(axis=1)


def evaluate(genomes, config: RegenEvolutionConfig, task: RegenTask, known=None) -> np.ndarray:
    """(P,) float64 matched cells of each genome's regrowth, regrowing only where ``known`` is NaN.

    ``known`` is the GA state's fitness (``ga.tell`` carries the elites' fitness over, NaN
    for the new children). Regrowth is deterministic and an individual's development does not
    depend on the others grown beside it, so an elite's fitness is exactly what regrowing it
    again would give; skipping the elites saves their share of the population (20 % at the
    paper's settings). ``known=None`` regrows everyone, as runs did before.
    """
    genomes = np.asarray(genomes)
    fit = np.full(len(genomes), np.nan) if known is None else np.array(known, dtype=np.float64)
    if fit.shape != (len(genomes),):
        raise ValueError(f"known fitness must have shape ({len(genomes)},), got {fit.shape}")
    todo = np.flatnonzero(np.isnan(fit))
    if len(todo):
        fit[todo] = matches(regrow(genomes[todo], config, task), task)
    return fit


# --- a run ------------------------------------------------------------------------------------

def _checkpoint(out: Path, state: ga.GAState, history: list, rows: list, best: np.ndarray, elapsed: float):
    """The run so far, without its population: ``history`` holds the fitness ``tell`` was given
    each generation, from which ``ga.replay`` rebuilds the state exactly (a few MB where the
    population of a paper-size LSTM run is 109 MB: small enough to commit an unfinished run)."""
    provenance.atomic_write_bytes(out / "checkpoint.npz", _npz(
        generation=np.int64(state.generation), seed=np.int64(state.seed),
        fitness_history=np.asarray(history, dtype=np.float64).reshape(len(history), len(state.population)),
        rows=np.array(json.dumps(rows)), best=best, elapsed=np.float64(elapsed)))


def _npz(compress: bool = True, **arrays) -> bytes:
    import io

    buf = io.BytesIO()
    (np.savez_compressed if compress else np.savez)(buf, **arrays)
    return buf.getvalue()


def _close(a, b, atol: float = 1e-5) -> bool:
    """Two nested lists of alphas with the same shape and values within ``atol``."""
    try:
        a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    except (TypeError, ValueError):
        return False
    return a.shape == b.shape and bool(np.allclose(a, b, rtol=0.0, atol=atol))


RESTART = "delete it to restart the run from generation 0, or restore it from git"
RESTORE = "restore it from git, or start the run again in a new --out folder"
REGEN_CONFIG_KEYS = ("config", "seed", "target_layers", "start_layers")  # config.json's header


def _checkpoint_arrays(out: Path) -> dict:
    """The arrays of ``out``'s checkpoint.npz (a bad file raises files.BadFile saying what to do)."""
    z = files.load_npz(out / "checkpoint.npz", what="a regeneration checkpoint", fix=RESTART,
                       keys=("generation", "seed", "rows", "best", "elapsed"))
    try:
        z["rows"] = json.loads(str(z["rows"]))
    except ValueError as e:
        raise files.BadFile(out / "checkpoint.npz", f"its generation table does not read ({e})", RESTART) from None
    return z


def _checkpointed_generation(out: Path) -> int:
    if not (out / "checkpoint.npz").exists():
        return 0
    return int(_checkpoint_arrays(out)["generation"])


def _restore(out: Path, params: ga.GAParams, num_params: int) -> tuple[ga.GAState, list, list, np.ndarray, float]:
    """(state, fitness history, rows, best genome, seconds so far) of a checkpoint."""
    z = _checkpoint_arrays(out)
    generation, seed, rows = int(z["generation"]), int(z["seed"]), z["rows"]
    best, elapsed = z["best"], float(z["elapsed"])
    if "fitness_history" not in z:
        raise ValueError(f"{out}/checkpoint.npz holds a whole population (a checkpoint from before "
                         "replayable checkpoints): finish the run with that code version, or start again")
    history = list(z["fitness_history"])
    if len(history) != generation:
        raise ValueError(f"{out}/checkpoint.npz: {len(history)} generations of fitness for generation {generation}")
    return ga.replay(params, num_params, seed, history), history, rows, best, elapsed


def run(config: RegenEvolutionConfig, task: RegenTask, seed: int, out, *, progress: bool = True,
        stop_after: int | None = None, target_name: str = "", reevaluate_elites: bool = False) -> Path:
    """Evolve a regeneration NCA for ``task`` in folder ``out`` (or continue one there).

    Writes ``config.json`` (config, seed, task), ``generations.csv`` (best, mean, quantiles
    of the matched cells), ``result.npz`` (best genome, its regrown body, the task),
    ``provenance.json``. ``stop_after`` ends the session after that many generations, as a
    kill would. The checkpoint (the fitness history, from which ga.replay rebuilds the
    population) is removed once the run is complete.
    ``reevaluate_elites`` regrows the elites every generation as well (the results are the
    same, only slower: see ``evaluate``).
    """
    import pandas as pd
    from tqdm.auto import tqdm

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    header = {"config": asdict(config), "seed": int(seed), "target_name": target_name,
              "target_layers": morphology.to_layers(task.target),
              "start_layers": morphology.to_layers(task.start_types),
              "start_alpha": task.start_alpha.round(6).tolist()}
    prov_path = out / "provenance.json"
    prov = provenance.read_run_record(prov_path) if prov_path.exists() else provenance.record(config, seed)
    if (out / "config.json").exists():
        old = files.load_json(out / "config.json", what="a regeneration run's config.json", keys=REGEN_CONFIG_KEYS,
                              fix=RESTORE)
        if isinstance(old.get("config"), dict):  # fields added since the run began take their defaults
            old["config"] = {**asdict(RegenEvolutionConfig()), **old["config"]}
        # The generation count alone may change while the run is unfinished: generation g's
        # population depends only on the seed and earlier fitness, so a run cut short or
        # extended from a checkpoint ends exactly as one started with that count.
        new = json.loads(json.dumps(header))
        # The start's alphas come from a float32 growth: another machine (a later session's)
        # rounds a few of them differently in the last place, which is the same start.
        alpha_same = _close(old.get("start_alpha"), new["start_alpha"])
        rest = [k for k in header if k not in ("config", "start_alpha")]
        same_task = alpha_same and {k: old.get(k) for k in rest} == {k: new[k] for k in rest}
        same = same_task and old.get("config") == new["config"]
        resized = (same_task and {**old["config"], "generations": None} == {**new["config"], "generations": None}
                   and prov.get("status") != "complete"
                   and _checkpointed_generation(out) <= config.generations)
        if not (same or resized):
            raise ValueError(f"{out} holds a different regeneration run; use another --out folder")
        if old.get("config") != new["config"]:
            provenance.atomic_write_json(out / "config.json", {**header, "start_alpha": old["start_alpha"]})
    else:
        provenance.atomic_write_json(out / "config.json", header)
    if prov.get("status") == "complete":
        return out

    gcfg, params = config.growth_config(), config.ga_params()
    if (out / "checkpoint.npz").exists():
        state, history, rows, best, elapsed = _restore(out, params, gcfg.num_params)
    else:
        state, history, rows, elapsed = ga.init(params, gcfg.num_params, seed), [], [], 0.0
        best = np.zeros(gcfg.num_params, np.float32)  # best-ever genome (rows hold its fitness)
    t_session = time.perf_counter()
    start = state.generation
    sessions = prov.setdefault("sessions", [])
    if prov.get("status") == "running" and sessions:  # the last session never ended (machine shut down, a kill)
        sessions[-1]["generations"] = [sessions[-1].get("generations", [start])[0], start]
        sessions[-1]["stopped_by"] = "no clean stop (killed or crashed); its record was kept at each checkpoint"
    # the code this session runs (the tree may change before it ends)
    session = {"code_version": provenance.code_version(), "generations": [start, start], "wall_s": 0.0}
    sessions.append(session)
    prov["status"] = "running"

    def record_session(generation: int, elapsed: float):  # at every checkpoint
        provenance.record_session(prov_path, prov, session, [start, generation], time.perf_counter() - t_session,
                                  elapsed)

    record_session(start, elapsed)
    bar = tqdm(total=config.generations, initial=state.generation, disable=not progress, unit="gen",
               desc=f"regen-evolve {target_name or ''} {config.network} seed {seed}")
    with provenance.sigterm_requests() as interrupted:  # a SIGTERM stops after this generation
        state, rows, best, elapsed, done = _generations(config, task, out, (state, history, rows, best, elapsed),
                                                        bar, stop_after, interrupted, reevaluate_elites, params,
                                                        record_session)
    bar.close()
    # Only a checkpointed generation counts: a stopped session resumes from the last one.
    if state.generation < config.generations:
        prov["status"] = "stopped"
    else:
        pd.DataFrame(rows).to_csv(out / "generations.csv.tmp", index=False)
        (out / "generations.csv.tmp").replace(out / "generations.csv")
        provenance.atomic_write_bytes(out / "result.npz", _npz(
            genome=best, regrown=regrow(best[None], config, task)[0], target=task.target,
            start_types=task.start_types, start_alpha=task.start_alpha,
            best_matches=np.float64(max(r["best"] for r in rows)), grid_cells=np.int64(task.grid_cells)))
        (out / "checkpoint.npz").unlink(missing_ok=True)
        prov["status"] = "complete"
    session["generations_done"] = done
    if interrupted:
        session["stopped_by"] = "SIGTERM"
    record_session(session["generations"][1], elapsed)  # the last checkpointed generation
    return out


def _generations(config, task, out: Path, progress, bar, stop_after, interrupted, reevaluate_elites, params,
                 record_session):
    """The generations of one session; returns (state, rows, best, elapsed, generations done).
    A SIGTERM ends the session after the generation it came in, checkpointed. ``history``
    (in ``progress``) gains each generation's fitness, as given to ``tell``."""
    state, history, rows, best, elapsed = progress
    done = 0
    while state.generation < config.generations and (stop_after is None or done < stop_after):
        if interrupted:
            if _checkpointed_generation(out) != state.generation:
                _checkpoint(out, state, history, rows, best, elapsed)
                record_session(state.generation, elapsed)
            break
        t0 = time.perf_counter()
        genomes = ga.ask(state)
        fit = evaluate(genomes, config, task, None if reevaluate_elites else state.fitness)
        b = int(ga.ranking(fit)[0])
        q = np.quantile(fit, [0.25, 0.5, 0.75])
        rows.append({"generation": state.generation, "best": fit[b], "mean": float(fit.mean()),
                     "q25": q[0], "median": q[1], "q75": q[2],
                     "best_similarity": fit[b] / task.grid_cells})
        if fit[b] > max((r["best"] for r in rows[:-1]), default=-np.inf):
            best = genomes[b].copy()
        state = ga.tell(state, params, fit)
        history.append(fit)
        elapsed += time.perf_counter() - t0
        done += 1
        bar.update(1)
        bar.set_postfix(best=f"{fit[b]:.0f}/{task.grid_cells}")
        if state.generation % config.checkpoint_every == 0 or state.generation == config.generations:
            _checkpoint(out, state, history, rows, best, elapsed)
            record_session(state.generation, elapsed)
    return state, rows, best, elapsed, done


def checkpointed_generation(path) -> int:
    """The generations a run folder's checkpoint holds (0 without one)."""
    return _checkpointed_generation(Path(path))


def checkpointed_seconds(path) -> float | None:
    """The generation compute, in seconds, of the generations a run folder's checkpoint holds
    (None without one): unlike ``provenance.json``'s, up to date while the run goes on."""
    path = Path(path)
    if not (path / "checkpoint.npz").exists():
        return None
    return float(_checkpoint_arrays(path)["elapsed"])


def checkpointed_rows(path):
    """The per-generation table (``generations.csv``'s columns) of the generations a run folder's
    checkpoint holds: a run still under way, or one stopped between sessions (empty without a
    checkpoint)."""
    import pandas as pd

    path = Path(path)
    if not (path / "checkpoint.npz").exists():
        return pd.DataFrame()
    return pd.DataFrame(_checkpoint_arrays(path)["rows"])


def load_result(path) -> dict:
    """The finished run's best genome, regrown body, task and per-generation table."""
    import pandas as pd

    path = Path(path)
    if not (path / "result.npz").exists():
        raise FileNotFoundError(f"{path} holds no finished evolutionary-regeneration run (no result.npz)")
    fix = "restore it from git, or run the regeneration again in a new --out folder"
    res = files.load_npz(path / "result.npz", what="a regeneration result", fix=fix,
                         keys=("genome", "regrown", "target", "start_types", "start_alpha", "best_matches",
                               "grid_cells"))
    res["generations"] = files.load_csv(path / "generations.csv", what="a table of generations",
                                        columns=("generation", "best"), fix=fix)
    res["config"] = files.load_json(path / "config.json", what="a regeneration run's config.json",
                                    keys=REGEN_CONFIG_KEYS, fix=fix)
    return res
