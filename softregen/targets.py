"""The regeneration targets: three evolved robots that walk well and differ in shape (paper section 4).

The paper regrows a Biped, a Tripod and a Multiped, "three morphologies from the previous
experiments, which are able to locomote well and are as diverse as possible". Here they are
picked from evolution runs by a written rule:

1. **Robust distance.** 3D distance can be chaotic: a hopper that tumbles travels very
   different distances under the smallest change of the simulation, and evolution keeps its
   luckiest run (bench/fitness_chaos.py). Every candidate is simulated at the paper's settings
   with five time-step fractions, ``ROBUST_DT_FRAC`` (0.9, the paper's, down to 0.7: the same
   physics integrated differently, wider apart than the ensemble evolution may have selected
   on), and its robust distance is the median of the five.
2. **Walks well.** The robust distance is at least ``min_distance`` (default 20 voxel lengths;
   the best robots of Voxelyze's random reference sets travel about 15), and the body is one
   face-connected piece (a regeneration target is one robot: train-regen's
   ``--largest-component`` then changes nothing).
3. **Every cut bites.** Each of the six cuts of the regeneration experiments (``damage.CUTS``,
   the outer three layers of the 7x7x7 grid on one side: paper Tables 1-3) removes part of the
   body and leaves part of it. A body the left cut misses (a one-voxel wall on the right edge
   of the grid, say) makes Table 1's damage no damage, and one a cut removes whole leaves
   nothing to regrow from.
4. **Shape: the number of feet**, the face-connected patches of voxels in the body's lowest
   layer (what stands on the floor at rest): biped 2, tripod 3, multiped 4 or more
   (monoped 1).
5. **Pick.** For each of biped, tripod and multiped, the qualifying candidate of that class with
   the highest robust distance (ties: the narrower range over the five runs, then the
   earlier candidate). A class without one is filled by the best qualifying candidate whose
   number of feet is not yet among the picks, so the three still differ in shape (its record
   names the class it has). Fewer than three different numbers of feet is an error, and
   ``pick(..., partial=True)`` returns the classes found (``missing`` says why the others are not).
6. **Kept targets.** ``pick(..., kept={class: feet})`` leaves classes that already have a
   target alone (their regeneration runs stay valid when a later run adds candidates) and
   counts their numbers of feet as taken: only the other classes are picked.

Identical bodies (a run's best often stays the same for many generations) count once, at
the first generation that had them.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from . import damage, morphology

ROBUST_DT_FRAC = (0.9, 0.85, 0.8, 0.75, 0.7)  # time-step fractions of the robust distance
MIN_DISTANCE = 20.0  # voxel lengths: "walks well" (the reference sets' best travel about 15)
CLASSES = ("biped", "tripod", "multiped")  # the paper's three targets, by number of feet
RULE = ("robust distance = median distance over dt_frac {fractions}; keep one-piece bodies with robust "
        "distance >= {min_distance} that each of the six cuts (outer 3 layers of a side) removes part of and leaves "
        "part of; feet = face-connected patches of the lowest layer (biped 2, tripod 3, "
        "multiped >= 4, monoped 1); per class the highest robust distance (ties: narrower range, then "
        "earlier); a class without a body is filled by the best body with a number of feet not yet picked")


def feet(m) -> int:
    """Number of feet: face-connected patches of voxels in the lowest non-empty layer."""
    arr = morphology.validate(m)
    layers = np.flatnonzero(arr.reshape(arr.shape[0], -1).any(axis=1))
    if not len(layers):
        return 0
    _, n = morphology.components(arr[layers[0]][None])
    return n


def shape_class(n_feet: int) -> str:
    """biped (2 feet), tripod (3), multiped (4 or more), monoped (1), empty (0)."""
    if n_feet < 0:
        raise ValueError(f"a body has 0 or more feet, got {n_feet}")
    return {0: "empty", 1: "monoped", 2: "biped", 3: "tripod"}.get(n_feet, "multiped")


@dataclass(frozen=True)
class Candidate:
    """One evolved body with its distances at the robust time-step fractions."""

    morphology: np.ndarray  # (Z, Y, X) uint8
    distances: tuple[float, ...]  # voxel lengths, one per fraction (ROBUST_DT_FRAC)
    run: str = ""  # the evolution run folder it comes from
    generation: int = -1  # the first generation whose best it was
    fitness: float = float("nan")  # the fitness evolution selected it on
    genome: np.ndarray | None = field(default=None, compare=False, repr=False)  # the growth NCA that grew it
    growth: object = field(default=None, compare=False, repr=False)  # its growth.GrowthConfig

    @property
    def robust_distance(self) -> float:
        return float(np.median(self.distances))

    @property
    def spread(self) -> float:
        return float(np.max(self.distances) - np.min(self.distances))

    @property
    def feet(self) -> int:
        return feet(self.morphology)

    def record(self, fractions=ROBUST_DT_FRAC) -> dict:
        """What data/morphologies/<name>.json says about the body."""
        d = np.asarray(self.distances, dtype=float)
        return {"run": self.run, "generation": int(self.generation), "evolved_fitness": float(self.fitness),
                "robust_distance": self.robust_distance, "distance_min": float(d.min()),
                "distance_max": float(d.max()), "dt_frac": list(fractions), "distances": d.round(4).tolist(),
                "feet": self.feet, "class": shape_class(self.feet), "voxels": morphology.num_voxels(self.morphology),
                "materials": morphology.counts(self.morphology)}


def cuts_bite(m) -> bool:
    """Each of the six cuts (``damage.CUTS``) removes part of body ``m`` and leaves part of it."""
    filled = morphology.validate(m) > 0
    return all(filled[cut].any() and filled[~cut].any()
               for cut in (damage.cut_mask(filled.shape, kind) for kind in damage.CUTS))


def eligible(c: Candidate, min_distance: float = MIN_DISTANCE) -> bool:
    """Rules 2 and 3: one piece, robust distance >= ``min_distance``, every cut bites."""
    return (c.robust_distance >= min_distance and morphology.components(c.morphology)[1] == 1
            and cuts_bite(c.morphology))


def pick(candidates, min_distance: float = MIN_DISTANCE, *, partial: bool = False,
         kept: dict[str, int] | None = None) -> list[tuple[str, Candidate]]:
    """The three targets by the module's rule: ``[(class, candidate)]`` for biped, tripod, multiped.

    ``partial``: return the classes that could be filled (in that order) instead of raising
    when fewer than three can. ``kept``: classes that already have a target, with its number
    of feet (rule 6); they are not picked again, and nothing else picked has their feet."""
    kept = dict(kept or {})
    unknown = set(kept) - set(CLASSES)
    if unknown:
        raise ValueError(f"kept names {sorted(unknown)}, not one of {CLASSES}")
    cands = _distinct(candidates)
    ok = [c for c in cands if eligible(c, min_distance) and c.feet not in kept.values()]
    order = sorted(range(len(ok)), key=lambda i: (-ok[i].robust_distance, ok[i].spread, i))
    ranked = [ok[i] for i in order]
    picks: dict[str, Candidate] = {}
    for cls in CLASSES:
        best = next((c for c in ranked if shape_class(c.feet) == cls), None)
        if best is not None and cls not in kept:
            picks[cls] = best
    for cls in CLASSES:  # fill a missing class with another number of feet
        if cls not in picks and cls not in kept:
            taken = {c.feet for c in picks.values()}
            best = next((c for c in ranked if c.feet not in taken), None)
            if best is not None:
                picks[cls] = best
    if len(picks) + len(kept) < len(CLASSES) and not partial:
        raise ValueError(missing(candidates, min_distance))
    return [(cls, picks[cls]) for cls in CLASSES if cls in picks]


def missing(candidates, min_distance: float = MIN_DISTANCE) -> str:
    """Why ``pick`` cannot fill all three classes from ``candidates`` (one line)."""
    cands = _distinct(candidates)
    ok = [c for c in cands if eligible(c, min_distance)]
    if not ok:
        return (f"none of {len(cands)} candidates is one piece travelling >= {min_distance} voxel lengths "
                "that every cut bites")
    return (f"{len(ok)} of {len(cands)} candidates are one piece, travel >= {min_distance} voxel lengths and "
            f"are bitten by every cut, with {sorted({c.feet for c in ok})} feet: three different numbers of "
            "feet are needed")


def _distinct(candidates) -> list[Candidate]:
    seen, out = set(), []
    for c in candidates:
        key = (c.morphology.shape, c.morphology.tobytes())
        if key not in seen:
            seen.add(key)
            out.append(c)
    return out


def robust_distances(bodies, fractions=ROBUST_DT_FRAC, **sim_overrides) -> np.ndarray:
    """(n, len(fractions)) distances of each 3D body at the paper's settings and each fraction."""
    from .sim import SimConfig, simulate

    bodies = morphology.validate_batch(bodies, name="bodies")
    out = np.zeros((len(bodies), len(fractions)))
    live = [i for i, m in enumerate(bodies) if m.any()]
    if live:
        for k, f in enumerate(fractions):
            res = simulate([bodies[i] for i in live], SimConfig.paper_3d(dt_frac=f, **sim_overrides))
            out[live, k] = np.asarray(res.distance, dtype=float)
    return out


def run_candidates(run_path, per_run: int = 10, final: int = 0) -> list[Candidate]:
    """The ``per_run`` distinct best bodies of an evolution run with the highest fitness, each
    at the first generation whose best it was, with the genome that grew it (distances not yet
    simulated: ``candidates_from_runs`` adds them).

    ``final`` > 0 adds the ``final`` fittest distinct bodies of the run's last generation
    (``final_population.npz``) not among those: re-scoring a final population finds robust
    walkers that a chaotic best hid. A run still under way offers its last finished
    generation's elites instead (``last_generation``).
    """
    from .evolve import load_run

    run = load_run(run_path)
    if not run.best:
        raise ValueError(f"{run_path}: the run has no finished generation (no best.npz)")
    if final < 0:
        raise ValueError(f"final must be >= 0, got {final}")
    gcfg, name = run.config.growth_config(), run.path.name
    first: dict[bytes, int] = {}
    for g, m in enumerate(run.best["morphology"]):
        if m.any():
            first.setdefault(m.tobytes(), g)
    gens = sorted(first.values(), key=lambda g: (-float(run.best["fitness"][g]), g))[:per_run]
    found = [Candidate(run.best_of(g)[1], (), name, g, float(run.best["fitness"][g]), run.best_of(g)[0], gcfg)
             for g in gens]
    if final:
        bodies, fitness, genomes, gen, _ = last_generation(run)
        seen, added = {c.morphology.tobytes() for c in found}, 0
        for i in sorted(range(len(bodies)), key=lambda i: (-float(fitness[i]), i)):
            key = bodies[i].tobytes()
            if added < final and bodies[i].any() and key not in seen:
                seen.add(key)
                added += 1
                found.append(Candidate(bodies[i], (), name, gen, float(fitness[i]), genomes[i], gcfg))
    return found


def last_generation(run) -> tuple[np.ndarray, np.ndarray, np.ndarray, int, bool]:
    """(bodies, fitness, genomes, generation, finished) of a loaded run's last generation.

    A finished run's is ``final_population.npz``, the whole population. A run still under way
    (``checkpoint.npz``) has evaluated generation ``generation`` last; its checkpoint holds the
    elites carried out of it, the fittest of that generation with their fitness, and their
    bodies are grown again from their genomes, as evolution grew them.
    """
    from . import growth

    from .evolve import checkpoint_state, load_checkpoint_arrays
    from .files import load_npz

    path = run.path / "final_population.npz"
    if path.exists():
        z = load_npz(path, what="a final population", keys=("morphology", "fitness", "population", "generation"),
                     fix="restore it from git")
        return z["morphology"], z["fitness"], z["population"], int(z["generation"]), True
    path = run.path / "checkpoint.npz"
    if not path.exists():
        raise ValueError(f"{run.path}: the run has neither final_population.npz nor checkpoint.npz")
    z = load_checkpoint_arrays(run.path)
    state = checkpoint_state(z, run.config)
    elite, genomes, fitness = state.elite.astype(bool), state.population, state.fitness
    gen = int(z["generation"]) - 1
    if gen < 0 or not elite.any():
        raise ValueError(f"{run.path}: the run has no finished generation yet")
    genomes, fitness = genomes[elite], fitness[elite]
    bodies = growth.grow(genomes, run.config.growth_config(), threads=1).morphology
    return bodies, fitness, genomes, gen, False


def candidates_from_runs(run_paths, per_run: int = 10, fractions=ROBUST_DT_FRAC, final: int = 0,
                         **sim_overrides) -> list[Candidate]:
    """Every run's ``per_run`` best distinct bodies (and ``final`` of its last generation), with
    their distances at ``fractions``."""
    found = [c for p in run_paths for c in run_candidates(p, per_run, final)]
    if not found:
        return []
    dist = robust_distances([c.morphology for c in found], fractions, **sim_overrides)
    return [replace(c, distances=tuple(float(x) for x in d)) for c, d in zip(found, dist)]


def candidates_table(candidates, min_distance: float = MIN_DISTANCE, fractions=ROBUST_DT_FRAC):
    """One row per candidate (a pandas DataFrame): run, generation, evolved fitness, voxels,
    feet, class, robust distance with its range, whether it walks well, whether every cut
    bites it, whether it is eligible by the rule (both), and the distance at each fraction
    (``d<fraction>``)."""
    import pandas as pd

    rows = []
    for c in candidates:
        one_piece = morphology.components(c.morphology)[1] == 1
        rows.append({"run": c.run, "generation": c.generation, "evolved_fitness": c.fitness,
                     "voxels": morphology.num_voxels(c.morphology), "feet": c.feet, "class": shape_class(c.feet),
                     "robust_distance": c.robust_distance, "distance_min": float(np.min(c.distances)),
                     "distance_max": float(np.max(c.distances)), "one_piece": one_piece,
                     "walks_well": bool(one_piece and c.robust_distance >= min_distance),
                     "cuts_bite": cuts_bite(c.morphology), "eligible": eligible(c, min_distance),
                     **{f"d{f}": d for f, d in zip(fractions, c.distances)}})
    return pd.DataFrame(rows)


def write_targets(picks, out_dir, *, fractions=ROBUST_DT_FRAC, min_distance: float = MIN_DISTANCE,
                  extra: dict | None = None) -> list[Path]:
    """``<out_dir>/<class>.vxa`` and ``<class>.json`` (run, generation, robust distance, feet...)."""
    from . import provenance

    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    paths = []
    for cls, c in picks:
        vxa = morphology.write_vxa(c.morphology, out_dir / f"{cls}.vxa")
        if c.genome is not None:  # the growth NCA that grew the target (softregen grow FILE)
            from .evolve import save_genome

            paths.append(save_genome(out_dir / f"{cls}_genome.npz", c.genome, c.growth, run=c.run,
                                     generation=c.generation, fitness=c.fitness))
        info = {"name": cls, **c.record(fractions),
                **({"genome": f"{cls}_genome.npz"} if c.genome is not None else {}),
                "rule": RULE.format(fractions=list(fractions), min_distance=min_distance),
                "code_version": provenance.code_version(), **(extra or {})}
        provenance.atomic_write_text(out_dir / f"{cls}.json", json.dumps(provenance.to_jsonable(info), indent=1) + "\n")
        paths += [vxa, out_dir / f"{cls}.json"]
    return paths
