# ---
# jupyter:
#   jupytext:
#     text_representation:
#       extension: .py
#       format_name: percent
# ---

# %% [markdown]
# # The regeneration targets: three evolved robots that walk well and differ in shape (paper section 4)
#
# The paper regrows a Biped, a Tripod and a Multiped, "three morphologies from the previous
# experiments, which are able to locomote well and are as diverse as possible". Here they are
# picked from the 3D evolution runs by the rule of `softregen.targets` (printed below):
#
# - **not luck**: every candidate (the best distinct bodies of each run, and the fittest of its
#   last generation) is simulated at the paper's settings with five time-step fractions, and its
#   robust distance is the median of the five (3D distance is chaotic: `bench/fitness_chaos.py`);
# - **walks well**: robust distance at least 20 voxel lengths (the best bodies of Voxelyze's
#   random reference sets travel about 15), one connected piece;
# - **every cut bites**: each of the six cuts of the regeneration tables (the outer three layers
#   of the 7x7x7 grid on one side) removes part of the body and leaves part of it, so that the
#   damage of Tables 1-3 is damage, and something is left to regrow from;
# - **shape**: the number of feet, the face-connected patches of the lowest layer (biped 2,
#   tripod 3, multiped 4 or more).
#
# At `SCALE=cached` the targets are `data/morphologies/{biped,tripod,multiped}.json` and
# their candidates `data/morphologies/targets_candidates.csv` (`make -f data.mk paper-targets`,
# after the robust evolution runs of `paper-evolution`). While those are not picked yet, the
# rule is applied to the Voxelyze reference bodies that stand in for the targets in the
# regeneration notebooks (about a minute: three bodies at five fractions). At `SCALE=tiny` it is
# applied to a toy evolution run.

# %% tags=["parameters"]
from softregen import paper

SCALE = paper.scale()

# %%
import matplotlib.pyplot as plt
import numpy as np
import pandas as pd

from softregen import morphology, render, targets

print("rule:", targets.RULE.format(fractions=list(targets.ROBUST_DT_FRAC), min_distance=targets.MIN_DISTANCE))
picked = paper.evolved_targets() if SCALE == "cached" else ()
if SCALE == "tiny":
    toy = dict(population=6, generations=3, sim_time=0.03, settle_time=0.01, empty_fitness=-20.0,
               fitness_ensemble=3, fitness_rescore=0.2)
    runs = paper.toy_evolution_runs("targets_tiny", 3, ["ff"], seeds=(0,), **toy)
    cands = targets.candidates_from_runs(runs, per_run=4, final=4, sim_time=0.03, settle_time=0.01)
    table = targets.candidates_table(cands, min_distance=-np.inf)
    table.insert(0, "name", [f"candidate {k}" for k in range(len(cands))])
    bodies = dict(zip(table["name"], (c.morphology for c in cands)))
    source = "a toy evolution run (6 x 3, 0.03 s simulations; no distance bar)"
elif picked:
    table = pd.read_csv(paper.require(paper.data_dir() / "morphologies" / "targets_candidates.csv",
                                      "make -f data.mk paper-targets"))
    bodies = {t.paper: morphology.load(paper.data_dir() / "morphologies" / f"{t.name}.vxa") for t in picked}
    source = f"{len(table)} candidates from {table['run'].nunique()} evolution runs"
else:
    stand_ins = paper.load_regen(SCALE)  # the reference bodies the regeneration notebooks use meanwhile
    ms = [run.target for run in stand_ins.values()]
    dist = targets.robust_distances(ms)
    cands = [targets.Candidate(m, tuple(d), run=name) for m, d, name in zip(ms, dist, stand_ins)]
    table = targets.candidates_table(cands)
    table.insert(0, "name", list(stand_ins))
    bodies = dict(zip(table["name"], ms))
    source = ("no targets picked yet (make -f data.mk paper-targets): the rule applied to the Voxelyze "
              "reference bodies that stand in for them")
print(source)
if not picked:  # the rule's pick among these candidates, or why it picks none
    bar = -np.inf if SCALE == "tiny" else targets.MIN_DISTANCE
    try:
        chosen = {id(c.morphology): cls for cls, c in targets.pick(cands, bar)}
        table["picked as"] = [chosen.get(id(c.morphology), "") for c in cands]
        cols_pick = ["picked as"]
    except ValueError as e:
        print("the rule picks no targets here:", e)
        cols_pick = []
else:
    cols_pick = []
if "eligible" not in table:  # a candidates file written before the cut rule: apply it to the table's bodies
    table["cuts_bite"] = [targets.cuts_bite(m) for m in bodies.values()] if len(bodies) == len(table) else np.nan
missing = [t for t in paper.PAPER_TARGETS if picked and t not in {p.paper for p in picked}]
if missing:
    print(f"not picked yet: {', '.join(missing)} (no eligible body with a number of feet not yet taken; "
          "data.mk adds candidates from another run)")
cols = ["run", "generation", "voxels", "feet", "class", "robust_distance", "distance_min", "distance_max",
        "walks_well", "cuts_bite"]
table.sort_values("robust_distance", ascending=False)[[c for c in cols if c in table] + cols_pick].round(2)

# %% [markdown]
# ## The rescored evolution runs
# The paper-scale 3D runs the targets come from (`--fitness-rescore 0.2`: the top 20 % of each
# generation re-simulated at two more time-step fractions and selected on the median), with
# the top single-run fitness beside the selected one: the gap is what a lucky run would have
# been worth. A run still going shows the generations done so far.

# %%
robust = [paper.load_evolution_run(p) for p in runs] if SCALE == "tiny" else paper.load_robust_runs()
if robust:
    # four panels a row, so the campaign's 24 + 24 runs stay legible
    fig, axes = paper.panel_grid(len(robust), 4, (4.4, 3.0))
    for ax, run in zip(axes.flat, robust):
        paper.plot_rescored_fitness(ax, run)
    fig.tight_layout()
    paper.save_figure(fig, "fig_targets_runs")
    plt.show()
else:
    print("no rescored runs yet: make -f data.mk paper-evolution")

# %% [markdown]
# ## Robust distance against the number of feet
# Each candidate's median distance over the five time-step fractions, with its range; the
# dashed line is the rule's 20 voxel lengths; hollow markers: bodies some cut misses or removes
# whole (not eligible).

# %%
fig, ax = plt.subplots(figsize=(6.5, 3.6))
jitter = np.random.default_rng(0).uniform(-0.15, 0.15, len(table))
x = table["feet"].to_numpy() + jitter
y = table["robust_distance"].to_numpy()
err = np.stack([y - table["distance_min"].to_numpy(), table["distance_max"].to_numpy() - y])
bites = table["cuts_bite"].fillna(True).astype(bool).to_numpy() if "cuts_bite" in table else np.ones(len(table), bool)
for k, run_name in enumerate(sorted(table["run"].unique())):
    on = (table["run"] == run_name).to_numpy()
    for ok in (True, False):
        sel = on & (bites == ok)
        if sel.any():
            ax.errorbar(x[sel], y[sel], yerr=err[:, sel], fmt="o", ms=4, capsize=2, lw=0.8, color=f"C{k}",
                        mfc=None if ok else "none", label=run_name + ("" if ok else ": a cut misses or takes all"))
ax.axhline(targets.MIN_DISTANCE, ls="--", color="0.4", lw=1)
ax.set_xlabel("feet (patches of the lowest layer)")
ax.set_ylabel("robust distance (voxel lengths)")
ax.set_xticks(range(0, int(table["feet"].max()) + 2))
ax.legend(fontsize=7, loc="best")
ax.set_title(source if len(source) < 70 else "the rule applied to the candidates", fontsize=9)
fig.tight_layout()
paper.save_figure(fig, "fig_targets_candidates")
plt.show()

# %% [markdown]
# ## The bodies
# At `SCALE=cached` with targets picked: the three targets in the paper's order, each with its
# run, generation, voxels, feet and robust distance (from its record, `<slot>.json`).

# %%
if picked:
    infos = {t.paper: t.info for t in picked}
    titles = {k: (f"{k} ({i['class']}, {i['feet']} feet)\n{i['run']} gen {i['generation']}, {i['voxels']} voxels\n"
                  f"robust {i['robust_distance']:.1f} ({i['distance_min']:.1f}-{i['distance_max']:.1f}), "
                  f"evolved {i['evolved_fitness']:.1f}") for k, i in infos.items()}
    summary = pd.DataFrame([{"target": k, **{c: i[c] for c in ("run", "generation", "class", "feet", "voxels",
                                                                  "evolved_fitness", "robust_distance",
                                                                  "distance_min", "distance_max")}}
                            for k, i in infos.items()])
else:
    rows = table.set_index("name")
    titles = {k: f"{k}\n{rows.loc[k, 'feet']} feet, {rows.loc[k, 'voxels']} voxels\n"
                 f"robust {rows.loc[k, 'robust_distance']:.1f} ({rows.loc[k, 'distance_min']:.1f}-"
                 f"{rows.loc[k, 'distance_max']:.1f})" for k in bodies}
    summary = table[["name"] + cols + cols_pick]
shown = list(bodies)[:6]
fig = plt.figure(figsize=(4.2 * len(shown), 4.2))
for k, name in enumerate(shown):
    ax = fig.add_subplot(1, len(shown), k + 1, projection="3d")
    render.voxels(ax, bodies[name], title=titles[name])
fig.tight_layout()
paper.save_figure(fig, "fig_targets")
paper.save_table(summary, "fig_targets")
summary.round(2)
