"""The `softregen` command line: one subcommand per experiment step of the paper.

Each subcommand is a pair: ``_add_<name>(subparsers)`` declares its arguments and
``_cmd_<name>(args)`` runs it, importing the heavy modules it needs only when called, so that
``softregen --help`` stays fast. Errors the user can fix (bad files, bad shapes, option values
out of range) are printed as one line and exit with status 2, never as a traceback: option
values are checked by argparse types before any work (``COUNT``, ``STEPS``, ``SECONDS``,
``FRACTION``, ``SEED``), files are read through ``softregen.files``, and ``main`` removes the
outputs a failed command created (``OUTPUTS``). ``tools/bad_inputs.py`` counts the outcomes.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from . import __version__


class UserError(Exception):
    """An error caused by the command's input, reported without a traceback."""


class _Parser(argparse.ArgumentParser):
    """Argument errors on one line, as every other error of the CLI (the usage is in --help)."""

    def error(self, message):
        self.exit(2, f"{self.prog}: error: {message} (see {self.prog} --help)\n")


# --- option values, checked before any work starts (argparse types) --------------------------

def _whole(lo: int | None = None, hi: int | None = None):
    """A whole number in [lo, hi] (either end open when None)."""
    def check(text):
        try:
            v = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{text!r} is not a whole number") from None
        if (lo is not None and v < lo) or (hi is not None and v > hi):
            raise argparse.ArgumentTypeError(f"must be {_range(lo, hi)}, got {v}")
        return v
    return check


def _real(lo: float | None = None, hi: float | None = None, *, above: bool = False, unit: str = ""):
    """A finite number in [lo, hi] ((lo, hi] when ``above``)."""
    def check(text):
        try:
            v = float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{text!r} is not a number") from None
        low = lo is not None and (v <= lo if above else v < lo)
        if v != v or v in (float("inf"), float("-inf")) or low or (hi is not None and v > hi):
            raise argparse.ArgumentTypeError(f"must be {_range(lo, hi, above)}{unit}, got {text}")
        return v
    return check


def _range(lo, hi, above: bool = False) -> str:
    if lo is not None and hi is not None:
        return f"in {'(' if above else '['}{lo}, {hi}]"
    if lo is not None:
        return f"{'>' if above else '>='} {lo}"
    return f"<= {hi}" if hi is not None else "a finite number"


def _check_run_folder(out) -> None:
    """Refuse an --out run folder that is a file (before any work)."""
    if Path(out).exists() and not Path(out).is_dir():
        raise UserError(f"--out {out} is a file; name a run folder (new, or one to resume)")


COUNT = _whole(1)  # generations, population, trials, threads, ...: at least one
STEPS = _whole(0)  # steps, patience, restarts: zero or more
SECONDS = _real(0, above=True, unit=" s")  # a simulated time
FRACTION = _real(0, 1)
SEED = _whole(0)


# --- info ---------------------------------------------------------------------------------

def _add_info(sub):
    p = sub.add_parser("info", help="describe a robot file: shape, voxel counts, pieces")
    p.add_argument("robots", nargs="+", metavar="ROBOT", help=".vxa or .npy morphology")
    p.add_argument("--json", action="store_true", help="one JSON object per robot")
    p.set_defaults(func=_cmd_info)


def _cmd_info(args):
    from . import morphology

    for path in args.robots:
        m = morphology.load(path)
        _, pieces = morphology.components(m)
        row = {"file": path, "shape_zyx": list(m.shape), "voxels": morphology.num_voxels(m),
               "pieces": pieces, "counts": morphology.counts(m)}
        print(json.dumps(row) if args.json else
              f"{path}: shape {m.shape}, {row['voxels']} voxels in {pieces} piece(s), {row['counts']}")
    return 0


# --- convert ------------------------------------------------------------------------------

def _add_convert(sub):
    p = sub.add_parser("convert", help="convert a robot between .vxa and .npy")
    p.add_argument("source", metavar="ROBOT")
    p.add_argument("dest", metavar="OUT", help="output file; its suffix (.vxa or .npy) picks the format")
    p.set_defaults(func=_cmd_convert)


def _cmd_convert(args):
    from . import morphology

    morphology.save(morphology.load(args.source), args.dest)
    print(args.dest)
    return 0


# --- evolve -------------------------------------------------------------------------------

def _add_evolve(sub):
    p = sub.add_parser("evolve", help="evolve growth NCAs for locomotion (paper section 3)",
                       description="Evolve growth NCAs whose robots travel far (paper section 3). "
                                   "Resumable: run the same command again to continue a killed run.")
    p.add_argument("--dim", type=int, choices=(2, 3), required=True, help="2D sheets or 3D bodies")
    p.add_argument("--network", choices=("ff", "lstm"), default="ff", help="update network (default ff)")
    p.add_argument("--seed", type=SEED, required=True, help="seed of the run (>= 0)")
    p.add_argument("--generations", type=COUNT, default=None, help="default: the paper's (2D 500, 3D 300)")
    p.add_argument("--population", type=COUNT, default=None,
                   help="default: the paper's (2D 300, 3D 100); truncation (20%%) and elitism follow")
    p.add_argument("--out", required=True, metavar="DIR", help="run folder (created; reused to resume)")
    p.add_argument("--backend", choices=("local", "ray"), default="local",
                   help="where fitness is evaluated (default local)")
    p.add_argument("--address", default=None, help="ray: address of an existing cluster (default: start a local one)")
    p.add_argument("--workers", type=COUNT, default=None, help="ray: chunks per generation (default: cluster CPUs)")
    p.add_argument("--fitness", choices=("simulator", "stand-in"), default="simulator",
                   help="simulator (the paper's) or a cheap stand-in for smoke tests")
    p.add_argument("--sim-time", type=SECONDS, default=None, help="override the simulated time, s (toy runs)")
    p.add_argument("--settle-time", type=_real(0, unit=" s"), default=None, help="override the settle time, s (toy runs)")
    p.add_argument("--empty-fitness", type=_real(), default=0.0,
                   help="fitness of a body with no voxels (paper: 0; the authors' 3D code: -20)")
    p.add_argument("--full-settle", action="store_true",
                   help="simulate the whole settle time even once a body rests (as Voxelyze did)")
    p.add_argument("--fitness-ensemble", type=COUNT, default=1, metavar="K",
                   help="simulate each body K times, at time-step fractions 0.9, 0.895, 0.89, ..., and "
                        "score it by --fitness-reduce of the runs, so that chaotic hoppers cannot win on "
                        "one lucky run (default 1: the paper's single run)")
    p.add_argument("--fitness-reduce", choices=("median", "min", "mean"), default="median",
                   help="how an ensemble's runs make the fitness (default median)")
    p.add_argument("--fitness-rescore", type=FRACTION, default=0.0, metavar="FRAC",
                   help="simulate every body once, and only the top FRAC of each generation (e.g. 0.2) by "
                        "the whole --fitness-ensemble (default 3 runs with this option); bodies that then "
                        "rise into the top are rescored too (softregen.evolve.RESCORE_RULE)")
    p.add_argument("--sim-precision", choices=("f64", "f32"), default="f64",
                   help="the simulator's engine: f64, the reference (default), or f32, faster with "
                        "the same physics (bench/sim_fidelity.py gives its agreement)")
    p.add_argument("--world", choices=("floor", "side"), default="floor",
                   help="floor: the paper's, 2D sheets lying on Voxelyze's floor (softregen.sim, the default); "
                        "side: 2D bodies standing in a vertical plane (softregen.sim2d, --dim 2 only)")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=_cmd_evolve)


def _cmd_evolve(args):
    from . import backends, evolve

    if args.address and args.backend != "ray":
        raise UserError("--address needs --backend ray")
    try:
        config = evolve.EvolutionConfig.paper(
            args.dim, args.network, population=args.population, generations=args.generations,
            fitness=args.fitness, sim_time=args.sim_time, settle_time=args.settle_time,
            settle_early=not args.full_settle, empty_fitness=args.empty_fitness,
            fitness_ensemble=3 if args.fitness_rescore and args.fitness_ensemble == 1 else args.fitness_ensemble,
            fitness_reduce=args.fitness_reduce, fitness_rescore=args.fitness_rescore,
            sim_precision=args.sim_precision, world=args.world)
    except ValueError as e:
        raise UserError(str(e)) from None
    _check_run_folder(args.out)
    try:
        fitness = config.make_fitness()
        sim = fitness.sim_config(0) if config.fitness == "simulator" else None
    except ValueError as e:
        raise UserError(str(e)) from None
    if sim is not None and sim.settle_time >= sim.sim_time:
        raise UserError(f"the settle time ({sim.settle_time} s) must be shorter than the simulated time "
                        f"({sim.sim_time} s): nothing would be actuated")
    try:
        backend = backends.make_backend(args.backend, fitness, address=args.address,
                                        workers=args.workers)
    except backends.RayUnavailable as e:
        raise UserError(str(e)) from None
    info = {"name": args.backend, "address": args.address, "workers": getattr(backend, "workers", 1)}
    try:
        out = evolve.run(config, args.seed, args.out, backend=backend, progress=not args.quiet,
                         backend_info=info)
    except evolve.RunFolderError as e:
        raise UserError(str(e)) from None
    finally:
        backend.close()
    result = evolve.load_run(out)
    t = result.generations
    if len(t):
        print(f"{out}: {len(t)} generations, best fitness {t['best_so_far'].iloc[-1]:.4f}")
    if len(t) < config.generations:  # stopped by a SIGTERM: make must not take the run as done
        print(f"softregen evolve: interrupted after generation {len(t)} of {config.generations}: "
              f"rerun the same command to resume", file=sys.stderr)
        return 1
    return 0


# --- grow ---------------------------------------------------------------------------------

def _add_grow(sub):
    p = sub.add_parser("grow", help="grow a robot from an evolved genome",
                       description="Grow the body an evolved growth NCA develops (10 steps from one cell).")
    p.add_argument("genome", metavar="GENOME",
                   help="a run folder (its best genome), a best_genome.npz, or a raw .npy weight vector")
    p.add_argument("--out", required=True, metavar="ROBOT", help="output body, .vxa or .npy")
    p.add_argument("--generation", type=int, default=None,
                   help="with a run folder: the best genome of this generation (default: best ever)")
    p.add_argument("--dim", type=int, choices=(2, 3), default=None, help="for a raw .npy genome")
    p.add_argument("--network", choices=("ff", "lstm"), default=None, help="for a raw .npy genome")
    p.add_argument("--strip", default=None, metavar="PNG", help="also draw the development strip")
    p.add_argument("--trajectory", default=None, metavar="NPZ",
                   help="also simulate the robot at the paper's settings and save its voxel trajectory")
    p.add_argument("--record-every", type=COUNT, default=250, help="with --trajectory: steps between frames")
    p.set_defaults(func=_cmd_grow)


def _load_grow_genome(args):
    from pathlib import Path

    import numpy as np

    from . import evolve, growth
    from .files import load_npy

    src = Path(args.genome)
    if not src.exists():
        raise UserError(f"{src}: no such genome file or run folder")
    if src.is_dir():
        if not (src / "config.json").exists():
            raise UserError(f"{src}: not an evolution run folder (no config.json)")
        run = evolve.load_run(src)
        gcfg = run.config.growth_config()
        if not run.best:
            raise UserError(f"{src}: the run has no finished generation yet")
        if args.generation is None:
            return run.best_genome, gcfg
        try:
            return run.best_of(args.generation)[0], gcfg
        except IndexError as e:
            raise UserError(str(e)) from None
    if args.generation is not None:
        raise UserError("--generation needs a run folder as GENOME")
    if src.suffix == ".npz":
        try:
            genome, gcfg, _ = evolve.load_genome(src)
        except ValueError as e:
            raise UserError(str(e)) from None
        return genome, gcfg
    if src.suffix == ".npy":
        if args.dim is None or args.network is None:
            raise UserError("a raw .npy genome needs --dim and --network")
        gcfg = growth.GrowthConfig.paper(args.dim, args.network)
        genome = load_npy(src, what="a .npy genome (a weight vector)")
        if not np.issubdtype(genome.dtype, np.floating):
            raise UserError(f"{src}: a genome holds float weights, the file holds {genome.dtype}")
        if genome.shape != (gcfg.num_params,):
            raise UserError(f"{src}: a {args.dim}D {args.network} genome has {gcfg.num_params} weights, "
                            f"the file holds shape {genome.shape}")
        return genome, gcfg
    raise UserError(f"{src}: unknown genome file type {src.suffix!r}; use a run folder, .npz or .npy")


def _cmd_grow(args):
    from pathlib import Path

    from . import growth, morphology

    genome, gcfg = _load_grow_genome(args)
    try:
        dev = growth.grow_one(genome, gcfg, history=True)
    except ValueError as e:
        raise UserError(str(e)) from None
    body = dev.morphology[0]
    out = Path(args.out)
    if out.suffix.lower() in (".vxa", ".vxc"):
        settings = {"sim_time": 1.25, "settle_time": 1.0} if gcfg.dim == 2 else {}
        morphology.write_vxa(body, out, **settings)
    else:
        morphology.save(body, out)
    if args.strip:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        from . import render

        fig = plt.figure(figsize=(1.6 * (gcfg.steps + 1), 2.0))
        render.development_strip(fig, list(dev.types[0]))
        fig.savefig(args.strip, dpi=120, bbox_inches="tight")
        plt.close(fig)
    if args.trajectory:
        from . import evolve

        info = evolve.save_trajectory(args.trajectory, body, gcfg.dim, record_every=args.record_every)
        print(f"{args.trajectory}: {info['frames']} frames, distance {info['distance']:.3f} voxel lengths")
    print(f"{out}: {morphology.num_voxels(body)} voxels, {morphology.counts(body)}")
    return 0


# --- train-regen / regrow (differentiable regeneration, paper section 4.2) -------------------

def _add_train_regen(sub):
    p = sub.add_parser("train-regen", help="train a regeneration NCA on a target body (Algorithm 1)")
    p.add_argument("target", metavar="TARGET", help=".vxa/.npy morphology (up to 9x9x9) or FILE.json#ROBOT_ID")
    p.add_argument("--out", required=True, metavar="DIR", help="run folder (resumes if it holds a checkpoint)")
    p.add_argument("--steps", type=STEPS, default=20000,
                   help="step budget, restarts included (default 20000, the paper's)")
    p.add_argument("--seed", type=SEED, default=0)
    p.add_argument("--loss-threshold", type=_real(0), default=0.0,
                   help="stop once the mean loss of the last --window steps is below this (default: never)")
    p.add_argument("--stop-similarity", type=FRACTION, default=0.999, metavar="S",
                   help="stop once the mean similarity of the training batches (argmax type == target) over "
                        "the last --window steps reaches S (default 0.999; 0: run the whole --steps, as the paper)")
    p.add_argument("--window", type=COUNT, default=200,
                   help="steps averaged for --loss-threshold / --stop-similarity (default 200)")
    p.add_argument("--lr", type=_real(0, above=True), default=None,
                   help="Adam learning rate (default 2e-3; the authors' release used 2e-4)")
    p.add_argument("--alive-weight", type=_real(0), default=None,
                   help="weight of the alive-channel MSE loss term (default 1; 0 is the paper's loss, "
                        "whose pool collapses to dead states)")
    p.add_argument("--overflow-weight", type=_real(0), default=None,
                   help="weight of the penalty on state values beyond +-5 (keeps long runs from blowing up)")
    p.add_argument("--grad-norm", action=argparse.BooleanOptionalAction, default=None,
                   help="normalise each parameter's gradient to unit norm before Adam (default on)")
    p.add_argument("--last-layer-init", choices=("zero", "normal"), default=None,
                   help="the update's last layer starts at zero (default: the first steps keep the seed "
                        "alive) or N(0, 0.1) like the others (the authors'; pools can die at once)")
    p.add_argument("--seed-placement", choices=("nearest", "centre"), default=None,
                   help="seed cell: the grid centre if the target fills it, else the nearest filled cell "
                        "(nearest, default), or always the centre (the paper)")
    p.add_argument("--max-restarts", type=STEPS, default=None,
                   help="fresh initialisations after a dead pool before the run fails (default 3)")
    p.add_argument("--dead-patience", type=STEPS, default=None,
                   help="steps with every pool state dead before a restart (default 20; 0: never restart)")
    p.add_argument("--iou", choices=("argmax", "soft"), default="argmax", help="IoU loss term")
    p.add_argument("--arch", choices=("released", "paper-text"), default="released",
                   help="released: depthwise perception, 32-32; paper-text: full perception, 64-64")
    p.add_argument("--largest-component", action="store_true", help="train on the target's largest piece")
    p.add_argument("--threads", type=COUNT, default=1, help="torch threads")
    p.add_argument("--checkpoint-every", type=COUNT, default=250, help="training steps between checkpoints")
    p.add_argument("--tiny", action="store_true", help="toy settings (tests, SCALE=tiny notebooks)")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.add_argument("--progress", action="store_true", help=argparse.SUPPRESS)  # the bar is on by default now
    p.set_defaults(func=_cmd_train_regen)


def _cmd_train_regen(args):
    from . import morphology, train
    from .nca import NCAConfig

    _check_run_folder(args.out)
    m = morphology.load(args.target)
    if args.largest_component:
        m = morphology.largest_component(m)
    nca_cfg = NCAConfig.paper_text() if args.arch == "paper-text" else NCAConfig.released()
    kw = dict(steps=args.steps, loss_threshold=args.loss_threshold, threshold_window=args.window,
              similarity_threshold=args.stop_similarity, iou=args.iou, threads=args.threads,
              checkpoint_every=args.checkpoint_every)
    for key, value in (("lr", args.lr), ("alive_weight", args.alive_weight), ("grad_norm", args.grad_norm),
                       ("overflow_weight", args.overflow_weight), ("last_layer_init", args.last_layer_init),
                       ("seed_placement", args.seed_placement), ("max_restarts", args.max_restarts),
                       ("dead_patience", args.dead_patience)):
        if value is not None:
            kw[key] = value
    try:
        if args.tiny:
            cfg = train.TrainConfig.tiny(**kw)
        else:
            cfg = train.TrainConfig.paper(nca=nca_cfg, **kw)
        summary = train.train(m, args.out, cfg, seed=args.seed, target_name=str(args.target),
                              progress=not args.quiet)
    except train.TrainingFailed as e:
        print(json.dumps(e.summary))
        print(f"softregen train-regen: {e}", file=sys.stderr)
        return 1
    except ValueError as e:
        raise UserError(str(e)) from None
    print(json.dumps(summary))
    print(f"softregen train-regen: {train.closing_line(summary, cfg)}", file=sys.stderr)
    return 1 if summary["stop"] == "interrupted" else 0


def _trained_model(path):
    """(model, payload) of a model.pt written by train-regen, which must hold its target; a bad
    file or one without a target is a UserError."""
    from .nca import load_model

    try:
        model, payload = load_model(path)
    except ValueError as e:
        raise UserError(str(e)) from None
    if "target" not in payload:
        raise UserError(f"{path} holds no target morphology (not written by train-regen?)")
    return model, payload


def _add_regrow(sub):
    p = sub.add_parser("regrow", help="grow a trained NCA, damage the body and regrow it; print similarity")
    p.add_argument("model", metavar="MODEL", help="model.pt written by train-regen")
    p.add_argument("--damage", required=True, metavar="KIND",
                   help="one damage (a cut: left, right, top, bottom, front, back; sphere; or sphere:R, "
                        "sphere:R@z,y,x, random:F, chunk:F, ball:F, cut:SIDE:W, repeat:K:KIND), or all: "
                        "the six cuts over --trials runs (with --out: full evaluation)")
    p.add_argument("--trials", type=COUNT, default=None,
                   help="seeded trials, batched (default 1; 8 for --damage all)")
    p.add_argument("--stability-steps", type=STEPS, default=1000,
                   help="for --damage all: steps from the seed for the stability check (default 1000)")
    p.add_argument("--out", metavar="FILE", help="for --damage all: write the evaluation (curves, bodies) as JSON")
    p.add_argument("--threads", type=COUNT, default=1, help="torch threads (default 1)")
    p.add_argument("--steps", type=STEPS, default=200, help="regrowth steps after the damage (default 200)")
    p.add_argument("--grow-steps", type=STEPS, default=60, help="growth steps from the seed (default 60)")
    p.add_argument("--seed", type=SEED, default=0)
    p.add_argument("--locomotion", action="store_true",
                   help="also simulate original, damaged and regrown bodies (softregen.sim)")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.add_argument("--quiet", action="store_true", help="no progress bar (--damage all)")
    p.set_defaults(func=_cmd_regrow)


def _cmd_regrow(args):
    import torch

    from . import metrics, train

    torch.set_num_threads(max(1, args.threads))

    model, payload = _trained_model(args.model)
    if args.steps < 0 or args.grow_steps < 0:
        raise UserError("--steps and --grow-steps must be >= 0")
    if args.damage == "all":
        if args.trials is None:
            args.trials = 8
        return _regrow_all(args, model, payload)
    return _regrow_kind(args, model, payload)


def _regrow_kind(args, model, payload):
    """One named damage (softregen.damage.parse) over --trials seeded trials in one batch."""
    import numpy as np

    from . import damage, damage_sweep, metrics

    try:
        dmg = damage.parse(args.damage)
    except damage.DamageError as e:
        raise UserError(str(e)) from None
    trials = 1 if args.trials is None else args.trials
    if trials < 1:
        raise UserError("--trials must be >= 1")
    method = damage_sweep.Differentiable(model, payload, grow_steps=args.grow_steps, regrow_steps=args.steps)
    try:
        res = damage_sweep.regrow_trials(method, dmg, trials, seed=args.seed)
    except damage.DamageError as e:
        raise UserError(str(e)) from None
    target = method.target
    grows_nothing = not res["grown"].any()
    gone = res["removed_all"][0]
    sim = res["similarity"][-1]
    row = {"model": args.model, "damage": str(dmg), "rounds": dmg.rounds, "trials": trials,
           "grow_steps": args.grow_steps, "regrow_steps": args.steps, "seed": args.seed,
           "similarity_grown": float(damage_sweep.similarities(res["grown"], target).mean()),
           "similarity_damaged": float(res["similarity_damaged"][0].mean()),
           "similarity": float(sim.mean()), "share_regrown": float((sim >= damage_sweep.REGROWN).mean()),
           "removed": float(res["removed"][0].mean()), "trials_removing_everything": int(gone.sum()),
           "similarity_per_trial": sim.tolist(), "grows_nothing": grows_nothing}
    if dmg.rounds > 1:
        row["similarity_per_round"] = res["similarity"].mean(1).tolist()
    if grows_nothing:
        _warn_grows_nothing(args, trials)
    elif gone.any():
        which = "" if trials == 1 else f" in {int(gone.sum())} of {trials} trials"
        print(f"softregen regrow: warning: damage {dmg} removes every voxel of the body{which}: nothing is left "
              f"to regrow from (trials_removing_everything {int(gone.sum())})", file=sys.stderr)
    if args.locomotion:
        if not metrics.sim_available():
            raise UserError("--locomotion needs the simulator (softregen.sim), which is not available")
        d = metrics.distances([target, *res["damaged"], *res["regrown"]])
        dd, dr = float(np.mean(d[1:1 + trials])), float(np.mean(d[1 + trials:]))
        ratio = (lambda v: v / d[0] if d[0] > 0 else None)
        row["locomotion"] = {"original": d[0], "damaged": dd, "regrown": dr,
                             "damaged_ratio": ratio(dd), "regrown_ratio": ratio(dr)}
    if args.json:
        print(json.dumps(row))
    else:
        of = "" if trials == 1 else f" (mean of {trials} trials; {100 * row['share_regrown']:.0f} % regrown to >= 99 %)"
        print(f"{dmg}: removed {100 * row['removed']:.1f} % of the body; similarity grown "
              f"{row['similarity_grown']:.4f}, damaged {row['similarity_damaged']:.4f}, regrown after "
              f"{args.steps} steps{'' if dmg.rounds == 1 else f' x {dmg.rounds} rounds'} {row['similarity']:.4f}{of}")
        if args.locomotion:
            loc = row["locomotion"]
            r = (lambda v: "n/a" if v is None else f"{v:.2f}")
            print(f"distance original {loc['original']:.3f}, damaged {loc['damaged']:.3f} "
                  f"({r(loc['damaged_ratio'])}), regrown {loc['regrown']:.3f} ({r(loc['regrown_ratio'])})")
    return 0


def _warn_grows_nothing(args, trials):
    print(f"softregen regrow: warning: {args.model} grows nothing from its seed in {args.grow_steps} steps"
          f"{'' if trials == 1 else f' (all {trials} trials)'}: a dead model; its similarities are the "
          f"empty grid's", file=sys.stderr)


def _regrow_all(args, model, payload):
    import numpy as np

    from . import metrics, provenance, train

    if args.trials < 1:
        raise UserError("--trials must be >= 1")
    bar = _stages(["evaluate"] + ["locomotion"] * args.locomotion, args.quiet)
    bar.set_description(f"growth, six cuts, stability ({args.trials} trials)")
    res = train.evaluate(model, payload["target"], trials=args.trials, grow_steps=args.grow_steps,
                         regrow_steps=args.steps, stability_steps=args.stability_steps, seed=args.seed,
                         cell=payload["seed_cell"])
    bar.update()
    grows_nothing = not any(res["growth"]["voxels"])
    res["grows_nothing"] = grows_nothing
    if grows_nothing:
        _warn_grows_nothing(args, args.trials)
    summary = {"growth_final": float(np.mean(res["growth"]["final"])), "grows_nothing": grows_nothing}
    for kind, v in res["damage"].items():
        summary[kind] = float(np.mean(v["final"]))
    if "stability" in res:
        summary["stability"] = float(np.mean(res["stability"]["final"]))
    if args.locomotion:
        if not metrics.sim_available():
            raise UserError("--locomotion needs the simulator (softregen.sim), which is not available")
        bar.set_description("locomotion")
        target = payload["target"]
        kinds = list(res["damage"])
        bodies = [target] + [np.array(res["damage"][k][e], np.uint8) for k in kinds
                             for e in ("damaged_example", "regrown_example")]
        try:
            d = metrics.distances(bodies)
        except Exception as e:  # the simulator is another component: keep the similarity results
            msg = f"{type(e).__name__}: {str(e).strip().splitlines()[-1] if str(e).strip() else ''}"
            print(f"softregen regrow: warning: locomotion skipped, the simulator failed ({msg})", file=sys.stderr)
            res["locomotion_error"] = msg
            d = None
    bar.update(args.locomotion)
    bar.close()
    if args.locomotion and d is not None:
        res["locomotion"] = {"original": d[0]}
        for i, k in enumerate(kinds):
            dd, dr = d[1 + 2 * i], d[2 + 2 * i]
            res["locomotion"][k] = {"damaged": dd, "regrown": dr,
                                    "damaged_ratio": dd / d[0] if d[0] > 0 else None,
                                    "regrown_ratio": dr / d[0] if d[0] > 0 else None}
        summary["locomotion"] = res["locomotion"]
    if args.out:
        res["provenance"] = provenance.record(
            {"grow_steps": args.grow_steps, "regrow_steps": args.steps, "trials": args.trials,
             "stability_steps": args.stability_steps}, args.seed, model=args.model,
            model_steps=payload.get("steps"), target_name=payload.get("target_name"))
        res["summary"] = summary
        provenance.atomic_write_json(args.out, res)
    print(json.dumps(summary) if args.json else
          "; ".join(f"{k} {v:.4f}" for k, v in summary.items() if isinstance(v, float)))
    return 0


# --- sweep-damage (issue 28: regrowth against the share of the body removed) ------------------

def _add_walk_regrow(sub):
    p = sub.add_parser("walk-regrow", help="walk the grown target, damage it in mid-stride and regrow it while "
                                           "it walks; print its speed per actuation cycle")
    p.add_argument("model", metavar="MODEL", help="model.pt written by train-regen (or its folder)")
    p.add_argument("--damage", required=True, action="append", metavar="KIND",
                   help="the damage (left, right, top, bottom, front, back, sphere:R, random:F, chunk:F, ball:F, "
                        "cut:SIDE:W, ...); repeat the option to walk several robots side by side, one per damage")
    p.add_argument("--at", type=_real(0.1, above=True, unit=" s"), default=0.3, metavar="T",
                   help="when the damage strikes, s (rounded to whole actuation cycles; default 0.3)")
    p.add_argument("--regrow-time", type=SECONDS, default=1.25, metavar="S",
                   help="seconds of walking after the damage (default 1.25: 200 NCA steps)")
    p.add_argument("--nca-per-cycle", type=_whole(1, 64), default=4, metavar="N",
                   help="NCA steps per actuation cycle (default 4: one per quarter cycle)")
    p.add_argument("--grow-steps", type=STEPS, default=60, help="growth steps from the seed (default 60)")
    p.add_argument("--seed", type=SEED, default=0)
    p.add_argument("--tiny", action="store_true", help="toy sizes (WalkRegrowConfig.tiny), for tests")
    p.add_argument("--json", action="store_true", help="print one JSON object (the whole record)")
    p.add_argument("--gif", metavar="FILE", help="an animated GIF of the first robot walking, cut and regrowing")
    p.add_argument("--out", metavar="FILE", help="the same as an interactive view (.html)")
    p.add_argument("--threads", type=COUNT, default=1, help="torch threads (default 1)")
    p.set_defaults(func=_cmd_walk_regrow)


def _cmd_walk_regrow(args):
    import numpy as np
    import torch

    from . import damage, walk_regrow

    torch.set_num_threads(max(1, args.threads))
    for name, ext in (("gif", ".gif"), ("out", ".html")):
        path = getattr(args, name)
        if path and not path.endswith(ext):
            raise UserError(f"--{name} {path}: the file must end in {ext}")
        if path and not Path(path).parent.is_dir():
            raise UserError(f"--{name} {path}: its folder {Path(path).parent} does not exist")
    try:
        kinds = [damage.parse(d) for d in args.damage]
        for k in kinds:
            if k.rounds > 1:
                raise UserError(f"--damage {k}: a walk takes one damage at --at (not repeat:K:KIND)")
        frames = 2 if (args.gif or args.out) else 0
        make = walk_regrow.WalkRegrowConfig.tiny if args.tiny else walk_regrow.WalkRegrowConfig.paper
        kw = dict(seed=args.seed, frames_per_cycle=frames)
        if not args.tiny:
            kw.update(damage_time=args.at, regrow_time=args.regrow_time, nca_per_cycle=args.nca_per_cycle,
                      grow_steps=args.grow_steps)
        if frames and kw.get("nca_per_cycle", 2) % frames:
            kw["frames_per_cycle"] = 1
        cfg = make(**kw)
    except ValueError as e:  # DamageError included
        raise UserError(f"bad walk-regrow settings: {e}") from None
    model_path = Path(args.model) / "model.pt" if Path(args.model).is_dir() else Path(args.model)
    model, payload = _trained_model(model_path)
    for k in kinds:
        try:
            k.mask(payload["target"], np.random.default_rng(0))  # an impossible damage fails here, before the walk
        except damage.DamageError as e:
            raise UserError(str(e)) from None
    try:
        res = walk_regrow.walk_regrow(model, payload, kinds, cfg)
    except (ValueError, damage.DamageError) as e:
        raise UserError(str(e)) from None
    name = model_path.parent.name
    if args.gif or args.out:
        frames = res["frames"][0]
        title = f"{name}, {res['robots'][0]['damage']} at {res['damage_time']:.2f} s"
        if args.gif:
            from .render import living_gif

            living_gif(args.gif, frames, damage_time=res["damage_time"], settle_time=0.05, title=title)
        if args.out:
            from .view import living_figure, write_html

            write_html(living_figure(frames, damage_time=res["damage_time"], settle_time=0.05, title=title), args.out)
    res.pop("frames", None)
    failed = [r["damage"] for r in res["robots"] if r["diverged"]]
    if args.json:
        print(json.dumps(res))
    else:
        _print_walk_regrow(res, name)
    if failed:
        print(f"softregen walk-regrow: error: the simulation diverged for damage {', '.join(failed)}: "
              f"no figures for it", file=sys.stderr)
        return 1
    return 0


def _print_walk_regrow(res: dict, name: str) -> None:
    from . import walk_regrow

    c = res["config"]
    print(f"{name}: grown to {100 * res['similarity_grown']:.1f} % of its target in {c['grow_steps']} steps; damage at "
          f"{res['damage_time']:.3f} s, then one NCA step every {res['steps_per_nca_step']} physics steps "
          f"({c['nca_per_cycle']} a cycle of {1000 * res['cycle_s']:.2f} ms) for {res['sim_time'] - res['damage_time']:.2f} s")
    fmt = lambda v, f="{:.2f}": "-" if v is None else f.format(v)  # noqa: E731
    for r in res["robots"]:
        print(f"  {r['damage']}: removed {100 * r['removed_share']:.0f} % of the body; speed (voxel lengths per cycle) "
              f"before {fmt(r.get('speed_before'))}, just after {fmt(r.get('speed_after'))} "
              f"({fmt(r.get('after_ratio') and 100 * r['after_ratio'], '{:.0f} %')}), regrown "
              f"{fmt(r.get('speed_regrown'))} ({fmt(r.get('regrown_ratio') and 100 * r['regrown_ratio'], '{:.0f} %')}); "
              f"{walk_regrow.SIMILAR:.0%} similar after {fmt(r.get('time_to_similar'), '{:.3f} s')}, "
              f"{c['recovered']:.0%} of the speed back for good after {fmt(r.get('time_to_recover'), '{:.3f} s')}; "
              f"the final body, simulated from rest as the paper does: "
              f"{fmt(r.get('offline_ratio') and 100 * r['offline_ratio'], '{:.0f} %')} of the grown body's speed")
    npc = c["nca_per_cycle"]
    if len(res["robots"]) == 1:  # one robot: its similarity after every NCA step of the cycle
        r = res["robots"][0]
        print("cycle   t (s)  speed  similarity after each NCA step (the first: the cut)")
        for k, t in enumerate(res["cycle_end"]):
            j = (k + 1 - res["damage_cycle"]) * npc
            steps = r["similarity"][max(0, j - npc + 1):j + 1] if j >= 0 else []
            mark = " <- damage" if k + 1 == res["damage_cycle"] else ""
            print(f"{k + 1:5d}  {t:6.3f}  {r['speed'][k]:5.2f}  " + " ".join(f"{100 * v:5.1f}%" for v in steps) + mark)
        print()
        return
    head = "cycle   t (s)  " + "  ".join(f"{r['damage'][:12]:>12}" for r in res["robots"])
    print(head + "   (speed per cycle; similarity at the cycle's end after the damage)")
    for k, t in enumerate(res["cycle_end"]):
        cells = []
        for r in res["robots"]:
            j = (k + 1 - res["damage_cycle"]) * npc
            sim = f" {100 * r['similarity'][j]:5.1f}%" if 0 <= j < len(r["similarity"]) else "       "
            cells.append(f"{r['speed'][k]:5.2f}{sim}")
        mark = " <- damage" if k + 1 == res["damage_cycle"] else ""
        print(f"{k + 1:5d}  {t:6.3f}  " + "  ".join(f"{x:>12}" for x in cells) + mark)


def _add_sweep_damage(sub):
    p = sub.add_parser("sweep-damage", help="regrowth and walking against the share of the body removed "
                                            "(random, chunk, sphere) and under repeated damage")
    p.add_argument("model", metavar="MODEL", help="model.pt written by train-regen (the differentiable NCA)")
    p.add_argument("--evolved", metavar="DIR", help="a finished regen-evolve run of the same body (its best genome "
                                                    "regrows too)")
    p.add_argument("--grown-by", metavar="GENOME", help="with --evolved: the growth genome that grew the body "
                                                       "(<class>_genome.npz), whose alphas the damaged start keeps")
    p.add_argument("--out", required=True, metavar="DIR", help="folder for trials.csv, repeat.csv, examples.json, "
                                                               "summary.json (resumes a sweep stopped there)")
    p.add_argument("--tiny", action="store_true", help="toy sizes (SweepConfig.tiny), for tests")
    p.add_argument("--trials", type=COUNT, help="trials per point (default 20)")
    p.add_argument("--locomotion-trials", type=STEPS, help="of those, simulated (default 5)")
    p.add_argument("--fractions", help="comma-separated shares removed (default 0.1,...,0.9)")
    p.add_argument("--repeat", metavar="KIND", help="the repeated damage (default repeat:10:sphere:3)")
    p.add_argument("--no-locomotion", action="store_true", help="similarity only (no simulation)")
    p.add_argument("--seed", type=SEED, default=0)
    p.add_argument("--threads", type=COUNT, default=1, help="torch threads (default 1)")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=_cmd_sweep_damage)


def _cmd_sweep_damage(args):
    import torch

    from . import damage, damage_sweep, evolve, regen_evolve

    torch.set_num_threads(max(1, args.threads))
    kw = {"seed": args.seed}
    try:
        if args.trials is not None:
            kw["trials"] = args.trials
        if args.locomotion_trials is not None:
            kw["locomotion_trials"] = args.locomotion_trials
        if args.fractions:
            kw["fractions"] = tuple(float(f) for f in args.fractions.split(","))
        if args.repeat:
            if damage.parse(args.repeat).rounds < 2:
                raise UserError(f"--repeat must be a repeat:K:KIND damage, got {args.repeat!r}")
            kw["repeat"] = args.repeat
        cfg = (damage_sweep.SweepConfig.tiny if args.tiny else damage_sweep.SweepConfig.paper)(**kw)
    except ValueError as e:  # DamageError included
        raise UserError(f"bad sweep settings: {e}") from None
    model, payload = _trained_model(args.model)
    methods = [damage_sweep.Differentiable(model, payload, grow_steps=cfg.grow_steps, regrow_steps=cfg.regrow_steps)]
    if args.grown_by and not args.evolved:
        raise UserError("--grown-by needs --evolved")
    if args.evolved:
        try:
            res = regen_evolve.load_result(args.evolved)
            rcfg = regen_evolve.RegenEvolutionConfig.from_dict(res["config"]["config"])
            grown_by = None
            if args.grown_by:
                genome, gcfg, _ = evolve.load_genome(args.grown_by)
                grown_by = (genome, gcfg)
            methods.append(damage_sweep.Evolved(res["genome"], rcfg, res["target"], grown_by=grown_by))
        except (ValueError, KeyError) as e:
            raise UserError(f"{args.evolved}: {e}") from None
    try:
        summary = damage_sweep.run(methods, cfg, args.out, locomotion=not args.no_locomotion, progress=not args.quiet)
    except ValueError as e:
        raise UserError(str(e)) from None
    for row in summary["table"]:
        print(f"{row['method']:>14} {row['kind']:>6}: median trial regrows >= 99 % up to {row['largest_regrown']:g}"
              f" removed; and walks >= 90 % up to {row['largest_regrown_and_walking']:g}")
    for row in summary["repeat_final"]:
        print(f"{row['method']:>14} after {row['rounds']} rounds of {cfg.repeat.split(':', 2)[2]}: "
              f"mean similarity {row['mean_similarity']:.4f}")
    print(f"softregen sweep-damage: wrote {args.out} ({summary['units_wall_s']:.0f} s of sweep)", file=sys.stderr)
    return 0


# --- regen-evolve (evolutionary regeneration, paper section 4.1, Table 1) --------------------

def _add_regen_evolve(sub):
    p = sub.add_parser("regen-evolve", help="evolve a second growth NCA that regrows a damaged body (Table 1)")
    p.add_argument("target", metavar="TARGET", help="7x7x7 (or a 2D 1x7x7 sheet's) .vxa/.npy morphology "
                                                     "or FILE.json#ROBOT_ID")
    p.add_argument("--out", required=True, metavar="DIR", help="run folder (resumes if it holds a checkpoint)")
    p.add_argument("--network", choices=("ff", "lstm"), default="ff")
    p.add_argument("--damage", default="left", help="side removed before regrowth (default left, as the paper)")
    p.add_argument("--population", type=COUNT, default=1000, help="default 1000 (paper)")
    p.add_argument("--generations", type=COUNT, default=1000, help="default 1000 (paper)")
    p.add_argument("--seed", type=SEED, default=0)
    p.add_argument("--largest-component", action="store_true", help="use the target's largest piece")
    p.add_argument("--grown-by", metavar="GENOME", default=None,
                   help="the growth genome that grew TARGET (softregen grow's format, e.g. pick-targets' "
                        "<class>_genome.npz): the damaged start keeps the alphas growth left in the surviving "
                        "cells, as the paper's; without it every surviving voxel starts with alpha 1")
    p.add_argument("--tiny", action="store_true", help="toy settings (tests, SCALE=tiny notebooks)")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.add_argument("--locomotion", action="store_true",
                   help="also simulate the original, damaged and regrown bodies (the paper's settings for "
                        "the body's dimension) into DIR/locomotion.json")
    p.add_argument("--world", choices=("floor", "side"), default="floor",
                   help="where --locomotion walks a 2D sheet: floor (the paper's, default) or side (softregen.sim2d)")
    p.set_defaults(func=_cmd_regen_evolve)


def _regen_task(args, m, damage_kind: str):
    """The damaged start: from the growth that made TARGET (--grown-by), else from the body."""
    import numpy as np

    from . import evolve, regen_evolve

    if args.grown_by is None:
        return regen_evolve.start_from_body(m, damage_kind)
    try:
        genome, gcfg, _ = evolve.load_genome(args.grown_by)
    except FileNotFoundError as e:
        raise UserError(str(e)) from None
    if gcfg.dim != (2 if m.shape[0] == 1 else 3):
        raise UserError(f"{args.grown_by}: a {gcfg.dim}D growth genome for the {m.shape} body {args.target}")
    task = regen_evolve.start_from_growth(genome, gcfg, damage_kind)
    if not np.array_equal(task.target, m):
        raise UserError(f"{args.grown_by} grows a body other than {args.target} "
                        f"({int((task.target != m).sum())} of {m.size} cells differ)")
    return task


def _cmd_regen_evolve(args):
    from . import morphology, regen_evolve

    m = morphology.load(args.target)
    if args.largest_component:
        m = morphology.largest_component(m)
    if m.shape not in ((7, 7, 7), (1, 7, 7)):
        raise UserError(f"{args.target}: the regeneration NCA regrows 7x7x7 bodies or 1x7x7 sheets, got shape {m.shape}")
    if not m.any():
        raise UserError(f"{args.target}: the target has no voxels, nothing to regrow")
    _check_run_folder(args.out)
    dim = 2 if m.shape[0] == 1 else 3
    if args.world == "side" and dim != 2:
        raise UserError("--world side walks 2D sheets only; this target is 7x7x7")
    try:
        if args.tiny:
            cfg = regen_evolve.RegenEvolutionConfig.tiny(args.network, damage=args.damage, dim=dim)
        else:
            t = max(1, round(0.2 * args.population))
            cfg = regen_evolve.RegenEvolutionConfig.paper(
                args.network, damage=args.damage, dim=dim, population=args.population,
                generations=args.generations, truncation=t, elitism=min(t, args.population - 1))
        task = _regen_task(args, m, cfg.damage)
        out = regen_evolve.run(cfg, task, args.seed, args.out, progress=not args.quiet,
                               target_name=str(args.target))
    except ValueError as e:
        raise UserError(str(e)) from None
    if not (Path(out) / "result.npz").exists():  # stopped by a SIGTERM, checkpoint written
        done = regen_evolve.checkpointed_generation(out)
        print(f"softregen regen-evolve: interrupted after generation {done} of {cfg.generations}: "
              f"rerun the same command to resume", file=sys.stderr)
        return 1
    res = regen_evolve.load_result(out)
    row = {"out": str(out), "best_matches": float(res["best_matches"]), "grid_cells": int(res["grid_cells"]),
           "similarity": float(res["best_matches"]) / int(res["grid_cells"])}
    if args.locomotion:
        from . import metrics, provenance
        from .sim import SimConfig
        from .sim2d import SideConfig

        tiny = dict(sim_time=0.06, settle_time=0.01) if args.tiny else {}
        cfg = (SideConfig.side_2d(**tiny) if args.world == "side" else
               SimConfig.paper_3d(**tiny) if dim == 3 else SimConfig.paper_2d(**tiny))
        loc = metrics.locomotion_recovery(res["target"], res["start_types"], res["regrown"], cfg)
        provenance.atomic_write_json(Path(out) / "locomotion.json", provenance.record(cfg, None, **loc))
        row.update(loc)
    print(json.dumps(row))
    return 0


# --- simulate -------------------------------------------------------------------------------

def _add_simulate(sub):
    p = sub.add_parser("simulate", help="simulate robots with the paper's Voxelyze physics (softregen.sim) "
                                        "or standing in the side-view world (softregen.sim2d)")
    p.add_argument("robots", nargs="+", metavar="ROBOT", help=".vxa/.npy morphology or FILE.json#ROBOT_ID")
    p.add_argument("--world", choices=("floor", "side"), default="floor",
                   help="floor: the paper's world (default); side: (1, Y, X) sheets stood up, y as height")
    p.add_argument("--preset", choices=["auto", "paper-3d", "paper-2d", "side-2d", "side-2d-v1"], default="auto",
                   help="auto: paper-2d for (1, Y, X) sheets and paper-3d otherwise on the floor, side-2d in the side "
                        "view (side-2d-v1: the side view before issue 27, of the cached side_2d_* runs)")
    p.add_argument("--sim-time", type=SECONDS, default=None, help="override the simulated time (s)")
    p.add_argument("--settle-early", action="store_true", help="end settling once a body is at rest (floor world)")
    p.add_argument("--gif", type=Path, default=None, metavar="PATH",
                   help="an animated GIF of each run: DIR/<robot>.gif, or PATH.gif for a single robot; the "
                        "body's skin walking as softregen view draws it (floor), or the body from the side (side)")
    p.add_argument("--json", action="store_true", help="one JSON object per robot")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=_cmd_simulate)


SIDE_GIF_EVERY = 320  # side-view steps per recorded frame (about 4 ms at the default step: 75 frames in a 0.3 s run)


def _simulate_config(name: str, args, side: bool):
    from .sim import SimConfig
    from .sim2d import SideConfig

    overrides = {} if args.sim_time is None else {"sim_time": args.sim_time}
    if side:
        if args.gif:
            overrides["record_every"] = SIDE_GIF_EVERY
        return SideConfig.preset(name, **overrides)
    overrides["settle_early"] = args.settle_early
    if args.gif:
        overrides["record_every"] = 100
    return SimConfig.preset(name, **overrides)


def _gif_path(args, path: str) -> Path:
    if args.gif.suffix.lower() == ".gif":
        args.gif.parent.mkdir(parents=True, exist_ok=True)
        return args.gif
    args.gif.mkdir(parents=True, exist_ok=True)
    return args.gif / f"{path.split('#')[-1] if '#' in path else Path(path).stem}.gif"


def _cmd_simulate(args):
    from . import morphology, sim, sim2d

    side = args.world == "side"
    if args.preset != "auto" and args.preset.startswith("side-") != side:
        world = "side" if args.preset.startswith("side-") else "floor"
        raise UserError(f"--preset {args.preset} belongs to the {world} world; add --world {world} or drop --preset")
    if side and args.settle_early:
        raise UserError("--settle-early applies to the floor world only")
    if args.gif and args.gif.suffix.lower() == ".gif" and len(args.robots) != 1:
        raise UserError(f"--gif {args.gif} names one file, for {len(args.robots)} robots: give a folder instead")
    bodies = [morphology.load(path) for path in args.robots]
    if args.gif:  # the GIFs' folder is made before the simulation, not found missing after it
        (args.gif.parent if args.gif.suffix.lower() == ".gif" else args.gif).mkdir(parents=True, exist_ok=True)
    groups = {}  # one batch per preset
    for i, m in enumerate(bodies):
        if side and m.shape[0] != 1:
            raise UserError(f"{args.robots[i]}: the side-view world takes flat sheets of shape (1, Y, X), "
                            f"got shape {m.shape}")
        name = args.preset if args.preset != "auto" else (
            "side-2d" if side else "paper-2d" if m.shape[0] == 1 else "paper-3d")
        groups.setdefault(name, []).append(i)
    rows = [None] * len(bodies)
    from tqdm.auto import tqdm

    bar = tqdm(total=len(bodies), unit="robot", disable=args.quiet, file=sys.stderr, leave=False)
    for name, idx in groups.items():
        try:
            config = _simulate_config(name, args, side)
        except ValueError as e:
            raise UserError(str(e)) from None
        bar.set_description(f"{name}: {len(idx)} robots in one batch")
        res = (sim2d.simulate if side else sim.simulate)([bodies[i] for i in idx], config)
        bar.update(len(idx))
        bar.refresh()  # a batch can finish within tqdm's redraw interval: show its count anyway
        for k, i in enumerate(idx):
            rows[i] = {"file": args.robots[i], "preset": name, "distance": float(res.distance[k]),
                       "fitness": float(res.fitness[k]), "diverged": bool(res.diverged[k]),
                       "voxels": int(res.voxels[k]), "steps": int(res.steps[k]), "dt": float(res.dt[k])}
            if args.gif and res.voxels[k]:
                from . import render

                tr, path = res.trajectory[k], args.robots[i]
                stem = path.split("#")[-1] if "#" in path else Path(path).stem
                out = _gif_path(args, path)
                if side:
                    render.side_view_gif(out, tr, settle_time=config.settle_time, title=stem)
                else:
                    render.locomotion_gif(out, bodies[i], tr["pos"], tr["t"], settle_time=config.settle_time,
                                          title=stem)
                rows[i]["gif"] = str(out)
    bar.close()
    for row in rows:
        print(json.dumps(row) if args.json else
              f"{row['file']}: distance {row['distance']:.4f} voxel lengths, fitness {row['fitness']:.4f}, "
              f"{row['voxels']} voxels, {row['steps']} steps ({row['preset']})"
              + (", DIVERGED" if row["diverged"] else ""))
    return 0


# --- view (an interactive 3D view in one HTML file) ------------------------------------------

def _add_view(sub):
    p = sub.add_parser(
        "view", help="write an interactive 3D view of a robot: one HTML file, any browser, offline",
        description="Write one self-contained HTML file (plotly.js embedded: no network needed) showing a "
                    "robot as cubes in the paper's colours, to turn around and zoom: a body at rest, its "
                    "simulated gait (--simulate, or a trajectory .npz of `softregen grow --trajectory`), or a "
                    "trained regeneration NCA growing from its seed and regrowing after --damage. Animations "
                    "have play/pause and a time slider; FILE.html#autoplay plays at once.")
    p.add_argument("robot", metavar="ROBOT",
                   help=".vxa/.npy morphology, FILE.json#ROBOT_ID, a trajectory .npz, or a model.pt of train-regen")
    p.add_argument("--out", required=True, metavar="HTML", help="the HTML file to write")
    p.add_argument("--simulate", action="store_true", help="simulate the body (softregen.sim) and animate its gait")
    p.add_argument("--preset", choices=["auto", "paper-3d", "paper-2d"], default="auto",
                   help="with --simulate: paper settings; auto: paper-2d for (1, Y, X) sheets, paper-3d otherwise")
    p.add_argument("--sim-time", type=SECONDS, default=None, help="with --simulate: override the simulated time (s)")
    p.add_argument("--record-every", type=COUNT, default=50,
                   help="with --simulate: simulator steps between recorded frames (default 50)")
    p.add_argument("--max-frames", type=_whole(2), default=150,
                   help="animation frames at most; recorded frames are thinned evenly in time (default 150)")
    p.add_argument("--damage", default=None, choices=("left", "right", "top", "bottom", "front", "back", "sphere"),
                   help="with a MODEL.pt: cut the grown body and show its regrowth (default: growth only)")
    p.add_argument("--grow-steps", type=STEPS, default=60, help="with a MODEL.pt: growth steps from the seed (default 60)")
    p.add_argument("--steps", type=STEPS, default=200, help="with --damage: regrowth steps after it (default 200)")
    p.add_argument("--every", type=COUNT, default=None,
                   help="with a MODEL.pt: NCA steps between frames (default: about 60 frames in all)")
    p.add_argument("--seed", type=SEED, default=0, help="with a MODEL.pt: seed of the growth (as softregen regrow)")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=_cmd_view)


def _stages(names, quiet: bool):
    """A progress bar over named stages (on stderr, so stdout stays clean)."""
    from tqdm.auto import tqdm

    return tqdm(total=len(names), disable=quiet, unit="stage", file=sys.stderr, leave=False,
                bar_format="{desc}{n}/{total} stages [{elapsed}]")


def _cmd_view(args):
    import time

    import numpy as np

    out = Path(args.out)
    if out.suffix.lower() not in (".html", ".htm"):
        raise UserError(f"--out {out}: the view is an HTML file; name it *.html")
    src = args.robot
    kind = "model" if src.endswith(".pt") else "trajectory" if src.endswith(".npz") else "body"
    if args.damage and kind != "model":
        raise UserError(f"--damage needs a model.pt written by train-regen, not {src}")
    if args.simulate and kind != "body":
        raise UserError(f"--simulate takes a body (.vxa, .npy, FILE.json#ID), not {src}"
                        + (" (a trajectory is already simulated: leave --simulate out)" if kind == "trajectory" else ""))
    t0 = time.perf_counter()
    from . import view

    note = ""
    if kind == "model":
        import torch

        torch.set_num_threads(1)  # a 9x9x9 grid: one thread is fastest
        model, payload = _trained_model(src)
        bar = _stages(["grow", "draw", "write"], args.quiet)
        bar.set_description("grow")
        states, labels, ticks = view.regrowth_history(
            model, payload["target"], args.damage, grow_steps=args.grow_steps, regrow_steps=args.steps,
            seed=args.seed, every=args.every, cell=payload["seed_cell"])
        bar.update(); bar.set_description("draw")
        name = str(payload.get("target_name") or Path(src).parent.name).split("#")[-1]
        fig = view.regrowth_figure(states, labels, ticks=ticks, title=name)  # the labels name the damage
        frames = len(states)
        note = labels[-1]
    else:
        from . import morphology

        if kind == "trajectory":
            try:
                tr = view.load_trajectory(src)
            except ValueError as e:
                raise UserError(str(e)) from None
            body = morphology.validate(tr["morphology"], name=src)
        else:
            body = morphology.load(src)
        if not body.any():
            raise UserError(f"{src}: the body has no voxels, nothing to show")
        bar = _stages(["simulate", "draw", "write"] if args.simulate else ["draw", "write"], args.quiet)
        if args.simulate:
            from .sim import SimConfig, simulate

            bar.set_description("simulate")
            preset = args.preset if args.preset != "auto" else ("paper-2d" if body.shape[0] == 1 else "paper-3d")
            overrides = {"record_every": args.record_every}
            if args.sim_time is not None:
                overrides["sim_time"] = args.sim_time
            try:
                config = SimConfig.preset(preset, **overrides)
            except ValueError as e:
                raise UserError(str(e)) from None
            res = simulate([body], config)
            tr = {"t": res.trajectory[0]["t"], "pos": res.trajectory[0]["pos"], "morphology": body,
                  "settle_time": config.settle_time, "distance": float(res.distance[0])}
            if res.diverged[0]:
                print(f"softregen view: warning: the simulation of {src} diverged", file=sys.stderr)
        if kind == "trajectory" or args.simulate:
            if args.simulate:
                bar.update()
            bar.set_description("draw")
            name = src.split("#")[-1] if "#" in src else Path(src).stem
            if name == "best_trajectory":
                name = Path(src).parent.name
            try:
                fig = view.locomotion_figure(body, tr["pos"], tr["t"], settle_time=tr["settle_time"],
                                             max_frames=args.max_frames, title=name)
            except ValueError as e:
                raise UserError(f"{src}: {e}") from None
            frames = len(fig.frames)
            d = view.travelled(tr["t"], tr["pos"], tr["settle_time"])[-1]
            note = f"distance {d:.2f} voxel lengths"
        else:
            bar.set_description("draw")
            fig = view.body_figure(body, title=src.split("#")[-1] if "#" in src else Path(src).name)
            frames = 0
            note = f"{morphology.num_voxels(body)} voxels"
    bar.update(); bar.set_description("write")
    view.write_html(fig, out)
    bar.update(); bar.close()
    secs = time.perf_counter() - t0
    print(f"{out}: {out.stat().st_size / 1e6:.1f} MB, {frames} frames, {note} ({secs:.1f} s)")
    return 0


# --- pick-targets (the regeneration targets, paper section 4) ----------------------------

def _add_pick_targets(sub):
    p = sub.add_parser("pick-targets", help="pick the biped, tripod and multiped targets from 3D evolution runs",
                       description="Simulate the best distinct bodies of each run at five time-step fractions and "
                                   "pick three that walk well and differ in their number of feet "
                                   "(softregen.targets); writes DIR/<class>.vxa and DIR/<class>.json.")
    p.add_argument("runs", nargs="+", metavar="RUN", help="3D evolution run folders (softregen evolve)")
    p.add_argument("--out", required=True, metavar="DIR", help="folder for <class>.vxa and <class>.json")
    p.add_argument("--per-run", type=COUNT, default=10, help="distinct best bodies taken from each run (default 10)")
    p.add_argument("--final", type=STEPS, default=0, metavar="K",
                   help="also the K fittest distinct bodies of each run's last generation (default 0; a run still "
                        "under way offers its last finished generation's elites, from its checkpoint)")
    p.add_argument("--min-distance", type=_real(0), default=None,
                   help="robust distance a target needs, voxel lengths (default softregen.targets.MIN_DISTANCE)")
    p.add_argument("--candidates", metavar="CSV", default=None, help="also write every candidate's distances here")
    p.add_argument("--keep", action="store_true",
                   help="a class that already has a target in DIR (DIR/<class>.json) keeps it, and only the other "
                        "classes are picked, among bodies with other numbers of feet (softregen.targets rule 6): "
                        "runs made on a target stay valid when more candidates come")
    p.set_defaults(func=_cmd_pick_targets)


def _cmd_pick_targets(args):
    from . import morphology, targets

    from .evolve import load_checkpoint_arrays, load_run
    from .files import load_json

    unfinished = {}  # run: generations finished, where the last generation comes from a checkpoint
    for r in args.runs:  # every file the pick reads is checked before the first simulation
        if not (Path(r) / "config.json").exists():
            raise UserError(f"{r} is not an evolution run folder (no config.json)")
        run = load_run(r)
        if run.config.dim != 3:
            raise UserError(f"{r}: a {run.config.dim}D run; the regeneration targets are 3D bodies "
                            f"(softregen evolve --dim 3)")
        if args.final and not (Path(r) / "final_population.npz").exists() and (Path(r) / "checkpoint.npz").exists():
            load_checkpoint_arrays(r)
            unfinished[r] = len(run.best.get("fitness", ()))
    min_d = targets.MIN_DISTANCE if args.min_distance is None else args.min_distance
    kept = {}
    if args.keep:
        for cls in targets.CLASSES:
            record = Path(args.out) / f"{cls}.json"
            if record.exists():
                feet = load_json(record, what="a target record with its number of feet", keys=("feet",))["feet"]
                try:
                    kept[cls] = int(feet)
                except (ValueError, TypeError) as e:
                    raise UserError(f"{record}: not a target record with its number of feet ({e})") from None
    for r, done in unfinished.items():
        print(f"{r}: unfinished ({done} generations): its last generation's elites stand in for the final population")
    for cls, feet in kept.items():
        print(f"{args.out}/{cls}.vxa: kept ({feet} feet)")
    try:
        cands = targets.candidates_from_runs(args.runs, args.per_run, final=args.final)
    except ValueError as e:
        raise UserError(str(e)) from None
    if args.candidates:  # written before the pick, so that a failed pick can be looked into
        Path(args.candidates).parent.mkdir(parents=True, exist_ok=True)
        targets.candidates_table(cands, min_d).to_csv(args.candidates, index=False)
    picks = targets.pick(cands, min_d, partial=True, kept=kept)
    # The classes found are written (their runs can start); an older record of a class not
    # found (nor kept) is removed, so that no target outlives the rule that no longer picks it.
    found = {cls for cls, _ in picks} | set(kept)
    for cls in targets.CLASSES:
        if cls not in found:
            for suffix in (".json", ".vxa", "_genome.npz"):
                (Path(args.out) / f"{cls}{suffix}").unlink(missing_ok=True)
    targets.write_targets(picks, args.out, min_distance=min_d,
                          extra={"candidates": len(cands), "runs": [Path(r).name for r in args.runs],
                                 "per_run": args.per_run, "final": args.final,
                                 **({"unfinished_runs": {Path(r).name: n for r, n in unfinished.items()}}
                                    if unfinished else {})})
    for cls, c in picks:
        print(f"{args.out}/{cls}.vxa: {c.run} generation {c.generation}, {c.feet} feet, "
              f"{morphology.num_voxels(c.morphology)} voxels, robust distance {c.robust_distance:.2f} "
              f"({min(c.distances):.2f}-{max(c.distances):.2f})")
    if len(found) < len(targets.CLASSES):  # a partial pick (status 1), not a refusal: the classes found are written
        lost = [cls for cls in targets.CLASSES if cls not in found]
        print(f"softregen pick-targets: error: no {' or '.join(lost)}: {targets.missing(cands, min_d)}"
              + (f" (every candidate's distances: {args.candidates})" if args.candidates else "")
              + "; add candidates from another run"
              + (f" (written: {', '.join(cls for cls, _ in picks)})" if picks else ""), file=sys.stderr)
        return 1
    return 0


# --- registry -----------------------------------------------------------------------------

# --- campaign (the paper's evolution statistics at its own number of runs, Figs. 3b and 4b) --

def _add_campaign(sub):
    p = sub.add_parser(
        "campaign", help="run every evolution run of Fig. 3b or 4b at the paper's scale (resumable)",
        description="Run, resume or report the evolution runs of one figure at the paper's design (softregen.campaign): "
                    "fig3b, 10 + 10 2D runs of 300 x 500; fig4b, 24 + 24 3D runs of 100 x 300 with the voxel cost "
                    "and the robust fitness. Finished runs are skipped (read from their folders' records), unfinished "
                    "ones resume from their checkpoints, and a run being written by another process is refused.")
    p.add_argument("name", choices=("fig3b", "fig4b"), help="the figure whose runs to make")
    p.add_argument("--data", default="data/evolution", metavar="DIR", help="folder of the run folders (default data/evolution)")
    p.add_argument("--runs-per-network", type=_whole(1, 1000), default=None, metavar="N",
                   help="seeds 0 .. N-1 of each network (default: the paper's, 10 for fig3b and 24 for fig4b)")
    p.add_argument("--jobs", type=COUNT, default=2, help="runs at a time on this machine, one core each (default 2)")
    p.add_argument("--only", nargs="+", default=None, metavar="RUN",
                   help="run only these run folders of the campaign, one after another in this process")
    p.add_argument("--address", default=None,
                   help="send whole runs to the Ray cluster at this address (default: $RAY_ADDRESS if set)")
    p.add_argument("--session-generations", type=COUNT, default=10, metavar="G",
                   help="with a Ray cluster: generations per session, after which a run's files come back (default 10)")
    p.add_argument("--pending", action="store_true", help="print the run folders still to do, one per line, and stop")
    p.add_argument("--status", action="store_true", help="print each run's generation, hours spent and left, and stop")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=_cmd_campaign)


def _cmd_campaign(args):
    import os

    from . import campaign, evolve

    camp = campaign.campaign(args.name)
    n = args.runs_per_network
    root = Path(args.data)
    if root.exists() and not root.is_dir():
        raise UserError(f"--data {root}: not a folder")
    if args.status:
        table = campaign.status(camp, root, n)
        print(table.to_string(index=False))
        print(campaign.summary(table))
        return 0
    todo = campaign.pending(camp, root, n)
    if args.pending:
        print("\n".join(r.name for r in todo))
        return 0
    if args.only:
        design = {r.name: r for r in camp.runs(max(n or 0, 1000))}
        unknown = [name for name in args.only if Path(name).name not in design]
        if unknown:
            raise UserError(f"{unknown[0]} is not a run of campaign {args.name} (its folders are named like "
                            f"{camp.runs()[0].name})")
        todo = [design[Path(name).name] for name in args.only]
    address = args.address or os.environ.get("RAY_ADDRESS")
    try:
        if address:
            states = campaign.run_ray(camp, root, address=address, runs=todo,
                                      session_generations=args.session_generations, progress=not args.quiet)
        elif args.only:
            states = [campaign.run_one(r, root, progress=not args.quiet) for r in todo]
        else:
            states = campaign.run_local(camp, root, jobs=args.jobs, runs=todo)
    except evolve.RunFolderError as e:
        raise UserError(str(e)) from None
    busy = [r.name for r, s in zip(todo, states) if s is None]
    if busy:
        print(f"softregen campaign: {len(busy)} run(s) skipped, being written by another process: "
              f"{', '.join(busy)}", file=sys.stderr)
    left = [r.name for r, s in zip(todo, states) if s is not None and not s.complete]
    if left:  # stopped by a SIGTERM: make must not take these runs as done
        print(f"softregen campaign: {len(left)} run(s) interrupted ({', '.join(left)}): rerun the same command "
              "to resume", file=sys.stderr)
        return 1
    if busy:
        return 1
    print(f"campaign {args.name}: {len(todo)} run(s) done; "
          + campaign.summary(campaign.status(camp, root, n)).split(": ", 1)[1])
    return 0


SUBCOMMANDS = [_add_info, _add_convert, _add_simulate, _add_evolve, _add_grow, _add_train_regen, _add_regrow,
               _add_sweep_damage, _add_walk_regrow, _add_regen_evolve, _add_pick_targets, _add_view, _add_campaign]


# The outputs of each subcommand (argument names): a failed command removes those it created.
OUTPUTS = {"convert": ("dest",), "evolve": ("out",), "grow": ("out", "strip", "trajectory"),
           "train-regen": ("out",), "regrow": ("out",), "regen-evolve": ("out",), "simulate": ("gif",),
           "view": ("out",), "pick-targets": ("out", "candidates"), "sweep-damage": ("out",),
           "walk-regrow": ("gif", "out")}


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(
        prog="softregen",
        description="Grow, evolve, simulate and regenerate soft voxel robots "
                    "(Horibe et al., severe damage recovery in evolving soft robots).",
    )
    parser.add_argument("--version", action="version", version=f"softregen {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for add in SUBCOMMANDS:
        add(sub)
    return parser


def _new_outputs(args) -> list[Path]:
    """The output paths of this command that do not exist yet (and their first missing parent)."""
    new = []
    for name in OUTPUTS.get(args.command, ()):
        value = getattr(args, name, None)
        if not value:
            continue
        path = Path(value)
        while not path.parent.exists() and path.parent != path:
            path = path.parent  # remove the folders made for the output too
        if not path.exists():
            new.append(path)
    return new


def _remove_new(paths) -> None:
    """Undo a failed command's outputs; a new run folder that reached a checkpoint is kept (a
    rerun resumes from it)."""
    import shutil

    for path in paths:
        if path.is_dir():
            if not any(path.rglob("checkpoint.*")):
                shutil.rmtree(path, ignore_errors=True)
        elif path.exists():
            path.unlink(missing_ok=True)


def _os_error(e: OSError) -> str:
    """An error of the operating system (no such folder, permission denied, disk full...)."""
    where = " -> ".join(str(f) for f in (e.filename, e.filename2) if f)
    return f"{where}: {e.strerror or e}"


def main(argv=None) -> int:
    parser = build_parser()
    try:
        args = parser.parse_args(argv)
    except SystemExit as e:  # a refused option returns its status as every other error does
        if e.code in (0, None):  # --help, --version
            raise
        return int(e.code) if isinstance(e.code, int) else 2
    if not getattr(args, "func", None):
        parser.print_help()
        return 2
    from .files import BadFile, one_line
    from .morphology import MorphologyError
    from .sim import ArchUnavailable, SettingError

    new = _new_outputs(args)
    try:
        return int(args.func(args) or 0)
    except (UserError, BadFile, MorphologyError, FileNotFoundError, ArchUnavailable, SettingError, OSError) as e:
        _remove_new(new)
        msg = _os_error(e) if isinstance(e, OSError) and e.filename else str(e)
        print(f"softregen {args.command}: error: {one_line(msg, 600)}", file=sys.stderr)
        return 2
