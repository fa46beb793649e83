"""How much damage can a robot take? Regrowth against the share of the body removed (issue 28).

The paper tests regeneration on seven fixed damages (six cuts of three columns, and in training
a sphere of radius 3; Tables 2-3) and claims recovery from "severe damage". This module measures
how regrowth and walking degrade as the damage grows: for a body and a regeneration method it
removes a fraction F = 0.1 ... 0.9 of the body's voxels in three ways (``random:F``, one
connected ``chunk:F``, and ``ball:F``, a sphere on the body whose radius removes about F; see
``softregen.damage``), regrows, and records per trial

- the similarity of the regrown body to the original (the paper's measure: the share of grid
  cells of the right type) and whether it reaches 99 %;
- for the first few trials of each point, the locomotion recovery: the regrown body's distance
  over the original's (``softregen.sim`` at the paper's 3D settings);

and, separately, the same body damaged again and again (``repeat:K:KIND``, sphere damage),
with the similarity after each round of damage and regrowth.

Two methods regrow: the differentiable NCA of paper section 4.2 (``train-regen``'s model.pt:
grow 60 steps from the seed, damage, 200 steps of regrowth) and the evolved regeneration NCA
of section 4.1 (``regen-evolve``'s best genome: 10 steps from the damaged body, starting from
the target's own growth; trained for the left cut only, so the sweep measures how far it
generalises).

Every trial of a point runs in one batch: one NCA forward over all the trials (the evolved
NCA's genome repeated, one damaged start each), and one simulate call for all the bodies of a
damage kind. A sweep checkpoints after each (method, kind) and, started again on the same
folder, resumes to the same result.
"""

from __future__ import annotations

import json
import time
from dataclasses import asdict, dataclass, fields
from pathlib import Path

import numpy as np
import torch

from . import damage, growth, morphology, provenance

SWEEP_KINDS = ("random", "chunk", "ball")  # ball:F is the sphere removing about F (damage.SphereShare)
METHODS = ("differentiable", "evolved")
REGROWN = 0.99  # a trial "regrows" when its similarity reaches this (the 99 %)
WALKS = 0.9  # ... and "walks" when it goes this far, relative to the original


@dataclass(frozen=True)
class SweepConfig:
    """One damage sweep; presets ``paper`` (the issue's sizes) and ``tiny`` (tests)."""

    fractions: tuple = (0.1, 0.2, 0.3, 0.4, 0.5, 0.6, 0.7, 0.8, 0.9)  # shares of the body removed
    kinds: tuple = SWEEP_KINDS  # damage kinds swept over the fractions
    trials: int = 20  # seeded trials per point (similarity, share regrown)
    locomotion_trials: int = 5  # of those, how many are simulated (the first ones); 0: none
    repeat: str = "repeat:10:sphere:3"  # the repeated damage (training's sphere radius, on the body)
    grow_steps: int = 60  # differentiable NCA: growth steps from the seed (paper 4.2)
    regrow_steps: int = 200  # differentiable NCA: regrowth steps after each damage (paper 4.2)
    sim_time: float = 0.55  # simulated seconds per body (the paper's 3D runs; 0.05 s settle)
    seed: int = 0  # seeds growth, every mask and every regrowth

    def __post_init__(self):
        if not self.fractions or not all(0.0 < f < 1.0 for f in self.fractions):
            raise ValueError(f"fractions must be in (0, 1), got {self.fractions}")
        unknown = set(self.kinds) - set(SWEEP_KINDS)
        if unknown or not self.kinds:
            raise ValueError(f"kinds must be among {', '.join(SWEEP_KINDS)}, got {self.kinds}")
        if self.trials < 1 or not 0 <= self.locomotion_trials <= self.trials:
            raise ValueError("trials must be >= 1 and locomotion_trials in 0..trials")
        if damage.parse(self.repeat).rounds < 1:
            raise ValueError(f"repeat must be a damage, got {self.repeat!r}")
        if self.grow_steps < 0 or self.regrow_steps < 0 or self.sim_time <= 0.05:
            raise ValueError("grow_steps and regrow_steps must be >= 0 and sim_time > 0.05 s (the settle time)")

    @classmethod
    def paper(cls, **kw) -> "SweepConfig":
        return cls(**kw)

    @classmethod
    def tiny(cls, **kw) -> "SweepConfig":
        """Seconds: three fractions, three trials, one simulated (0.1 s), two rounds of repeat."""
        d = dict(fractions=(0.3, 0.6, 0.9), trials=3, locomotion_trials=1, repeat="repeat:2:sphere:1.5",
                 grow_steps=8, regrow_steps=8, sim_time=0.1)
        d.update(kw)
        return cls(**d)

    def to_dict(self) -> dict:
        return {k: list(v) if isinstance(v, tuple) else v for k, v in asdict(self).items()}

    @classmethod
    def from_dict(cls, d: dict) -> "SweepConfig":
        unknown = set(d) - {f.name for f in fields(cls)}
        if unknown:
            raise ValueError(f"unknown SweepConfig fields {sorted(unknown)}")
        return cls(**{k: tuple(v) if isinstance(v, list) else v for k, v in d.items()})


# --- the two regeneration methods, over batches of trials ------------------------------------

class Differentiable:
    """The differentiable NCA (paper 4.2): its state is a (B, Z, Y, X, C) tensor."""

    name = "differentiable"

    def __init__(self, model, payload: dict, *, grow_steps: int = 60, regrow_steps: int = 200):
        self.model, self.cell = model, payload.get("seed_cell")
        self.target = morphology.validate(payload["target"], name="target")
        self.grow_steps, self.regrow_steps = grow_steps, regrow_steps

    def intact(self, n: int, seed: int):
        from .nca import seed_state
        from .train import run_trials

        gen = torch.Generator().manual_seed(int(seed))
        start = seed_state(self.target.shape, self.model.config, generator=gen, batch=n, cell=self.cell)
        return run_trials(self.model, start, self.grow_steps, self.target, seed=seed + 1)[0]

    def types(self, state) -> np.ndarray:
        from .nca import types

        return types(state, self.model.config)

    def damage(self, state, masks):
        return damage.apply_batch(state, masks)

    def regrow(self, state, seed: int):
        from .train import run_trials

        return run_trials(self.model, state, self.regrow_steps, self.target, seed=seed)[0]

    def steps(self) -> int:
        return self.regrow_steps


class Evolved:
    """The evolved regeneration NCA (paper 4.1): state (types, alphas), each (B, Z, Y, X).

    The intact body is the target's own growth (``grown_by``: its genome and growth config),
    whose alphas the surviving cells keep; without it every voxel starts with alpha 1.
    """

    name = "evolved"

    def __init__(self, genome, config, target, *, grown_by=None):
        self.genome = np.asarray(genome, np.float32)
        self.gcfg = config.growth_config()
        self.target = morphology.validate(target, name="target")
        if grown_by is None:
            self.start = (self.target, (self.target > 0).astype(np.float32))
        else:
            dev = growth.grow_one(grown_by[0], grown_by[1], history=True)
            if not np.array_equal(dev.morphology[0], self.target):
                raise ValueError("the growth genome grows a body other than the regeneration run's target")
            self.start = (dev.types[0, -1], dev.alpha[0, -1].astype(np.float32))

    def intact(self, n: int, seed: int):
        return tuple(np.repeat(a[None], n, axis=0) for a in self.start)

    def types(self, state) -> np.ndarray:
        return np.asarray(state[0], np.uint8)

    def damage(self, state, masks):
        masks = np.asarray(masks, bool)
        return np.where(masks, 0, state[0]).astype(np.uint8), np.where(masks, 0.0, state[1]).astype(np.float32)

    def regrow(self, state, seed: int):
        n = len(state[0])
        dev = growth.grow(np.repeat(self.genome[None], n, axis=0), self.gcfg, history=True, threads=1, start=state)
        return dev.types[:, -1], dev.alpha[:, -1]

    def steps(self) -> int:
        return self.gcfg.steps


# --- trials ------------------------------------------------------------------------------------

def _seed(*parts) -> int:
    return int(np.random.SeedSequence([int(p) for p in parts]).generate_state(1)[0])


def _masks(dmg: damage.Damage, bodies: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """One mask per body; a body with no voxels left gets an empty mask."""
    return np.stack([dmg.mask(b, rng) if b.any() else np.zeros(b.shape, bool) for b in bodies])


def similarities(bodies: np.ndarray, target: np.ndarray) -> np.ndarray:
    """(B,) share of grid cells of each body whose type is the target's (the paper's similarity)."""
    return (bodies == target[None]).reshape(len(bodies), -1).mean(1)


def regrow_trials(method, dmg: damage.Damage, trials: int, *, seed: int = 0, intact=None) -> dict:
    """Damage ``trials`` intact bodies with ``dmg`` (each round of a repeat on what the last
    regrowth left) and regrow, all trials in one batch.

    Returns per trial and round (arrays (rounds, trials)): ``removed``, the share of the body's
    voxels the damage removed; ``removed_all``, whether it removed every voxel (a body
    already empty, which no damage can hit, is not counted); ``similarity_damaged`` and ``similarity``; and the intact, damaged and
    regrown bodies of the last round, (trials, Z, Y, X). ``regrow_s`` is the time spent regrowing.
    """
    state = method.intact(trials, seed) if intact is None else intact
    target = method.target
    grown = method.types(state)
    out = {k: [] for k in ("removed", "removed_all", "similarity_damaged", "similarity")}
    regrow_s = 0.0
    for r in range(dmg.rounds):
        bodies = method.types(state)
        masks = _masks(dmg.each, bodies, np.random.default_rng(_seed(seed, 1, r)))
        voxels = (bodies > 0).reshape(trials, -1).sum(1)
        hit = ((bodies > 0) & masks).reshape(trials, -1).sum(1)
        out["removed"].append(hit / np.maximum(voxels, 1))
        out["removed_all"].append((hit == voxels) & (voxels > 0))
        state = method.damage(state, masks)
        damaged = method.types(state)
        out["similarity_damaged"].append(similarities(damaged, target))
        t = time.perf_counter()
        state = method.regrow(state, _seed(seed, 2, r))
        regrow_s += time.perf_counter() - t
        out["similarity"].append(similarities(method.types(state), target))
    res = {k: np.array(v) for k, v in out.items()}
    res.update(grown=grown, damaged=damaged, regrown=method.types(state), regrow_s=regrow_s)
    return res


def distances(bodies, sim_time: float = 0.55) -> np.ndarray:
    """Distances (voxel lengths) of bodies at the paper's 3D settings, in one simulate call."""
    from .metrics import distances as simulate
    from .sim import SimConfig

    if not len(bodies):
        return np.zeros(0)
    return np.array(simulate(list(bodies), SimConfig.paper_3d(sim_time=sim_time)))


# --- the sweep ---------------------------------------------------------------------------------

def _rows(method: str, kind: str, fraction: float, res: dict, r: int = 0) -> list:
    return [{"method": method, "kind": kind, "fraction": fraction, "trial": t,
             "removed": float(res["removed"][r, t]), "removed_all": bool(res["removed_all"][r, t]),
             "similarity_damaged": float(res["similarity_damaged"][r, t]),
             "similarity": float(res["similarity"][r, t])} for t in range(res["removed"].shape[1])]


def _unit(method, cfg: SweepConfig, kind: str, original: float | None) -> dict:
    """One method and damage kind over every fraction: trial rows, example bodies, locomotion."""
    intact = method.intact(cfg.trials, _seed(cfg.seed, 0))
    rows, examples, walkers, regrow_s = [], {}, [], 0.0
    for i, f in enumerate(cfg.fractions):
        res = regrow_trials(method, damage.parse(f"{kind}:{f:g}"), cfg.trials,
                            seed=_seed(cfg.seed, 10 + SWEEP_KINDS.index(kind), i), intact=intact)
        regrow_s += res["regrow_s"]
        rows += _rows(method.name, kind, f, res)
        examples[f"{f:g}"] = {"damaged": res["damaged"][0].tolist(), "regrown": res["regrown"][0].tolist()}
        walkers.append(res["regrown"][:cfg.locomotion_trials])
    if cfg.locomotion_trials and original is not None:
        d = distances(np.concatenate(walkers), cfg.sim_time).reshape(len(cfg.fractions), cfg.locomotion_trials)
        for i in range(len(cfg.fractions)):
            for t in range(cfg.locomotion_trials):
                row = rows[i * cfg.trials + t]
                row["distance"] = float(d[i, t])
                row["locomotion"] = float(d[i, t] / original) if original > 0 else None
    return {"rows": rows, "examples": examples, "regrow_s": regrow_s,
            "trials": cfg.trials * len(cfg.fractions), "steps": method.steps()}


def _repeat_unit(method, cfg: SweepConfig, original: float | None) -> dict:
    dmg = damage.parse(cfg.repeat)
    res = regrow_trials(method, dmg, cfg.trials, seed=_seed(cfg.seed, 20),
                        intact=method.intact(cfg.trials, _seed(cfg.seed, 0)))
    rows = [{"method": method.name, "damage": cfg.repeat, "round": r + 1, "trial": t,
             "removed": float(res["removed"][r, t]), "removed_all": bool(res["removed_all"][r, t]),
             "similarity_damaged": float(res["similarity_damaged"][r, t]),
             "similarity": float(res["similarity"][r, t])}
            for r in range(dmg.rounds) for t in range(cfg.trials)]
    if cfg.locomotion_trials and original is not None:
        d = distances(res["regrown"][:cfg.locomotion_trials], cfg.sim_time)
        for t, dist in enumerate(d):
            row = rows[(dmg.rounds - 1) * cfg.trials + t]
            row["distance"] = float(dist)
            row["locomotion"] = float(dist / original) if original > 0 else None
    return {"rows": rows, "regrown": res["regrown"][0].tolist(), "regrow_s": res["regrow_s"],
            "trials": cfg.trials * dmg.rounds, "steps": method.steps()}


def run(methods, cfg: SweepConfig, out, *, locomotion: bool = True, progress: bool = True) -> dict:
    """Sweep every method of ``methods`` (objects as ``Differentiable`` / ``Evolved``, on one
    target) over ``cfg``; write ``out``: ``trials.csv``, ``repeat.csv``, ``examples.json`` and
    ``summary.json`` (config, seed, code version, wall time, the table). Each (method, kind)
    is checkpointed in ``out/parts/`` and skipped when run again with the same config."""
    import pandas as pd
    from tqdm.auto import tqdm

    out = Path(out)
    targets = [m.target for m in methods]
    if any(not np.array_equal(t, targets[0]) for t in targets):
        raise ValueError("the methods regrow different targets; a sweep compares them on one body")
    target = targets[0]
    (out / "parts").mkdir(parents=True, exist_ok=True)
    saved = out / "parts" / "config.json"
    key = {"config": cfg.to_dict(), "locomotion": locomotion, "methods": [m.name for m in methods]}
    if saved.exists() and json.loads(saved.read_text()) != key:
        raise ValueError(f"{out} holds a sweep with other settings ({saved}); use another --out")
    provenance.atomic_write_json(saved, key)
    t0 = time.time()
    prov = provenance.record(cfg.to_dict(), cfg.seed, locomotion=locomotion, methods=[m.name for m in methods])
    original = float(distances([target], cfg.sim_time)[0]) if locomotion and cfg.locomotion_trials else None
    units = [(m, k) for m in methods for k in (*cfg.kinds, "repeat")]
    parts, wall = {}, 0.0
    bar = tqdm(units, disable=not progress, desc="damage sweep")
    for m, k in bar:
        path = out / "parts" / f"{m.name}-{k}.json"
        bar.set_description(f"{m.name} {k}")
        if not path.exists():
            t = time.time()
            part = _repeat_unit(m, cfg, original) if k == "repeat" else _unit(m, cfg, k, original)
            part["wall_s"] = time.time() - t
            provenance.atomic_write_json(path, part)
        parts[(m.name, k)] = json.loads(path.read_text())
        wall += parts[(m.name, k)]["wall_s"]
    trials = pd.DataFrame([r for (m, k), p in parts.items() if k != "repeat" for r in p["rows"]])
    repeat = pd.DataFrame([r for (m, k), p in parts.items() if k == "repeat" for r in p["rows"]])
    trials.to_csv(out / "trials.csv", index=False)
    repeat.to_csv(out / "repeat.csv", index=False)
    examples = {m: {k: parts[(m, k)]["examples"] for k in cfg.kinds} for m in (x.name for x in methods)}
    for m in examples:
        examples[m]["repeat"] = parts[(m, "repeat")]["regrown"]
    provenance.atomic_write_json(out / "examples.json", {"target": target.tolist(), "bodies": examples})
    speed = {m.name: {"trials": sum(parts[(m.name, k)]["trials"] for k in (*cfg.kinds, "repeat")),
                      "regrow_s": sum(parts[(m.name, k)]["regrow_s"] for k in (*cfg.kinds, "repeat")),
                      "steps_per_trial": parts[(m.name, cfg.kinds[0])]["steps"]} for m in methods}
    for s in speed.values():
        s["trials_per_s"] = s["trials"] / s["regrow_s"] if s["regrow_s"] > 0 else None
    summary = {"original_distance": original, "units_wall_s": wall, "wall_s_this_call": time.time() - t0,
               "regrowth_speed": speed, "table": table(trials).to_dict(orient="records"),
               "repeat_final": repeat_final(repeat).to_dict(orient="records"),
               "provenance": prov}  # the code version of this call's start
    provenance.atomic_write_json(out / "summary.json", summary)
    return summary


# --- reading a sweep -----------------------------------------------------------------------------

def _largest_passing(frac_ok) -> float:
    """The largest fraction up to which every fraction passes (0.0 when the smallest fails)."""
    best = 0.0
    for f, ok in sorted(frac_ok):
        if not ok:
            break
        best = f
    return best


def table(trials) -> "pd.DataFrame":
    """Per method and kind: the largest fraction at which (and at every smaller one) the median
    trial regrows to >= 99 %, the same with walking >= 90 % of the original too (median of the
    simulated trials), and at 0.3/0.6/0.9 the median similarity and the share regrown."""
    import pandas as pd

    rows = []
    for (m, k), g in trials.groupby(["method", "kind"], sort=False):
        per = g.groupby("fraction")
        sim = per["similarity"].median()
        walk = per["locomotion"].median() if "locomotion" in g else pd.Series(np.nan, index=sim.index)
        row = {"method": m, "kind": k,
               "largest_regrown": _largest_passing((f, s >= REGROWN) for f, s in sim.items()),
               "largest_regrown_and_walking": _largest_passing(
                   (f, sim[f] >= REGROWN and walk.get(f, np.nan) >= WALKS) for f in sim.index)}
        for f in (0.3, 0.6, 0.9):
            if f in sim.index:
                row[f"median_similarity_{f:g}"] = float(sim[f])
                row[f"share_regrown_{f:g}"] = float((per.get_group(f)["similarity"] >= REGROWN).mean())
        rows.append(row)
    return pd.DataFrame(rows)


def repeat_final(repeat) -> "pd.DataFrame":
    """Per method: the mean and median similarity after the last round of repeated damage."""
    import pandas as pd

    last = repeat[repeat["round"] == repeat["round"].max()]
    return pd.DataFrame([{"method": m, "rounds": int(g["round"].iloc[0]), "mean_similarity": float(g["similarity"].mean()),
                          "median_similarity": float(g["similarity"].median()),
                          "share_regrown": float((g["similarity"] >= REGROWN).mean())}
                         for m, g in last.groupby("method", sort=False)])


def load(path) -> dict:
    """A finished sweep folder: trials and repeat tables, examples and summary."""
    import pandas as pd

    path = Path(path)
    for f in ("trials.csv", "repeat.csv", "examples.json", "summary.json"):
        if not (path / f).exists():
            raise FileNotFoundError(f"{path} holds no finished damage sweep (no {f})")
    return {"trials": pd.read_csv(path / "trials.csv"), "repeat": pd.read_csv(path / "repeat.csv"),
            "examples": json.loads((path / "examples.json").read_text()),
            "summary": json.loads((path / "summary.json").read_text())}
