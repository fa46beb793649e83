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
# of each cut as a percentage of the original's. The bodies are those of the cached
# evaluation's first trial (`data/regen/<body>/eval.json`, written by
# `softregen regrow MODEL --damage all --locomotion`). At `SCALE=tiny` the toy bodies are
# simulated for a short time, when the simulator is available.
#
# Beside each of our cells, the paper's for the target the body stands for ("(paper)" columns:
# Table 2 of the paper; the original distances are its Table 1's, which section 4.2.2 says Table
# 2 shares). The matching of our bodies to the paper's Biped, Tripod and Multiped is
# `softregen.paper.regen_targets` (the evolved targets of
# `data/morphologies/{biped,tripod,multiped}.json` once their runs are cached, until then the
# reference bodies by position only).

# %% tags=["parameters"]
from softregen import paper

SCALE = paper.scale()

# %%
import numpy as np
import pandas as pd

from softregen import damage, metrics, paper_values

runs = paper.load_regen(SCALE)
locomotion = {name: r.locomotion for name, r in runs.items()}

# %%
if SCALE == "tiny" and metrics.sim_available():
    from softregen.sim import SimConfig

    cfg = SimConfig.paper_3d(sim_time=0.06, settle_time=0.01)
    for name, r in runs.items():
        kinds = list(r.eval["damage"])
        bodies = [r.target] + [r.body(k, e) for k in kinds for e in ("damaged", "regrown")]
        d = metrics.distances(bodies, cfg)
        locomotion[name] = {"original": d[0], **{
            k: {"damaged_ratio": d[1 + 2 * i] / d[0] if d[0] else None,
                "regrown_ratio": d[2 + 2 * i] / d[0] if d[0] else None} for i, k in enumerate(kinds)}}

rows = []
for name, r in runs.items():
    loc = locomotion[name]
    pv = lambda q, topic="table2": 100 * paper_values.value(topic, r.paper, q, np.nan)  # noqa: E731
    row = {"body": name, "paper target": r.paper or "",
           "original distance": loc["original"] if loc else np.nan,
           "original distance (paper)": pv("original distance", "table1") / 100}
    for cut in damage.CUTS:
        for which in ("damaged", "regrown"):
            ratio = loc[cut][f"{which}_ratio"] if loc else None
            row[f"{cut} {which}"] = np.nan if ratio is None else 100 * ratio
            row[f"{cut} {which} (paper)"] = pv(f"{cut} {which}")
    rows.append(row)
table = pd.DataFrame(rows)
if table[[c for c in table if c.endswith(("damaged", "regrown"))]].isna().all().all():
    print("no locomotion results: the simulator was not available when the evaluation ran")
paper.save_table(table, "table_locomotion_recovery", floatfmt=".1f")
table
