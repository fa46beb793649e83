"""Pool training with damage: the paper's Algorithm 1 (section 4.2).

One NCA is trained by gradient descent to grow a target morphology from a single seed cell
and to keep it, or regrow it, after damage::

    pool <- 32 seeds
    repeat (up to 20,000 steps, or until the loss falls below a threshold):
        sample 5 pool members; sort them by loss, worst first
        replace the worst by a fresh seed; damage the two best with a sphere of radius 3
        run the NCA for T ~ U[48, 64] steps; loss = 0.5 CE(non-empty) + 0.5 CE(empty) + IoU
        one Adam step (decayed by 0.9999 per step); write the outputs back to the pool

Four settings depart from the paper's text and from the authors' released lr (2e-4); with
them a 7x7x7 body trains in hundreds of steps, without them the pool collapses (see
data/MANIFEST.md):

- ``alive_weight`` 1: the loss gains MSE(clip(alive, 0, 1), target occupancy), the alive-channel
  term of Sudhakaran et al.'s BCE-loss variant. Without it the alive channel gets no direct
  training signal (the argmax IoU carries no gradient and the alive masks are hard thresholds);
  the alive values drift below the 0.1 threshold, the pool fills with dead states, and the
  model grows nothing.
- ``grad_norm``: each parameter's gradient is scaled to unit L2 norm before Adam, as in
  Mordvintsev et al.'s growing-NCA training (it keeps the updates bounded through 48-64 unrolled
  steps).
- ``overflow_weight`` 1: the loss gains the amount by which state values exceed +-5 (Niklasson
  et al.'s overflow loss). Without it, at lr 2e-3 the pool's states blew up after 600-1200
  steps (loss 1e9 and more) and every cell died; with it legged-025 trained past that point
  to similarity 1.0.
- ``lr`` 2e-3: the learning rate of Sudhakaran et al.'s regenerating 3D configurations and of
  Mordvintsev et al.; 2e-4 (the authors' release) also trains, about five times slower per step.

Two more settings keep the pool from dying at the start (issue 11): the update network's last
layer starts at zero (``last_layer_init``; Mordvintsev et al.), so that the first unrolled steps
cannot push the seed's alive value below the threshold, and the seed goes on the target's
filled cell nearest the grid centre when the centre is empty (``seed_placement``). What remains
is guarded: after ``dead_patience`` steps with every pool state dead the run restarts from a
fresh initialisation drawn from its seed (``attempt_seed``), and after ``max_restarts`` it fails
(``TrainingFailed``: no model.pt). By default a run stops once the training batches' mean
similarity over 200 steps reaches 0.999, within the paper's 20,000-step budget.

The IoU term of the authors' code is ``1 - IoU`` of the non-empty cells taken from an argmax
and carries no gradient (it only shifts the loss used to rank pool members); ``iou="soft"``
uses a differentiable IoU of the predicted non-empty probability instead.

A run lives in one folder: ``config.json`` (configuration, seed, target, code version),
``loss.csv`` (one row per step), ``checkpoint.pt`` (written atomically every
``checkpoint_every`` steps; a rerun of the same command resumes from it and reproduces the
uninterrupted run exactly), ``model.pt`` and ``summary.json`` at the end.
"""

from __future__ import annotations

import csv
import io
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np
import torch
import torch.nn.functional as F

from . import damage, morphology, provenance
from .nca import EMPTY, NCA, NCAConfig, centre_cell, save_model, seed_cell, seed_state


@dataclass(frozen=True)
class TrainConfig:
    pool_size: int = 32              # pool of states (Algorithm 1)
    batch_size: int = 5              # pool members per step
    num_damaged: int = 2             # best members of a batch that get sphere damage
    damage_radius: float = 3.0       # sphere damage radius, in cells
    min_steps: int = 48              # NCA steps per training step ~ U[min_steps, max_steps]
    max_steps: int = 64              #   (inclusive)
    lr: float = 2e-3                 # Adam learning rate (Sudhakaran et al.; the authors' release: 2e-4)
    lr_decay: float = 0.9999         # exponential lr decay per training step
    steps: int = 20000               # maximum number of training steps (the paper's), restarts included
    loss_threshold: float = 0.0      # stop once the mean loss of the last `threshold_window` steps is below this (0: never)
    similarity_threshold: float = 0.999  # stop once the mean batch similarity of the last `threshold_window` steps reaches this (0: never)
    threshold_window: int = 200      # steps averaged for the stopping tests
    iou: str = "argmax"              # IoU term: "argmax" (reference, no gradient) or "soft" (differentiable)
    checkpoint_every: int = 250      # training steps between checkpoints
    threads: int = 1                 # torch threads (fixed so that a resumed run reproduces exactly)
    grad_norm: bool = True           # scale each parameter's gradient to unit L2 norm before Adam (Mordvintsev et al.)
    alive_weight: float = 1.0        # weight of the MSE(clip(alive, 0, 1), target occupancy) term (0: the paper's loss)
    overflow_weight: float = 1.0     # weight of the penalty on state values outside +-overflow_bound (0: off)
    overflow_bound: float = 5.0      #   (Niklasson et al.'s overflow loss; keeps the pool's states bounded)
    last_layer_init: str = "zero"    # the update's last layer starts at "zero" (Mordvintsev et al.) or "normal" N(0, init_std) (the authors)
    seed_placement: str = "nearest"  # seed cell: "centre" of the grid (the paper), or "nearest" filled target cell to it
    dead_patience: int = 20          # restart once every pool state has been dead for this many consecutive steps (0: never)
    max_restarts: int = 3            # fresh initialisations (drawn from the seed) before the run is declared failed
    nca: NCAConfig = field(default_factory=NCAConfig)  # the network

    def __post_init__(self):
        if self.iou not in ("argmax", "soft"):
            raise ValueError(f"iou must be 'argmax' or 'soft', got {self.iou!r}")
        if not 1 <= self.batch_size <= self.pool_size:
            raise ValueError(f"batch_size must be in 1..pool_size={self.pool_size}, got {self.batch_size}")
        if not 0 <= self.num_damaged < self.batch_size:
            raise ValueError(f"num_damaged must be in 0..batch_size-1, got {self.num_damaged}")
        if not 1 <= self.min_steps <= self.max_steps:
            raise ValueError(f"need 1 <= min_steps <= max_steps, got {self.min_steps}, {self.max_steps}")
        if self.steps < 0 or self.checkpoint_every < 1 or self.threshold_window < 1:
            raise ValueError("steps must be >= 0, checkpoint_every and threshold_window >= 1")
        if not 0.0 <= self.similarity_threshold <= 1.0:
            raise ValueError(f"similarity_threshold must be in [0, 1], got {self.similarity_threshold}")
        if self.lr <= 0 or self.alive_weight < 0:
            raise ValueError(f"need lr > 0 and alive_weight >= 0, got {self.lr}, {self.alive_weight}")
        if self.last_layer_init not in ("zero", "normal"):
            raise ValueError(f"last_layer_init must be 'zero' or 'normal', got {self.last_layer_init!r}")
        if self.seed_placement not in ("nearest", "centre"):
            raise ValueError(f"seed_placement must be 'nearest' or 'centre', got {self.seed_placement!r}")
        if self.dead_patience < 0 or self.max_restarts < 0:
            raise ValueError("dead_patience and max_restarts must be >= 0")

    @classmethod
    def paper(cls, **kw) -> "TrainConfig":
        """Algorithm 1 with the authors' released network (depthwise perception, 32-32)."""
        return cls(**kw)

    @classmethod
    def before_issue_11(cls, **kw) -> "TrainConfig":
        """The defaults before the zero-initialised last layer and the seed on the body:
        the authors' N(0, 0.1) last layer and the seed at the grid centre, no stopping rule
        (bench/regen_sweep.py compares them)."""
        return cls(**{**dict(last_layer_init="normal", seed_placement="centre", similarity_threshold=0.0,
                             threshold_window=100), **kw})

    @classmethod
    def tiny(cls, **kw) -> "TrainConfig":
        """A toy run for tests and SCALE=tiny notebooks: few, short steps."""
        base = dict(pool_size=8, batch_size=4, min_steps=6, max_steps=8, steps=20, lr=2e-3,
                    checkpoint_every=5, nca=NCAConfig(update_widths=(16, 16)))
        return cls(**{**base, **kw})

    def to_dict(self) -> dict:
        d = asdict(self)
        d["nca"] = self.nca.to_dict()
        return d

    @classmethod
    def from_dict(cls, d: dict) -> "TrainConfig":
        """A saved config; runs saved before a field existed get the value they ran with."""
        legacy = dict(last_layer_init="normal", seed_placement="centre", dead_patience=0, max_restarts=0,
                      similarity_threshold=0.0, threshold_window=100)
        return cls(**{**legacy, **d, "nca": NCAConfig.from_dict(d["nca"])})


# --- loss ------------------------------------------------------------------------------------

def per_sample_loss(state: torch.Tensor, target: torch.Tensor, *, num_types: int = 5,
                    iou: str = "argmax", alive_weight: float = 0.0) -> dict:
    """Loss terms per batch member for a (B, Z, Y, X, C) state and a (Z, Y, X) long target.

    Returns a dict of (B,) tensors: ``ce_filled`` (mean CE over the target's non-empty cells),
    ``ce_empty`` (mean CE over its empty cells), ``iou`` (1 - IoU of the non-empty cells) and
    ``loss`` = 0.5 ce_filled + 0.5 ce_empty + iou (+ ``alive_weight`` times the mean squared
    error of the clipped alive channel against the target's occupancy, when asked for).
    """
    B = state.shape[0]
    logits = state[..., :num_types].reshape(B, -1, num_types)
    tgt = target.reshape(-1)
    ce = F.cross_entropy(logits.transpose(1, 2), tgt.expand(B, -1), reduction="none")  # (B, N)
    filled = (tgt != EMPTY).to(ce.dtype)
    empty = 1.0 - filled
    ce_filled = (ce * filled).sum(1) / filled.sum().clamp(min=1.0)
    ce_empty = (ce * empty).sum(1) / empty.sum().clamp(min=1.0)
    if iou == "soft":
        p = 1.0 - torch.softmax(logits, -1)[..., EMPTY]
        inter = (p * filled).sum(1)
        union = (p + filled - p * filled).sum(1)
    else:
        with torch.no_grad():
            pred = (logits.argmax(-1) != EMPTY).to(ce.dtype)
            inter = (pred * filled).sum(1)
            union = ((pred + filled) > 0).to(ce.dtype).sum(1)
    iou_term = 1.0 - inter / union.clamp(min=1e-8)
    loss = 0.5 * ce_filled + 0.5 * ce_empty + iou_term
    if alive_weight:
        alive = state[..., num_types].reshape(B, -1).clamp(0.0, 1.0)
        loss = loss + alive_weight * (alive - filled).square().mean(1)
    return {"ce_filled": ce_filled, "ce_empty": ce_empty, "iou": iou_term, "loss": loss}


# --- the training run ------------------------------------------------------------------------

def overflow_penalty(state: torch.Tensor, bound: float) -> torch.Tensor:
    """Mean over cells of the summed amount by which the channels exceed +-``bound``: zero for
    a bounded state, with a gradient that pulls runaway values back (the overflow loss of
    Niklasson et al.'s self-organising textures)."""
    return (state - state.clamp(-bound, bound)).abs().sum(-1).mean()


LOG_FIELDS = ("step", "loss", "ce_filled", "ce_empty", "iou", "similarity", "lr", "nca_steps", "wall_s",
              "attempt", "alive_states")


class TrainingFailed(RuntimeError):
    """A run that produced no model: its pool died in every attempt, or its model grows nothing.
    summary.json and the checkpoint are written; model.pt is not."""

    def __init__(self, message: str, summary: dict):
        super().__init__(message)
        self.summary = summary


def attempt_seed(seed: int, attempt: int) -> int:
    """The seed of a run's ``attempt``-th initialisation: the run's own for the first, then a
    stream drawn deterministically from it."""
    if attempt == 0:
        return int(seed)
    return int(np.random.SeedSequence([int(seed), int(attempt)]).generate_state(1)[0])


def dead_states(state: torch.Tensor, config: NCAConfig) -> torch.Tensor:
    """(B,) bools: states with no living cell (no alive value above the threshold anywhere),
    which every later update leaves dead and which carry no gradient."""
    return ~(state[..., config.alive] > config.alive_threshold).flatten(1).any(1)


class Trainer:
    """State of one training run: model, optimiser, schedule, pool and random streams."""

    def __init__(self, target, config: TrainConfig = TrainConfig(), *, seed: int = 0):
        self.target_np = morphology.validate(target, name="target")
        if max(self.target_np.shape) > 9:
            raise morphology.MorphologyError(f"target shape {self.target_np.shape} is larger than 9x9x9")
        if not self.target_np.any():
            raise morphology.MorphologyError("target morphology is empty")
        self.config = config
        self.seed = int(seed)
        self.shape = self.target_np.shape
        self.target = torch.from_numpy(self.target_np.astype(np.int64))
        self.seed_cell = seed_cell(self.target_np) if config.seed_placement == "nearest" else centre_cell(self.shape)
        self.step = 0
        self.wall_s = 0.0
        self.restarts: list[dict] = []   # one entry per fresh initialisation after a dead pool
        self._initialise(0)

    def _initialise(self, attempt: int) -> None:
        """Model, optimiser, schedule, random streams and pool of one attempt."""
        config, s = self.config, attempt_seed(self.seed, attempt)
        self.attempt = attempt
        self.model = NCA(config.nca, seed=s)
        if config.last_layer_init == "zero":
            with torch.no_grad():
                self.model.weights[-1].zero_()  # the first updates change nothing: the seed lives
        self.opt = torch.optim.Adam(self.model.parameters(), lr=config.lr)
        self.sched = torch.optim.lr_scheduler.ExponentialLR(self.opt, gamma=config.lr_decay)
        self.rng = np.random.default_rng(s)
        self.gen = torch.Generator().manual_seed(s + 1)
        self.pool = self._seeds(config.pool_size)
        self.recent: list[float] = []
        self.recent_sim: list[float] = []
        self.dead_steps = 0

    def _seeds(self, n: int | None = None) -> torch.Tensor:
        return seed_state(self.shape, self.config.nca, generator=self.gen, batch=n, cell=self.seed_cell)

    def restart(self) -> None:
        """Start again from a fresh initialisation (the pool died); the step count goes on."""
        self.restarts.append({"attempt": self.attempt + 1, "at_step": self.step,
                              "seed": attempt_seed(self.seed, self.attempt + 1)})
        self._initialise(self.attempt + 1)

    # -- checkpoints --

    def state_dict(self) -> dict:
        return {"config": self.config.to_dict(), "seed": self.seed, "target": self.target_np,
                "model": self.model.state_dict(), "opt": self.opt.state_dict(),
                "sched": self.sched.state_dict(), "pool": self.pool,
                "rng": self.rng.bit_generator.state, "gen": self.gen.get_state(),
                "step": self.step, "wall_s": self.wall_s, "recent": list(self.recent),
                "recent_sim": list(self.recent_sim), "attempt": self.attempt,
                "restarts": list(self.restarts), "dead_steps": self.dead_steps}

    def load_state_dict(self, d: dict) -> None:
        # The step budget and the stopping rule may change between runs; nothing else may.
        budget = ("steps", "loss_threshold", "similarity_threshold", "threshold_window", "checkpoint_every",
                  "max_restarts")
        saved = TrainConfig.from_dict(d["config"]).to_dict()  # fields added later take the value the run had
        same = {k: v for k, v in saved.items() if k not in budget} == \
            {k: v for k, v in self.config.to_dict().items() if k not in budget}
        if not same or d["seed"] != self.seed or not np.array_equal(d["target"], self.target_np):
            raise ValueError("checkpoint belongs to a different run (config, seed or target differ); "
                             "use a new --out folder")
        if d.get("attempt", 0) != self.attempt:
            self._initialise(d["attempt"])
        self.model.load_state_dict(d["model"])
        self.opt.load_state_dict(d["opt"])
        self.sched.load_state_dict(d["sched"])
        self.pool = d["pool"]
        self.rng.bit_generator.state = d["rng"]
        self.gen.set_state(d["gen"])
        self.step, self.wall_s, self.recent = d["step"], d["wall_s"], list(d["recent"])
        self.recent_sim = list(d.get("recent_sim", []))
        self.restarts = list(d.get("restarts", []))
        self.dead_steps = int(d.get("dead_steps", 0))

    def save_checkpoint(self, path: Path) -> None:
        provenance.atomic_torch_save(self.state_dict(), path)

    # -- one step of Algorithm 1 --

    def train_step(self) -> dict:
        cfg = self.config
        idx = self.rng.choice(cfg.pool_size, size=cfg.batch_size, replace=False)
        batch = self.pool[torch.from_numpy(idx)]
        with torch.no_grad():
            rank = per_sample_loss(batch, self.target, num_types=cfg.nca.num_types, iou=cfg.iou,
                                   alive_weight=cfg.alive_weight)["loss"]
        order = torch.argsort(rank, descending=True, stable=True)
        batch, idx = batch[order], idx[order.numpy()]
        batch[0] = self._seeds()
        for i in range(cfg.batch_size - cfg.num_damaged, cfg.batch_size):
            mask = damage.sphere_mask(self.shape, damage.random_centre(self.shape, self.rng), cfg.damage_radius)
            batch[i] = damage.apply(batch[i], mask)
        nca_steps = int(self.rng.integers(cfg.min_steps, cfg.max_steps + 1))
        out = self.model(batch, nca_steps, generator=self.gen)
        terms = per_sample_loss(out, self.target, num_types=cfg.nca.num_types, iou=cfg.iou,
                                alive_weight=cfg.alive_weight)
        loss = terms["loss"].mean()
        if cfg.overflow_weight > 0:
            loss = loss + cfg.overflow_weight * overflow_penalty(out, cfg.overflow_bound)
        self.opt.zero_grad(set_to_none=True)
        loss.backward()
        if cfg.grad_norm:
            with torch.no_grad():
                for p in self.model.parameters():
                    if p.grad is not None:
                        p.grad /= p.grad.norm() + 1e-8
        lr = self.opt.param_groups[0]["lr"]
        self.opt.step()
        self.sched.step()
        self.pool[torch.from_numpy(idx)] = out.detach()
        self.step += 1
        alive_states = int((~dead_states(self.pool, cfg.nca)).sum())
        self.dead_steps = self.dead_steps + 1 if alive_states == 0 else 0
        row = {"step": self.step, "loss": loss.item(), "lr": lr, "nca_steps": nca_steps,
               "attempt": self.attempt, "alive_states": alive_states}
        for k in ("ce_filled", "ce_empty", "iou"):
            row[k] = terms[k].mean().item()
        row["similarity"] = float(_similarities(out.detach(), self.target_np, cfg.nca.num_types).mean())
        self.recent = (self.recent + [row["loss"]])[-cfg.threshold_window:]
        self.recent_sim = (self.recent_sim + [row["similarity"]])[-cfg.threshold_window:]
        return row

    def converged(self) -> str | None:
        """The stopping rule met ("loss_threshold" or "similarity_threshold"), or None."""
        cfg = self.config
        if (cfg.loss_threshold > 0 and len(self.recent) >= cfg.threshold_window
                and float(np.mean(self.recent)) < cfg.loss_threshold):
            return "loss_threshold"
        if (cfg.similarity_threshold > 0 and len(self.recent_sim) >= cfg.threshold_window
                and float(np.mean(self.recent_sim)) >= cfg.similarity_threshold):
            return "similarity_threshold"
        return None


def _truncate_log(path: Path, step: int) -> None:
    """Keep the header and the rows up to ``step`` (rows after a checkpoint are redone on resume)."""
    if not path.exists():
        return
    from . import files

    fix = "restore it from git, or delete it and checkpoint.pt to restart the training from step 0"
    try:
        with open(path, newline="", encoding="utf-8") as f:
            reader = csv.DictReader(f)
            if "step" not in (reader.fieldnames or ()):
                raise ValueError("no header with a step column")
            rows = [r for r in reader if r["step"] and int(r["step"]) <= step]
    except (KeyError, TypeError, ValueError, csv.Error) as e:  # UnicodeDecodeError is a ValueError
        raise files.BadFile(path, f"not a training log ({files.one_line(e, 100)})", fix) from None
    # Rows after the checkpoint are redone (a kill may cut the last one short); those up to it must all be there.
    if [int(r["step"]) for r in rows] != list(range(1, step + 1)) or any(None in r.values() for r in rows):
        raise files.BadFile(path, f"truncated or damaged: it should log every step up to the checkpoint's "
                                  f"{step}, and holds {len(rows)} whole rows up to it", fix)
    buf = io.StringIO()
    w = csv.DictWriter(buf, LOG_FIELDS, extrasaction="ignore")
    w.writeheader()
    w.writerows(rows)
    provenance.atomic_write_text(path, buf.getvalue())


STOP_RULES = {
    "similarity_threshold": "the similarity rule",
    "loss_threshold": "the loss threshold",
    "steps": "the step budget",
    "interrupted": "an interruption (SIGTERM)",
    "pool_died": "a dead pool",
    "grows_nothing": "a model that grows nothing",
}


def train(target, out_dir, config: TrainConfig = TrainConfig(), *, seed: int = 0, target_name: str = "",
          progress: bool = False) -> dict:
    """Run (or resume) Algorithm 1 in ``out_dir``; returns the summary also written to summary.json.

    If every state of the pool stays dead for ``config.dead_patience`` steps, training starts
    again from a fresh initialisation (``attempt_seed``), up to ``config.max_restarts`` times.
    A run whose pool died in every attempt, or whose final model grows nothing from its seed,
    raises ``TrainingFailed`` after writing summary.json and the checkpoint, and writes no
    model.pt (a stale one from an earlier run in the folder is removed).
    """
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    torch.set_num_threads(config.threads)
    trainer = Trainer(target, config, seed=seed)
    ckpt, log_path = out / "checkpoint.pt", out / "loss.csv"
    if ckpt.exists():
        from . import files

        restart = "delete it to restart the training from step 0, or restore it from git"
        saved = files.load_torch(ckpt, what="a training checkpoint", fix=restart,
                                 keys=("config", "seed", "target", "model", "opt", "sched", "pool", "rng", "gen",
                                       "step", "wall_s", "recent"))
        trainer.load_state_dict(saved)
        _truncate_log(log_path, trainer.step)
    else:
        if log_path.exists():
            log_path.unlink()
        provenance.atomic_write_json(out / "config.json", provenance.record(
            config.to_dict(), trainer.seed, target_name=target_name, target_shape_zyx=list(trainer.shape),
            target_layers=morphology.to_layers(trainer.target_np), seed_cell=list(trainer.seed_cell)))
    new_log = not log_path.exists()
    bar = None
    if progress:
        from tqdm import tqdm
        bar = tqdm(total=config.steps, initial=trainer.step, unit="step")
    stop = "steps"
    # SIGTERM (e.g. `kill PID`) ends the run cleanly after the current step: checkpoint, model, summary.
    with provenance.sigterm_requests() as interrupted, open(log_path, "a", newline="") as f:
        writer = csv.DictWriter(f, LOG_FIELDS)
        if new_log:
            writer.writeheader()
        while trainer.step < config.steps:
            if interrupted:
                stop = "interrupted"
                break
            if trainer.converged():
                stop = trainer.converged()
                break
            if config.dead_patience and trainer.dead_steps >= config.dead_patience:
                if len(trainer.restarts) >= config.max_restarts:
                    stop = "pool_died"
                    break
                trainer.restart()
                f.flush()
                trainer.save_checkpoint(ckpt)
                if bar is not None:
                    bar.write(f"the pool died (every state dead for {config.dead_patience} steps) at step "
                              f"{trainer.step}: restart {len(trainer.restarts)} of {config.max_restarts}")
            t0 = time.perf_counter()
            row = trainer.train_step()
            trainer.wall_s += time.perf_counter() - t0
            row["wall_s"] = round(trainer.wall_s, 3)
            writer.writerow(row)
            if bar is not None:
                bar.update(1)
                bar.set_postfix(loss=f"{row['loss']:.4f}", sim=f"{row['similarity']:.4f}")
            if trainer.step % 10 == 0:
                f.flush()
            if trainer.step % config.checkpoint_every == 0:
                f.flush()
                trainer.save_checkpoint(ckpt)
        if trainer.step >= config.steps and trainer.converged():
            stop = trainer.converged()
    if bar is not None:
        bar.close()
    trainer.save_checkpoint(ckpt)
    grown = grown_voxels(trainer.model, trainer.shape, trainer.seed_cell)
    if stop != "pool_died" and grown == 0:
        stop = "grows_nothing"
    failed = stop in ("pool_died", "grows_nothing")
    model_path = out / "model.pt"
    if failed:
        model_path.unlink(missing_ok=True)
    else:
        save_model(trainer.model, model_path, target=trainer.target_np, seed=trainer.seed,
                   steps=trainer.step, target_name=target_name, seed_cell=trainer.seed_cell,
                   attempt=trainer.attempt)
    summary = {"target_name": target_name, "seed": trainer.seed, "steps": trainer.step, "stop": stop,
               "ok": not failed, "grown_voxels": grown, "seed_cell": list(trainer.seed_cell),
               "attempt": trainer.attempt, "restarts": list(trainer.restarts),
               "final_loss": trainer.recent[-1] if trainer.recent else None,
               "mean_loss_last_window": float(np.mean(trainer.recent)) if trainer.recent else None,
               "mean_similarity_last_window": float(np.mean(trainer.recent_sim)) if trainer.recent_sim else None,
               "train_wall_s": round(trainer.wall_s, 1),
               "it_per_s": round(trainer.step / trainer.wall_s, 3) if trainer.wall_s else None,
               "code_version": provenance.code_version(), "finished_utc": _utc()}
    provenance.atomic_write_json(out / "summary.json", summary)
    if failed:
        raise TrainingFailed(closing_line(summary, config), summary)
    return summary


def closing_line(summary: dict, config: TrainConfig) -> str:
    """One line saying how a run ended and which rule stopped it."""
    stop, steps = summary["stop"], summary["steps"]
    sim = summary.get("mean_similarity_last_window")
    sim_txt = f"{sim:.4f}" if sim is not None else "n/a"
    win = config.threshold_window
    restarts = len(summary.get("restarts") or [])
    after = f" after {restarts} restart{'s' if restarts != 1 else ''}" if restarts else ""
    if stop == "similarity_threshold":
        return (f"stopped by the similarity rule at step {steps}{after}: mean batch similarity {sim_txt} over "
                f"the last {win} steps >= {config.similarity_threshold}")
    if stop == "loss_threshold":
        return (f"stopped by the loss threshold at step {steps}{after}: mean loss "
                f"{summary['mean_loss_last_window']:.4f} over the last {win} steps < {config.loss_threshold}")
    if stop == "steps":
        rule = (f"; the similarity rule ({config.similarity_threshold} over {win} steps) was not met"
                if config.similarity_threshold > 0 else "")
        return f"stopped by the step budget ({config.steps} steps){after}: mean batch similarity {sim_txt}{rule}"
    if stop == "interrupted":
        return f"interrupted at step {steps}: rerun the same command to resume"
    if stop == "pool_died":
        return (f"training failed: every pool state was dead for {config.dead_patience} steps in each of "
                f"{restarts + 1} initialisations (at step {steps}); no model written")
    return (f"training failed: the model grows nothing from its seed after {steps} steps{after}; "
            f"no model written")


def grown_voxels(model: NCA, shape, cell, steps: int = 60, seed: int = 0) -> int:
    """Non-empty cells a model grows from its seed in ``steps`` steps: 0 for a dead model."""
    from .nca import grow, types

    return int((types(grow(model, shape, steps, seed=seed, cell=cell), model.config) != EMPTY).sum())


def _utc() -> str:
    return time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime())


# --- evaluation (paper section 4.2: growth, six cuts, stability) ------------------------------

def _similarities(state: torch.Tensor, target_np: np.ndarray, num_types: int) -> np.ndarray:
    """(B,) fraction of cells whose argmax type equals the target, for a (B, Z, Y, X, C) state."""
    with torch.no_grad():
        t = torch.from_numpy(target_np.astype(np.int64))
        return (state[..., :num_types].argmax(-1) == t).flatten(1).double().mean(1).numpy()


def run_trials(model: NCA, start: torch.Tensor, steps: int, target_np: np.ndarray, *, seed: int = 0,
               record_every: int = 0):
    """Run a (B, Z, Y, X, C) start state for ``steps`` steps without gradient.

    Returns (final state, similarity curve): the curve is a list of (step, (B,) similarities)
    every ``record_every`` steps (and at 0 and ``steps``), empty when ``record_every`` is 0.
    """
    gen = torch.Generator().manual_seed(int(seed))
    nt = model.config.num_types
    x = start
    curve = [(0, _similarities(x, target_np, nt))] if record_every else []
    with torch.no_grad():
        done = 0
        while done < steps:
            k = min(record_every or steps, steps - done)
            x = model(x, k, generator=gen)
            done += k
            if record_every:
                curve.append((done, _similarities(x, target_np, nt)))
    return x, curve


def evaluate(model: NCA, target, *, trials: int = 8, grow_steps: int = 60, regrow_steps: int = 200,
             stability_steps: int = 1000, damage_kinds=damage.CUTS, seed: int = 0,
             record_every: int = 1, cell=None) -> dict:
    """Growth, regrowth after each damage and stability, each over ``trials`` stochastic runs.

    Growth starts from the seed at ``cell`` (default the grid centre; a trained model's is its
    payload's ``seed_cell``; the seeds' hidden channels are drawn with ``seed``). Each damage
    is applied to the grown bodies after ``grow_steps`` and followed by ``regrow_steps`` steps.
    Returns plain data (lists) ready for JSON: per-step similarity curves, final similarities
    per trial, and the first growth step at which each trial matched the target exactly.
    """
    target_np = morphology.validate(target, name="target")
    shape = target_np.shape
    gen = torch.Generator().manual_seed(int(seed))
    start = seed_state(shape, model.config, generator=gen, batch=trials, cell=cell)
    grown, curve = run_trials(model, start, grow_steps, target_np, seed=seed + 1, record_every=record_every)
    sims = np.stack([c[1] for c in curve]) if curve else None
    first_exact = []
    for i in range(trials):
        hit = np.flatnonzero(sims[:, i] >= 1.0) if sims is not None else []
        first_exact.append(int(curve[hit[0]][0]) if len(hit) else None)
    result = {
        "shape_zyx": list(shape), "trials": trials, "seed": seed,
        "grow_steps": grow_steps, "regrow_steps": regrow_steps, "stability_steps": stability_steps,
        "growth": {"steps": [c[0] for c in curve], "similarity": [c[1].tolist() for c in curve],
                   "final": _similarities(grown, target_np, model.config.num_types).tolist(),
                   "voxels": [int(v) for v in (grown[..., :model.config.num_types].argmax(-1) != EMPTY)
                              .flatten(1).sum(1)],
                   "first_exact_step": first_exact},
        "seed_cell": list(centre_cell(shape) if cell is None else (int(v) for v in cell)),
        "grown_example": nca_types_list(grown[0], model.config),
        "damage": {},
    }
    for j, kind in enumerate(damage_kinds):
        rng = np.random.default_rng(seed + 100 + j)
        mask = damage.mask_for(kind, shape, rng=rng)
        damaged = damage.apply(grown, mask)
        out, dcurve = run_trials(model, damaged, regrow_steps, target_np, seed=seed + 200 + j,
                                 record_every=record_every)
        result["damage"][kind] = {
            "after_damage": _similarities(damaged, target_np, model.config.num_types).tolist(),
            "final": _similarities(out, target_np, model.config.num_types).tolist(),
            "steps": [c[0] for c in dcurve], "similarity": [c[1].tolist() for c in dcurve],
            "damaged_example": nca_types_list(damaged[0], model.config),
            "regrown_example": nca_types_list(out[0], model.config),
        }
    if stability_steps:
        long_run, _ = run_trials(model, grown, stability_steps - grow_steps, target_np, seed=seed + 2)
        result["stability"] = {"steps": stability_steps,
                               "final": _similarities(long_run, target_np, model.config.num_types).tolist()}
    return result


def nca_types_list(state: torch.Tensor, config: NCAConfig) -> list:
    """Argmax type ids of one (Z, Y, X, C) state as nested lists (for JSON)."""
    from .nca import types

    return types(state, config).tolist()


def regrow_once(model: NCA, target, kind: str, *, grow_steps: int = 60, regrow_steps: int = 200,
                seed: int = 0, radius: float = 3.0, cell=None) -> dict:
    """Grow from the seed, apply one damage, regrow: the bodies and their similarities to the target."""
    from .metrics import similarity
    from .nca import grow, types

    target_np = morphology.validate(target, name="target")
    shape = target_np.shape
    grown = grow(model, shape, grow_steps, seed=seed, cell=cell)
    mask = damage.mask_for(kind, shape, rng=np.random.default_rng(seed), radius=radius)
    damaged = damage.apply(grown, mask)
    regrown = grow(model, shape, regrow_steps, seed=seed + 1, start=damaged)
    g, d, r = (types(s, model.config) for s in (grown, damaged, regrown))
    return {"grown": g, "damaged": d, "regrown": r, "similarity_grown": similarity(g, target_np),
            "similarity_damaged": similarity(d, target_np), "similarity": similarity(r, target_np)}


# --- the bodies of the cached results, and a toy run for SCALE=tiny notebooks ----------------

# Target bodies of data/regen/ (named by their Voxelyze reference ids; each trained on its largest
# face-connected piece, all contain the grid centre where the seed cell starts).
REGEN_TARGETS = {
    "legged-038": "reference/voxelyze/voxelyze_3d_legged_calibration.json#3d-legged-11-038",
    "legged-025": "reference/voxelyze/voxelyze_3d_legged_calibration.json#3d-legged-11-025",
    "walker-047": "reference/voxelyze/voxelyze_3d_calibration.json#3d-1-047",
}


def tiny_body() -> np.ndarray:
    """A 5x5x5 four-material body around the centre cell, for toy runs."""
    m = np.zeros((5, 5, 5), np.uint8)
    m[0:3, 2, 2] = [3, 3, 1]
    m[2, 1:4, 1:4] = 2
    m[2, 2, 2] = 1
    m[0, 2, 1] = 4
    return m


def tiny_run(folder, *, steps: int = 20) -> Path:
    """Train and evaluate a toy NCA in ``folder`` (the layout of a cached run: loss.csv,
    model.pt, eval.json); reuses the folder's results if they are already there."""
    from .nca import load_model

    folder = Path(folder)
    if not (folder / "eval.json").exists():
        train(tiny_body(), folder, TrainConfig.tiny(steps=steps), seed=0, target_name="tiny")
        model, payload = load_model(folder / "model.pt")
        res = evaluate(model, payload["target"], trials=2, grow_steps=8, regrow_steps=8, stability_steps=16,
                       cell=payload["seed_cell"])
        res["provenance"] = provenance.record({"trials": 2, "grow_steps": 8, "regrow_steps": 8}, 0)
        provenance.atomic_write_json(folder / "eval.json", res)
    return folder
