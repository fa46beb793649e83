"""Training speed of the regeneration NCA (paper section 4.2, Algorithm 1), in iterations/s.

One iteration = one training step at the paper's settings: a 7x7x7 grid, batch 5, T ~ U[48, 64]
NCA steps (the mean, 56, is used so that variants do equal work), loss, backward, Adam step.
The batch is five grown bodies: the first states of the pool saved at the end of a cached
training run (data/regen/legged-038/checkpoint.pt, a 59-voxel legged body), and the released
architecture starts from that run's trained network, so the bodies stay alive through the
unroll. (The compiled path's work grows with the live cells: timing it on seed states, which a
random network soon kills, would flatter it.) The paper-text architecture, with no trained
network, starts from random weights on the same states; the last column shows the fraction of
the grid alive at the end.

Variants:
  train       whole steps of Algorithm 1 (softregen.train.Trainer resumed from that checkpoint:
              pool sampling, the seed and two damaged states, T ~ U[48, 64], loss with the
              run's terms, backward, gradient normalisation, Adam), through the compiled path;
              the figure a training run sees (released architecture only)
  train-tensor  the same through the tensor-op path
  train-noguard  `train` without the dead-pool guard's per-step scan of the pool (the step as
              it was before issue 11): train / train-noguard is the guard's cost
  conv3d      a straightforward loop: NCA.conv_step (conv3d perception on channels-first
              tensors, 1x1x1 conv3d layers, max_pool3d masks), autograd per op
  gather      the 27 neighbourhoods gathered with one index into a (C, 27, cells) array, the
              perception one batched matmul (depthwise) or one matmul (full), on (C, cells)
  autograd    the (cells, C) state, whose (B, C, Z, Y, X) view is channels-last memory, so
              oneDNN's conv3d runs without copies; 1x1x1 layers as addmm; separable alive
              maxima; autograd per op (softregen.nca before the hand-written backward)
  compiled    softregen.nca's training path on the CPU: the unrolled steps as compiled numba
              loops (softregen.nca_cpu), forward in one call and backward in another; the
              perception and update network on the firing cells only, the backward on the
              cells that fired and stayed alive, BLAS (one thread) for the update layers
  tensor      softregen.nca's tensor-op path (compiled_cpu=False; the training path on other
              devices): the autograd step's layout, the depthwise perception as a one-to-one
              depthwise conv of the repeated state, alive masks by average pooling, the
              update network on the firing cells only, and all steps one autograd function
              with a hand-written backward
  compile     the autograd step under torch.compile (inductor, dynamic=False; only with
              --compile; minutes to compile)
Each at the released architecture (depthwise perception, 32-32) and the paper-text one (full
perception, 64-64), with 1 and 2 torch threads; --parallel K also runs K trainings at once
(separate processes, 1 thread each) and reports their summed rate.

    .venv/bin/python bench/nca_train.py [--iters 20] [--parallel 2] [--compile] [--repeats 3]
        [--variants train,compiled,tensor] [--threads 1]

The machine is shared: the script prints ``uptime`` before and after; timings under load are
pessimistic.
"""

from __future__ import annotations

import argparse
import multiprocessing as mp
import os
import subprocess
import time
from pathlib import Path

import numpy as np
import torch
import torch.nn.functional as F

from softregen import nca_cpu
from softregen.nca import NCA, NCAConfig
from softregen.train import per_sample_loss

BATCH, T = 5, 56
CHECKPOINT = Path(__file__).resolve().parents[1] / "data" / "regen" / "legged-038" / "checkpoint.pt"


def gather_forward(model, x, steps, gen):
    """The gather + batched-matmul step (an earlier softregen.nca), for comparison."""
    cfg = model.config
    B, Z, Y, X, C = x.shape
    N = Z * Y * X
    M = B * N
    idx = neighbour_index((Z, Y, X))
    g = idx[None] + (torch.arange(B) * N)[:, None, None]
    gidx = torch.where(idx[None] == N, B * N, g).permute(2, 0, 1).reshape(-1)
    fires = (torch.rand(steps, 1, M, generator=gen) < cfg.fire_rate).to(x.dtype)
    depthwise = cfg.perception == "depthwise"
    wp = model.perception.reshape(C, 3, 27) if depthwise else model.perception.reshape(3 * C, C * 27)
    ws = list(model.weights)
    bs = [b[:, None] for b in model.biases]
    dead = model.dead_state(x.dtype)[:, None]
    zero_col = x.new_zeros(C, 1)
    thr, a = cfg.alive_threshold, cfg.alive
    s = x.reshape(M, C).t()
    for t in range(steps):
        nb = torch.cat([s, zero_col], 1).index_select(1, gidx).view(C, 27, M)
        pre = nb[a].amax(0) > thr
        p = torch.bmm(wp, nb).view(3 * C, M) if depthwise else wp @ nb.view(C * 27, M)
        h = torch.relu(torch.addmm(bs[0], ws[0], p))
        for w, b in zip(ws[1:-1], bs[1:]):
            h = torch.relu(torch.addmm(b, w, h))
        s_new = torch.addmm(s, ws[-1], h * fires[t])
        with torch.no_grad():
            post = F.max_pool3d(s_new[a].view(B, 1, Z, Y, X), 3, stride=1, padding=1).view(M) > thr
        s = torch.where(pre & post, s_new, dead)
    return s.t().reshape(B, Z, Y, X, C)


def neighbour_index(shape) -> torch.Tensor:
    """(N, 27) flat indices of each cell's 3x3x3 neighbours; outside the grid -> N."""
    return torch.from_numpy(nca_cpu.neighbours((1, *shape)).astype(np.int64))


def conv_forward(model, x, steps, gen):
    for _ in range(steps):
        fire = torch.rand(x.shape[:-1], generator=gen) < model.config.fire_rate
        x = model.conv_step(x, fire)
    return x


def _max3x3x3(v):
    """3x3x3 maximum (outside = -inf) of a (B, Z, Y, X) tensor, one axis at a time."""
    for d in (1, 2, 3):
        n = v.shape[d]
        pad = [0] * 6
        pad[2 * (3 - d)] = pad[2 * (3 - d) + 1] = 1
        vp = F.pad(v, pad, value=float("-inf"))
        v = torch.maximum(torch.maximum(vp.narrow(d, 0, n), vp.narrow(d, 1, n)), vp.narrow(d, 2, n))
    return v


def autograd_step(model, s, fire, grid):
    """One step of the channels-last (cells, C) layout with autograd per op (the previous
    softregen.nca step)."""
    cfg = model.config
    B, Z, Y, X = grid
    M, C = s.shape
    groups = C if cfg.perception == "depthwise" else 1
    wts = [w.t() for w in model.weights]
    thr, a = cfg.alive_threshold, cfg.alive
    with torch.no_grad():
        pre = _max3x3x3(s[:, a].reshape(B, Z, Y, X)).view(M) > thr
    p = F.conv3d(s.view(B, Z, Y, X, C).permute(0, 4, 1, 2, 3), model.perception, padding=1, groups=groups)
    h = torch.relu(torch.addmm(model.biases[0], p.permute(0, 2, 3, 4, 1).reshape(M, 3 * C), wts[0]))
    for w, b in zip(wts[1:-1], list(model.biases)[1:]):
        h = torch.relu(torch.addmm(b, h, w))
    s_new = torch.addmm(s, h * fire, wts[-1])
    with torch.no_grad():
        post = _max3x3x3(s_new[:, a].reshape(B, Z, Y, X)).view(M) > thr
    return torch.where((pre & post)[:, None], s_new, model.dead_state(s.dtype))


def autograd_forward(model, x, steps, gen, step=autograd_step):
    B, Z, Y, X, C = x.shape
    M = B * Z * Y * X
    fires = (torch.rand(steps, M, 1, generator=gen) < model.config.fire_rate).to(x.dtype)
    s = x.reshape(M, C)
    for t in range(steps):
        s = step(model, s, fires[t], (B, Z, Y, X))
    return s.view(B, Z, Y, X, C)


def checkpoint() -> dict:
    """The end of a cached training run: its pool (grown bodies), model and target."""
    if not CHECKPOINT.exists():
        raise SystemExit(f"{CHECKPOINT} is missing; rebuild it with "
                         "`make -f data.mk data/regen/legged-038/model.pt`")
    return torch.load(CHECKPOINT, map_location="cpu", weights_only=False)


def time_training(variant: str, config: NCAConfig, threads: int, iters: int, warmup: int = 2):
    """(it/s, CPU it/s, fraction of the grid alive at the end) of ``iters`` training steps."""
    torch.set_num_threads(threads)
    ck = checkpoint()
    if variant in ("train", "train-tensor", "train-noguard"):
        return time_trainer(ck, variant != "train-tensor", iters, warmup, guard=variant != "train-noguard")
    model = NCA(config, seed=0)
    if config == NCAConfig(**{**ck["config"]["nca"], "update_widths": tuple(ck["config"]["nca"]["update_widths"])}):
        model.load_state_dict(ck["model"])             # the trained network keeps the bodies alive
    opt = torch.optim.Adam(model.parameters(), lr=2e-3)
    target = torch.from_numpy(ck["target"].astype(np.int64))
    gen = torch.Generator().manual_seed(0)
    x0 = ck["pool"][:BATCH].clone()
    if variant == "conv3d":
        run = lambda x: conv_forward(model, x, T, gen)  # noqa: E731
    elif variant == "gather":
        run = lambda x: gather_forward(model, x, T, gen)  # noqa: E731
    elif variant == "compiled":
        run = lambda x: model(x, T, generator=gen, compiled_cpu=True)  # noqa: E731
    elif variant == "tensor":
        run = lambda x: model(x, T, generator=gen, compiled_cpu=False)  # noqa: E731
    elif variant == "autograd":
        run = lambda x: autograd_forward(model, x, T, gen)  # noqa: E731
    elif variant == "compile":
        step = torch.compile(autograd_step, dynamic=False)
        t0 = time.perf_counter()
        run = lambda x: autograd_forward(model, x, T, gen, step=step)  # noqa: E731
        run(x0).sum().backward()
        print(f"# compile: first forward + backward {time.perf_counter() - t0:.0f} s", flush=True)
    else:
        raise ValueError(variant)
    for i in range(warmup + iters):
        if i == warmup:
            t0, c0 = time.perf_counter(), time.process_time()
        out = run(x0)
        loss = per_sample_loss(out, target, alive_weight=1.0)["loss"].mean()  # as train.py's defaults
        opt.zero_grad()
        loss.backward()
        with torch.no_grad():
            for p in model.parameters():
                p.grad /= p.grad.norm() + 1e-8
        opt.step()
    return iters / (time.perf_counter() - t0), iters / (time.process_time() - c0), alive_fraction(out, config)


def time_trainer(ck: dict, compiled: bool, iters: int, warmup: int, guard: bool = True):
    """Whole steps of Algorithm 1 (softregen.train.Trainer), resumed from the checkpoint."""
    from softregen import nca, train
    from softregen.train import Trainer, TrainConfig

    guarded = train.dead_states
    if not guard:
        train.dead_states = lambda state, config: torch.zeros(state.shape[0], dtype=torch.bool)
    nca.COMPILED_CPU = compiled
    trainer = Trainer(ck["target"], TrainConfig.from_dict(ck["config"]), seed=ck["seed"])
    trainer.load_state_dict(ck)
    for i in range(warmup + iters):
        if i == warmup:
            t0, c0 = time.perf_counter(), time.process_time()
        trainer.train_step()
    nca.COMPILED_CPU = True
    train.dead_states = guarded
    return (iters / (time.perf_counter() - t0), iters / (time.process_time() - c0),
            alive_fraction(trainer.pool, trainer.config.nca))


def alive_fraction(states: torch.Tensor, config: NCAConfig) -> float:
    return float((states.detach()[..., config.alive] > config.alive_threshold).float().mean())


def _worker(args):
    return time_training(*args)


def uptime() -> str:
    try:
        return subprocess.run(["uptime"], capture_output=True, text=True).stdout.strip()
    except OSError:
        return "?"


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--iters", type=int, default=20, help="timed iterations per variant")
    ap.add_argument("--parallel", type=int, default=2, help="also run this many trainings at once (0: skip)")
    ap.add_argument("--compile", action="store_true", help="also time torch.compile (minutes to compile)")
    ap.add_argument("--skip-conv3d", action="store_true", help="skip the conv3d and gather variants")
    ap.add_argument("--quick", action="store_true", help="train and compiled, released architecture, 1 thread only")
    ap.add_argument("--variants", help="comma-separated variants to time (default: all but compile)")
    ap.add_argument("--threads", help="comma-separated torch thread counts (default 1,2)")
    ap.add_argument("--repeats", type=int, default=1, help="time each case this many times; report the median and range")
    args = ap.parse_args()
    print(f"# cpus {os.cpu_count()}, torch {torch.__version__}")
    print(f"# load before: {uptime()}")
    archs = {"released (depthwise, 32-32)": NCAConfig.released(),
             "paper text (full, 64-64)": NCAConfig.paper_text()}
    print("# it/s: wall clock; cpu it/s: per second of this process's CPU time (less sensitive to load)")
    print(f"{'variant':12s} {'architecture':28s} {'threads':>7s} {'it/s':>7s} {'cpu it/s':>8s} "
          f"{'20k steps (min)':>16s} {'alive':>6s}")
    variants = (["train", "train-tensor", "compiled", "tensor", "autograd"]
                + ([] if args.skip_conv3d else ["gather", "conv3d"]) + (["compile"] if args.compile else []))
    thread_counts = (1, 2)
    if args.quick:
        archs = dict(list(archs.items())[:1])
        variants, thread_counts = ["train", "compiled"], (1,)
    if args.variants:
        variants = args.variants.split(",")
    if args.threads:
        thread_counts = tuple(int(t) for t in args.threads.split(","))
    for variant in variants:
        for name, cfg in archs.items():
            if variant.startswith("train") and cfg != NCAConfig.released():
                continue
            for threads in thread_counts:
                runs = [time_training(variant, cfg, threads, args.iters) for _ in range(args.repeats)]
                rates = sorted(r[0] for r in runs)
                rate = float(np.median(rates))
                cpu_rate, alive = float(np.median([r[1] for r in runs])), runs[-1][2]
                spread = f"  (runs {rates[0]:.2f}-{rates[-1]:.2f})" if args.repeats > 1 else ""
                print(f"{variant:12s} {name:28s} {threads:7d} {rate:7.2f} {cpu_rate:8.2f} {20000 / rate / 60:16.1f} "
                      f"{alive:6.2f}{spread}", flush=True)
    if args.parallel > 1:
        cfg = NCAConfig.released()
        ctx = mp.get_context("spawn")
        with ctx.Pool(args.parallel) as pool:
            t0 = time.perf_counter()
            rates = [r[0] for r in pool.map(_worker, [("train", cfg, 1, args.iters)] * args.parallel)]
            wall = time.perf_counter() - t0
        print(f"parallel: {args.parallel} trainings x 1 thread, released: per training "
              f"{', '.join(f'{r:.2f}' for r in rates)} it/s, summed {sum(rates):.2f} it/s (wall {wall:.0f} s)")
    print(f"# load after: {uptime()}")


if __name__ == "__main__":
    main()
