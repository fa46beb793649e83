# ---
# jupyter:
#   jupytext:
#     text_representation:
#       extension: .py
#       format_name: percent
# ---

# %% [markdown]
# # Locomotion recovery after damage (paper Table 2)
#
# Distance travelled (voxel lengths, `softregen.sim.simulate` at `SimConfig.paper_3d()`:
# 0.55 s with 0.05 s settle) by the original body, and by the damaged and the regrown bodies
# of each cut as a fraction of the original's. The bodies are those of the cached
# evaluation's first trial (`data/regen/<body>/eval.json`, written by
# `softregen regrow MODEL --damage all --locomotion`). At `SCALE=tiny` the toy bodies are
# simulated for a short time, when the simulator is available.

# %% tags=["parameters"]
from softregen import paper

SCALE = paper.scale()

# %%
import numpy as np
import pandas as pd

from softregen import damage, metrics

runs = paper.regen_runs(SCALE)
evals = paper.read_regen(runs, "eval.json")

# %%
if SCALE == "tiny" and metrics.sim_available():
    from softregen.sim import SimConfig

    cfg = SimConfig.paper_3d(sim_time=0.06, settle_time=0.01)
    for name, ev in evals.items():
        target = np.array(ev["damage"]["left"]["regrown_example"], np.uint8)  # any body will do here
        kinds = list(ev["damage"])
        bodies = [target] + [np.array(ev["damage"][k][e], np.uint8) for k in kinds
                             for e in ("damaged_example", "regrown_example")]
        d = metrics.distances(bodies, cfg)
        ev["locomotion"] = {"original": d[0], **{
            k: {"damaged_ratio": d[1 + 2 * i] / d[0] if d[0] else None,
                "regrown_ratio": d[2 + 2 * i] / d[0] if d[0] else None} for i, k in enumerate(kinds)}}

rows = []
for name, ev in evals.items():
    loc = ev.get("locomotion")
    row = {"body": name, "original distance": loc["original"] if loc else np.nan}
    for cut in damage.CUTS:
        for which in ("damaged", "regrown"):
            r = loc[cut][f"{which}_ratio"] if loc else None
            row[f"{cut} {which}"] = np.nan if r is None else 100 * r
    rows.append(row)
table = pd.DataFrame(rows)
if table.drop(columns="body").isna().all().all():
    print("no locomotion results: the simulator was not available when the evaluation ran")
paper.save_table(table, "table_locomotion_recovery", floatfmt=".1f")
table
