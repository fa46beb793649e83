"""Which IoU term trains the regeneration NCA better: the reference's argmax IoU (no gradient)
or a differentiable soft IoU? (paper section 4.2 loss; softregen.train.per_sample_loss)

Without ``--target``, a small-scale comparison: the toy configuration (TrainConfig.tiny: pool
8, batch 4, T ~ U[6, 8], widths 16-16) on the 5x5x5 toy body, several seeds per variant;
reports the mean loss of the last 50 steps and the similarity after growth (8 steps) and
after a left and a top cut (8 steps).

With ``--target`` (a morphology, e.g. ``"reference/voxelyze/voxelyze_3d_legged_calibration.json#3d-legged-11-038"``),
the paper's settings as train-regen runs them (7x7x7, pool 32, batch 5, T ~ U[48, 64], the
released architecture, train.py's default loss terms) for ``--steps`` steps each, without
early stopping; reports the mean batch similarity of the last 200 steps, the first step at
which that 200-step mean reached 0.999, and the similarity after growth (60 steps) and after
each of the six cuts (200 steps), 4 trials.

    .venv/bin/python bench/iou_compare.py [--steps 300] [--seeds 4] [--lr 2e-3] [--target BODY]

Measured (legged-038, --steps 1200 --seeds 3, code 66318d2): both variants grow and regrow
the body exactly (growth 100 %, six cuts 99.9-100 %), but the argmax IoU reaches a 200-step
mean batch similarity of 0.999 sooner, at step 835 (742-890), against 1073 (1022-1122) for
the soft IoU.
"""

from __future__ import annotations

import argparse
import tempfile
from pathlib import Path

import numpy as np
import pandas as pd

from softregen import train
from softregen.nca import load_model


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=300)
    ap.add_argument("--seeds", type=int, default=4)
    ap.add_argument("--lr", type=float, default=2e-3)
    ap.add_argument("--target", help="train on this morphology at the paper's settings (largest piece)")
    args = ap.parse_args()
    if args.target:
        return compare_at_paper_scale(args)
    body = train.tiny_body()
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for iou in ("argmax", "soft"):
            for seed in range(args.seeds):
                out = Path(tmp) / f"{iou}_{seed}"
                cfg = train.TrainConfig.tiny(steps=args.steps, lr=args.lr, iou=iou, checkpoint_every=10000)
                s = train.train(body, out, cfg, seed=seed)
                log = pd.read_csv(out / "loss.csv")
                model, _ = load_model(out / "model.pt")
                ev = train.evaluate(model, body, trials=4, grow_steps=8, regrow_steps=8, stability_steps=0,
                                    damage_kinds=("left", "top"), seed=seed, record_every=0)
                rows.append({"iou": iou, "seed": seed, "last50_loss": log["loss"].tail(50).mean(),
                             "growth_sim": np.mean(ev["growth"]["final"]),
                             "left_sim": np.mean(ev["damage"]["left"]["final"]),
                             "top_sim": np.mean(ev["damage"]["top"]["final"]), "wall_s": s["train_wall_s"]})
                print(rows[-1], flush=True)
    df = pd.DataFrame(rows)
    print(df.groupby("iou")[["last50_loss", "growth_sim", "left_sim", "top_sim"]].agg(["mean", "std"]).round(4))


def compare_at_paper_scale(args):
    from softregen import morphology

    body = morphology.largest_component(morphology.load(args.target))
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for iou in ("argmax", "soft"):
            for seed in range(args.seeds):
                out = Path(tmp) / f"{iou}_{seed}"
                cfg = train.TrainConfig(steps=args.steps, lr=args.lr, iou=iou, checkpoint_every=10000)
                s = train.train(body, out, cfg, seed=seed)
                log = pd.read_csv(out / "loss.csv")
                window = log["similarity"].rolling(200).mean()
                reached = log["step"][window >= 0.999]
                model, _ = load_model(out / "model.pt")
                ev = train.evaluate(model, body, trials=4, grow_steps=60, regrow_steps=200, stability_steps=0,
                                    seed=seed, record_every=0)
                cuts = [np.mean(d["final"]) for d in ev["damage"].values()]
                rows.append({"iou": iou, "seed": seed, "last200_batch_sim": window.iloc[-1],
                             "step_0.999": int(reached.iloc[0]) if len(reached) else None,
                             "growth_sim": np.mean(ev["growth"]["final"]), "cuts_mean": np.mean(cuts),
                             "cuts_worst": np.min(cuts), "wall_s": s["train_wall_s"]})
                print(rows[-1], flush=True)
    df = pd.DataFrame(rows)
    cols = ["last200_batch_sim", "step_0.999", "growth_sim", "cuts_mean", "cuts_worst"]
    with pd.option_context("display.width", 200, "display.max_columns", 20):
        print(df.groupby("iou")[cols].agg(["mean", "std"]).round(4))


if __name__ == "__main__":
    main()
