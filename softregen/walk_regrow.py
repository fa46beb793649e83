"""Regrowth while walking: a robot damaged in mid-stride regrows its body as it keeps walking.

The paper damages and regrows off-line: a body is cut, the NCA regrows it on its grid, and the
regrown body is simulated from rest (section 4.2, Table 2). Here the two run together, in one
simulation whose body changes as it goes (``softregen.sim.live``):

1. the differentiable NCA (``data/regen/<target>/model.pt``) grows the target from its seed
   (``grow_steps``, 60 as in the paper), and the grown body walks at the paper's 3D settings;
2. at ``damage_time`` (a whole number of actuation cycles) the damage strikes the NCA's
   state and the body at once: the cut voxels vanish from the running simulation;
3. from then on the NCA takes one step every ``1 / nca_per_cycle`` of an actuation cycle, and
   after each step the body becomes the NCA's body: cells that came alive are placed against
   their neighbours as they are at that moment, cells that died are taken away.

The simulated body is one face-connected piece of the NCA's body (``body_piece``): a cut that
splits the body leaves the smaller pieces behind as debris, and what the NCA grows back onto
the body joins it. Similarity is the paper's, over the NCA's whole grid.

Speed is distance per actuation cycle: the horizontal displacement of the body's centre of mass
over the cycle, in voxel lengths, summed over the segments between changes of the body (an
added or removed voxel moves the centre of mass without any motion; those jumps are left out).
"""

from __future__ import annotations

import math
import time
from dataclasses import asdict, dataclass, replace

import numpy as np

from . import damage, morphology

SETTLE_CYCLES = 3  # cycles after t = 0 left out of the speed before the damage (0.05 s settle, then one to start)
AFTER_CYCLES = 2  # cycles after the damage that make "just after"
REGROWN_CYCLES = 10  # the last cycles of the run that make "regrown"
SIMILAR = 0.99  # the similarity that counts as regrown (as in the damage sweeps)


@dataclass(frozen=True)
class WalkRegrowConfig:
    """One walk with damage and regrowth; ``paper`` (the default) and ``tiny`` (tests) presets."""

    damage_time: float = 0.3  # s: when the damage strikes (rounded to whole actuation cycles; 10 cycles after settling)
    regrow_time: float = 1.25  # s of walking after the damage: 200 NCA steps at 4 a cycle, the paper's regrowth
    nca_per_cycle: int = 4  # NCA steps per actuation cycle (one per quarter cycle)
    grow_steps: int = 60  # NCA growth steps from the seed before walking (paper 4.2)
    frames_per_cycle: int = 0  # voxel positions recorded per cycle, for GIFs and views (0: none)
    window: int = 4  # cycles in the running mean that decides when the speed has come back
    recovered: float = 0.9  # the share of the speed before the damage that counts as come back
    seed: int = 0  # seeds the growth, the damage and the NCA's stochastic updates

    def __post_init__(self):
        if not (math.isfinite(self.damage_time) and self.damage_time > 0.1):
            raise ValueError(f"damage_time must be > 0.1 s (the settle time and a few cycles of walking), "
                             f"got {self.damage_time}")
        if not (math.isfinite(self.regrow_time) and self.regrow_time > 0):
            raise ValueError(f"regrow_time must be > 0 s, got {self.regrow_time}")
        if self.nca_per_cycle < 1 or self.grow_steps < 0 or self.window < 1 or self.frames_per_cycle < 0:
            raise ValueError("nca_per_cycle and window must be >= 1, grow_steps and frames_per_cycle >= 0")
        if self.frames_per_cycle and self.nca_per_cycle % self.frames_per_cycle:
            raise ValueError(f"frames_per_cycle ({self.frames_per_cycle}) must divide nca_per_cycle "
                             f"({self.nca_per_cycle})")
        if not 0 < self.recovered <= 1:
            raise ValueError(f"recovered must be in (0, 1], got {self.recovered}")

    @classmethod
    def paper(cls, **kw) -> "WalkRegrowConfig":
        return cls(**kw)

    @classmethod
    def tiny(cls, **kw) -> "WalkRegrowConfig":
        """Seconds: damage after 0.15 s, 0.1 s of regrowth at 2 NCA steps a cycle."""
        d = dict(damage_time=0.15, regrow_time=0.1, nca_per_cycle=2, grow_steps=8, window=2)
        d.update(kw)
        return cls(**d)

    def to_dict(self) -> dict:
        return asdict(self)


def body_piece(grid_body: np.ndarray, walking: np.ndarray) -> np.ndarray:
    """The piece of the NCA's body that is simulated: the face-connected piece of ``grid_body``
    with the most voxels in common with the ``walking`` body (ties, or none in common: the
    largest, then the first in raster order). Other pieces are debris: a piece cut off from the
    body no longer moves with it, and rejoining it would join bodies that have drifted apart,
    with links stretched across the gap; it comes back, placed against the body, once the NCA
    joins it to the body on the grid."""
    labels, n = morphology.components(grid_body)
    if n <= 1:
        return grid_body.copy()
    sizes = np.bincount(labels.ravel(), minlength=n + 1)[1:]
    common = np.bincount(labels[walking > 0].ravel(), minlength=n + 1)[1:]
    keep = 1 + int(np.lexsort((np.arange(n), -sizes, -common))[0])
    return np.where(labels == keep, grid_body, 0).astype(np.uint8)


def _similarity(bodies: np.ndarray, target: np.ndarray) -> np.ndarray:
    return (bodies == target[None]).reshape(len(bodies), -1).mean(1)


def recovery_time(speed: np.ndarray, before: float, start: int, window: int, share: float) -> int | None:
    """The cycle index c >= ``start`` + window - 1 from which on the running mean speed (of each
    ``window`` cycles ending at c or later, all after ``start``) stays at or above ``share`` x
    ``before`` to the end of the run: a recovery that lasts, not the flailing of a body just cut
    (which can move its centre of mass faster than it walked). None if the run ends below it."""
    means = [np.mean(speed[c - window + 1:c + 1]) for c in range(start + window - 1, len(speed))]
    ok = np.asarray(means) >= share * before
    if not len(ok) or not ok[-1]:
        return None
    below = np.flatnonzero(~ok)
    return start + window - 1 + (int(below[-1]) + 1 if len(below) else 0)


FALLEN = 45.0  # degrees of tilt beyond the body's tilt before the damage that count as a fall


def fall_time(tilts, before: float, damage_cycle: int, cycle_s: float) -> float | None:
    """Seconds after the damage to the end of the first cycle whose tilt is more than FALLEN
    degrees from ``before`` (the tilt at the damage); None if it never is."""
    for c in range(damage_cycle, len(tilts)):
        if abs(tilts[c] - before) > FALLEN:
            return (c + 1 - damage_cycle) * cycle_s
    return None


def tilt(quaternions: np.ndarray) -> float:
    """Degrees between the world's up and the body's up (the mean of its voxels' turned z axes)."""
    q = np.asarray(quaternions, float).reshape(-1, 4)
    w, x, y, z = q.T
    up = np.stack([2 * (x * z + w * y), 2 * (y * z - w * x), 1 - 2 * (x * x + y * y)], 1).mean(0)
    return float(np.degrees(np.arccos(np.clip(up[2] / max(np.linalg.norm(up), 1e-12), -1.0, 1.0))))


def walk_regrow(model, payload: dict, damages, config: WalkRegrowConfig = WalkRegrowConfig(), *,
                sim_config=None, progress=None) -> dict:
    """Walk the grown target once per damage of ``damages`` (names of ``softregen.damage``, one
    robot each, all in one simulation), damage each at ``config.damage_time`` and regrow it while
    it walks. Returns plain data (JSON-ready): per robot its speed per cycle, similarity and
    voxels per NCA step, what the edits did, and the summary figures.

    ``sim_config`` (default ``SimConfig.paper_3d()``) gives the physics; its sim_time is set
    from the config. A robot that diverges is reported with ``diverged`` set and no figures.
    """
    import torch

    from .nca import grow, types
    from .sim import SimConfig
    from .sim.layout import pack
    from .sim.live import LiveSim

    from . import provenance

    start_wall = time.perf_counter()
    record = provenance.record(config, config.seed, damages=[str(d) for d in damages])
    target = morphology.validate(payload["target"], name="target")
    kinds = [damage.parse(d) if isinstance(d, str) else d for d in damages]
    if not kinds:
        raise ValueError("walk_regrow needs at least one damage")
    for k in kinds:
        if k.rounds > 1:
            raise damage.DamageError(f"damage {str(k)!r} strikes {k.rounds} times; a walk takes one damage at --at")
    B = len(kinds)
    grown = grow(model, target.shape, config.grow_steps, seed=config.seed, cell=payload.get("seed_cell"))
    body = types(grown, model.config)
    if not body.any():
        raise ValueError(f"the NCA grows nothing from its seed in {config.grow_steps} steps")
    state = grown[None].repeat(B, 1, 1, 1, 1)

    base = sim_config or SimConfig.paper_3d()
    dt = float(pack([body], base).dt[0])  # the body's time step, to cut the run into whole segments
    period = float(base.temp_period)
    seg = max(1, round(period / (config.nca_per_cycle * dt)))  # physics steps per NCA step
    npc = config.nca_per_cycle
    damage_cycle = max(SETTLE_CYCLES + 1, round(config.damage_time / (npc * seg * dt)))
    n_cycles = damage_cycle + max(1, round(config.regrow_time / (npc * seg * dt)))
    n_segments = n_cycles * npc
    sim = replace(base, sim_time=(n_segments * seg + 1) * dt)
    live = LiveSim([body] * B, sim)
    L = sim.voxel_size

    gen = torch.Generator().manual_seed(int(config.seed) + 1)
    every = npc // config.frames_per_cycle if config.frames_per_cycle else 0
    disp = np.zeros((n_segments, B, 2))  # centre-of-mass displacement of each segment, m
    nca_t, nca_sim, nca_vox = [], [], []
    edits = [dict(added=0, removed=0, retyped=0, new_links=0, max_link_strain=0.0) for _ in range(B)]
    frames = [[] for _ in range(B)]
    removed_share = np.zeros(B)
    tilt_before = [0.0] * B
    cycle_tilt = []  # per cycle, per robot: degrees from upright
    damaged_sim = np.zeros(B)

    def keep_frame(s):
        if every and s % every == 0:
            pos = live.positions()
            t = float(live.time()[0])
            for r in range(B):
                frames[r].append({"t": t, "body": live.bodies[r].copy(), "pos": pos[r].copy()})

    keep_frame(0)
    before = live.centre_of_mass()[:, :2]
    for s in range(n_segments):
        live.run(seg)
        after = live.centre_of_mass()[:, :2]
        disp[s] = after - before
        before = after
        if (s + 1) % npc == 0:  # the body's tilt at each cycle's end (before any change of the body)
            cycle_tilt.append([tilt(q) if len(q) else 0.0 for q in live.orientations()])
        bodies = None
        if s + 1 == damage_cycle * npc:
            tilt_before = list(cycle_tilt[-1])
            rng = [np.random.default_rng([int(config.seed), 7, r]) for r in range(B)]
            masks = np.stack([k.mask(body, rng[r]) for r, k in enumerate(kinds)])
            hit = (body[None] > 0) & masks
            removed_share = hit.reshape(B, -1).sum(1) / max(1, int((body > 0).sum()))
            state = damage.apply_batch(state, masks)
            bodies = types(state, model.config)
            damaged_sim = _similarity(bodies, target)
        elif s + 1 > damage_cycle * npc:
            with torch.no_grad():
                state = model(state, 1, generator=gen)
            bodies = types(state, model.config)
        if bodies is not None:
            walking = [body_piece(b, w) for b, w in zip(bodies, live.bodies)]
            for r, e in enumerate(live.edit(walking)):
                for k in ("added", "removed", "retyped", "new_links"):
                    edits[r][k] += getattr(e, k)
                edits[r]["max_link_strain"] = max(edits[r]["max_link_strain"], e.max_link_strain)
            before = live.centre_of_mass()[:, :2]  # an edit moves the centre of mass: not travel
            nca_t.append(float(live.time()[0]))
            nca_sim.append(_similarity(bodies, target))
            nca_vox.append((bodies > 0).reshape(B, -1).sum(1))
        keep_frame(s + 1)
        if progress is not None:
            progress(s + 1, n_segments)

    diverged = live.diverged()
    tilts = [tilt(q) if len(q) else 0.0 for q in live.orientations()]
    waiting = live.waiting_links()
    final_bodies = [b.copy() for b in live.bodies]
    # the paper's protocol for comparison: the grown body and each final body simulated from
    # rest (0.55 s: 20 cycles after the settle time)
    from .metrics import distances

    offline_cycles = (0.55 - base.settle_time) / period
    offline = np.asarray(distances([body, *final_bodies], replace(base, sim_time=0.55))) / offline_cycles
    cycle_disp = disp.reshape(n_cycles, npc, B, 2).sum(1)  # (cycles, B, 2)
    speed = np.hypot(cycle_disp[..., 0], cycle_disp[..., 1]) / L  # voxel lengths per cycle
    cycle_s = npc * seg * dt
    t_damage = damage_cycle * cycle_s
    nca_sim = np.array(nca_sim).reshape(-1, B)
    nca_vox = np.array(nca_vox).reshape(-1, B)
    robots = []
    for r, k in enumerate(kinds):
        row = {"damage": str(k), "diverged": bool(diverged[r]), "removed_share": float(removed_share[r]),
               "similarity_damaged": float(damaged_sim[r]), "edits": {**edits[r], "waiting_links": waiting[r]},
               "tilt_before": tilt_before[r], "tilt_final": tilts[r], "final_body": final_bodies[r].tolist(),
               "speed_offline": float(offline[1 + r]),
               "speed": speed[:, r].tolist(), "similarity": nca_sim[:, r].tolist(),
               "voxels": nca_vox[:, r].astype(int).tolist(),
               "tilt": [float(c[r]) for c in cycle_tilt]}
        if not diverged[r]:
            v = speed[:, r]
            before = float(np.mean(v[SETTLE_CYCLES:damage_cycle]))
            after = float(np.mean(v[damage_cycle:damage_cycle + AFTER_CYCLES]))
            regrown = float(np.mean(v[-REGROWN_CYCLES:]))
            hit99 = np.flatnonzero(nca_sim[:, r] >= SIMILAR)
            back = recovery_time(v, before, damage_cycle, config.window, config.recovered)
            row.update(speed_before=before, speed_after=after, speed_regrown=regrown,
                       after_ratio=after / before if before > 0 else None,
                       regrown_ratio=regrown / before if before > 0 else None,
                       offline_ratio=float(offline[1 + r] / offline[0]) if offline[0] > 0 else None,
                       similarity_final=float(nca_sim[-1, r]),
                       time_to_similar=(nca_t[hit99[0]] - t_damage) if len(hit99) else None,
                       time_to_recover=((back + 1) * cycle_s - t_damage) if back is not None else None,
                       time_to_fall=fall_time([c[r] for c in cycle_tilt], tilt_before[r], damage_cycle, cycle_s))
        robots.append(row)
    out = {"config": config.to_dict(), "target_voxels": int((target > 0).sum()),
           "similarity_grown": float(_similarity(body[None], target)[0]), "grown": body.tolist(),
           "speed_offline_grown": float(offline[0]),
           "dt": dt, "steps_per_nca_step": seg, "cycle_s": cycle_s, "cycles": n_cycles,
           "damage_cycle": damage_cycle, "damage_time": t_damage, "sim_time": n_segments * seg * dt,
           "nca_times": nca_t, "cycle_end": ((np.arange(n_cycles) + 1) * cycle_s).tolist(),
           "robots": robots, "wall_s": time.perf_counter() - start_wall, "provenance": record}
    if every:
        out["frames"] = frames
    return out


def summary_table(result: dict, target: str = ""):
    """One row per robot of a ``walk_regrow`` result: speeds before, just after and regrown, and
    the times (s after the damage) to 99 % similarity and to the speed coming back."""
    import pandas as pd

    rows = []
    for r in result["robots"]:
        rows.append({"target": target, "damage": r["damage"], "removed %": 100 * r["removed_share"],
                     "before": r.get("speed_before"), "just after": r.get("speed_after"),
                     "regrown": r.get("speed_regrown"),
                     "just after %": None if r.get("after_ratio") is None else 100 * r["after_ratio"],
                     "regrown %": None if r.get("regrown_ratio") is None else 100 * r["regrown_ratio"],
                     "off-line regrown %": None if r.get("offline_ratio") is None else 100 * r["offline_ratio"],
                     "tilt before, deg": r.get("tilt_before"), "tilt, deg": r.get("tilt_final"),
                     "fell after, s": r.get("time_to_fall"),
                     "waiting links": r["edits"].get("waiting_links"),
                     "to 99 % similar, s": r.get("time_to_similar"),
                     "to 90 % speed, s": r.get("time_to_recover"), "diverged": r["diverged"]})
    return pd.DataFrame(rows)
