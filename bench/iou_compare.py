"""Which IoU term trains the regeneration NCA better: the reference's argmax IoU (no gradient)
or a differentiable soft IoU? (paper section 4.2 loss; softregen.train.per_sample_loss)

Small-scale comparison: the toy configuration (TrainConfig.tiny: pool 8, batch 4, T ~ U[6, 8],
widths 16-16) on the 5x5x5 toy body, several seeds per variant; reports the mean loss of the
last 50 steps and the similarity after growth (8 steps) and after a left and a top cut (8 steps).

    .venv/bin/python bench/iou_compare.py [--steps 300] [--seeds 4] [--lr 2e-3]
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
    args = ap.parse_args()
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


if __name__ == "__main__":
    main()
