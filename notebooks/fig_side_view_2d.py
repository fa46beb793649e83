# ---
# jupyter:
#   jupytext:
#     text_representation:
#       extension: .py
#       format_name: percent
# ---

# %% [markdown]
# # Beyond the paper: 2D walkers seen from the side
#
# The paper's 2D robots are 7x7 sheets lying flat on the floor of Voxelyze's 3D world
# (Fig. 3). Most 2D soft-robot work (EvoGym; the voxel-based soft robots of Medvet et al.)
# stands the body up in a vertical plane instead and lets it walk. `softregen.sim2d` is that
# world: the same 7x7 sheets, y as height, each voxel a square of damped springs between corner
# masses shared with its neighbours (EvoGym's model), the paper's materials and 40 Hz muscles,
# gravity in the plane and a floor with friction, on pymunk. The growth NCAs, the GA and the
# regeneration NCA are the package's own, unchanged: `softregen evolve --dim 2 --world side`.
#
# Panels: (a) best fitness over generations, feed forward against LSTM growth, mean over runs
# with a bootstrapped 95 % CI; (b) the best walker of each run, frames of its run and a GIF;
# (c) one walker regrowing after the left cut (an evolved regeneration NCA, `regen-evolve
# --world side`), with the distances walked by the original, damaged and regrown body.
#
# The world is that of issue 27: bodies stay solid (a corner of one voxel is pushed out of any
# voxel it is no corner of), only a body's largest face-joined piece walks (voxels joined to it
# by a corner only, or not at all, are removed before the run: `SideConfig.largest_piece_only`),
# and the step is an eighth of the old one, the finest of `bench/side_view_convergence.py`
# (at the coarser steps only 48-73 % of the random and evolved bodies that walk came within 10 %
# of their distance at it). The table of (b) shows whether each evolved walker keeps its
# distance at finer steps still: many do not (README, the side-view world), so the runs come
# in two fitness ladders. In both, every body is simulated once and the top 20 % of each
# generation again at finer steps, scored by the smallest distance: over dt and dt/2 in the
# `sidev2_*` runs, over dt, dt/2 and dt/4 in the `sider3_*` runs (the "_robust" figures and
# tables), which chaotic walkers cannot pass on luck at two steps.
#
# At `SCALE=cached` the runs are read from `data/evolution/side{v2,r3}_2d_*` and
# `data/regen_evolved/side{v2,r3}_*` (`make -f data.mk side-view side-view-robust
# side-view-robust-regen`; `data/MANIFEST.md` gives their
# scale, far below the paper's 2D settings of 300 x 500; the `side_2d_*` runs of issue 15, made
# in the world before, are not shown). Unfinished runs are shown only while none is finished.
# At `SCALE=tiny` toy runs with a very short simulated time are made in a scratch folder.

# %% tags=["parameters"]
from softregen import paper

SCALE = paper.scale()

# %%
import matplotlib.pyplot as plt
import numpy as np
import pandas as pd
from IPython.display import Image, display

from softregen import render, sim2d

NETWORKS = {"ff": "feed forward", "lstm": "recurrent (LSTM)"}
COLOURS = {"ff": "tab:blue", "lstm": "tab:red"}
TOY = dict(population=6, generations=3, sim_time=0.03, settle_time=0.01)

# The run sets, by the fitness ladder they evolved with (paper.SIDE_LADDERS); "" names the first
# set's figures and tables, "_robust" those of the runs scored over three steps.
if SCALE == "tiny":
    sets = {"tiny": paper.load_side_view(SCALE, name="fig_side_view_2d", networks=NETWORKS, **TOY)}
else:
    sets = {"sidev2": paper.load_side_view(SCALE)}
    try:
        sets["sider3"] = paper.load_side_view(SCALE, ladder="sider3")
    except paper.CacheError as e:  # not made yet: the figure shows the first ladder only
        print(e)
SUFFIX = {"tiny": "", "sidev2": "", "sider3": "_robust"}
LADDER = {"tiny": "toy runs", **{k: f"top 20 % scored {v[0]}" for k, v in paper.SIDE_LADDERS.items()}}
runs = sets.get("sidev2") or sets["tiny"]
pd.DataFrame([{"ladder": LADDER[k], "run": r.name, "network": r.config.network, "seed": r.seed,
               "population": r.config.population, "generations done": len(r.generations), "of": r.config.generations,
               "best fitness": r.best_fitness, "hours": None if r.wall_s is None else round(r.wall_s / 3600, 2)}
              for k, rs in sets.items() for r in rs])

# %% [markdown]
# ## (a) Fitness over generations: feed forward vs recurrent
# Best distance so far (voxel lengths along the floor in 0.25 s of walking), mean over runs
# with a bootstrapped 95 % CI, for each fitness ladder.

# %%
for key, rs in sets.items():
    display(paper.fitness_figure(rs, NETWORKS, COLOURS, "fig_side_view_2d_fitness" + SUFFIX[key],
                                 title=f"(a) side-view 2D fitness, mean and 95% CI ({LADDER[key]})"))

# %% [markdown]
# ## (b) The evolved walkers
# Each run's best-ever body (grown by its best genome), simulated again with its corners
# recorded: four moments after the settle time, and a GIF of the whole run
# (`figures/side_view/<run>.gif`, the same as `softregen simulate BODY --world side --gif`).
# The table gives each walker's evolved fitness beside its distance at the step dt it evolved
# with (the deterministic simulator repeats it), and at dt/2, dt/4 and dt/8: a walker keeps
# it, while a body that travels by the integrator's error does not, and a chaotic one wanders.

# %%
def side_config(run, **more):
    """The side-view settings the run's fitness used (toy runs shorten the simulated time)."""
    c = run.config
    return sim2d.SideConfig.side_2d(**{k: v for k, v in (("sim_time", c.sim_time), ("settle_time", c.settle_time))
                                       if v is not None}, **more)


def walkers_of(rs):
    """Each run's best walker simulated at its step (recorded, with a GIF) and at dt/2 to dt/8."""
    walkers, rows = {}, []
    for r in rs:
        body = paper.best_grown_body(r)
        cfg = side_config(r, record_every=80 if SCALE == "tiny" else 320)
        res = sim2d.simulate([body], cfg, workers=1)
        walkers[r.name] = (body, res.trajectory[0], cfg)
        gif = gif_dir / f"{r.name}.gif"
        if res.voxels[0]:
            render.side_view_gif(gif, res.trajectory[0], settle_time=cfg.settle_time, title=r.name,
                                 max_frames=8 if SCALE == "tiny" else 80)
        finer = {f"at dt/{int(1 / f)}": float(sim2d.simulate([body], side_config(r, dt_frac=cfg.dt_frac * f),
                                                              workers=1).distance[0])
                 for f in (0.5, 0.25, 0.125)}
        rows.append({"run": r.name, "network": NETWORKS[r.config.network], "seed": r.seed, "voxels": int(res.voxels[0]),
                     "evolved fitness": r.best_fitness, "at dt": float(res.distance[0]), **finer,
                     "gif": f"side_view/{gif.name}" if res.voxels[0] else ""})
    table = pd.DataFrame(rows)
    table.insert(table.columns.get_loc("gif"), "smallest, dt to dt/4", table[["at dt", "at dt/2", "at dt/4"]].min(axis=1))
    return walkers, table


def frames_figure(walkers, name, title):
    fig, axes = plt.subplots(len(walkers), 4, figsize=(11, 1.9 * len(walkers)), squeeze=False)
    for row, (run_name, (body, tr, cfg)) in zip(axes, walkers.items()):
        t = np.asarray(tr["t"])
        picks = np.clip(np.searchsorted(t, np.linspace(cfg.settle_time, t[-1], 4)), 0, len(t) - 1)
        x = tr["pos"][:, :, 0] if tr["pos"].shape[1] else np.zeros((len(t), 1))
        xlim = (float(x.min()) - 1.5, float(x.max()) + 1.5)
        top = float(tr["pos"][:, :, 1].max()) + 1.0 if tr["pos"].shape[1] else 2.0
        dist = render.side_travelled(t, tr["pos"], cfg.settle_time) if tr["pos"].shape[1] else np.zeros(len(t))
        for ax, f in zip(row, picks):
            render.side_frame(ax, tr["pos"][f], tr["quads"], tr["cell_type"], xlim=xlim, top=top,
                              caption=(f"{run_name}: " if f == picks[0] else "") + f"t = {t[f]:.2f} s, distance {dist[f]:.1f}")
    fig.legend(handles=render.legend_handles(), loc="lower center", ncol=4, fontsize=8, bbox_to_anchor=(0.5, -0.04),
               frameon=False)
    fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    paper.save_figure(fig, name)


gif_dir = paper.figures_dir() / "side_view"
gif_dir.mkdir(exist_ok=True)
walker_tables = {}
for key, rs in sets.items():
    walkers, table = walkers_of(rs)
    walker_tables[key] = table
    paper.save_table(table, "table_side_view_walkers" + SUFFIX[key])
    display(table)
    frames_figure(walkers, "fig_side_view_2d_walkers" + SUFFIX[key], f"(b) the best walker of each run ({LADDER[key]})")
    if key in ("tiny", "sidev2"):
        best = table.loc[table["at dt"].idxmax(), "run"]
        if (gif_dir / f"{best}.gif").exists():
            display(Image(filename=str(gif_dir / f"{best}.gif")))

# %% [markdown]
# ### Does the comparison depend on the step?
# Each walker's distance against the step it is simulated with (its run's step dt down to
# dt/8), and the two networks compared on each: the mean over runs with its bootstrapped 95 %
# CI, and the difference (feed forward minus LSTM) with its CI and Mann-Whitney U p-value. The
# last row scores each walker by the smallest of its distances at dt, dt/2 and dt/4, a distance
# it keeps whichever of the three steps it is simulated with. A walker whose distance wanders
# between steps with no trend is chaotic, not badly integrated (README, the side-view world):
# the comparison the integrator cannot decide is the one that holds on every row.

# %%
STEPS = {"at dt": 1, "at dt/2": 2, "at dt/4": 4, "at dt/8": 8}
fig, axes = plt.subplots(1, len(walker_tables), figsize=(5.5 * len(walker_tables), 3.4), squeeze=False, sharey=True)
for ax, (key, table) in zip(axes[0], walker_tables.items()):
    for _, w in table.iterrows():
        net = next(k for k, v in NETWORKS.items() if v == w["network"])
        ax.plot(list(STEPS.values()), [w[c] for c in STEPS], "o-", color=COLOURS[net], lw=1, ms=3, alpha=0.7)
    for net, label in NETWORKS.items():
        n = int((table["network"] == label).sum())
        ax.plot([], [], "o-", color=COLOURS[net], label=f"{label} ({n} run{'' if n == 1 else 's'})")
    ax.set_xscale("log", base=2)
    ax.set_xticks(list(STEPS.values()), [k[3:] for k in STEPS])
    ax.set_xlabel("step")
    ax.legend(fontsize=7)
    ax.set_title(f"(b) best walkers at finer steps ({LADDER[key]})", fontsize=9)
axes[0, 0].set_ylabel("distance (voxel lengths)")
paper.save_figure(fig, "fig_side_view_2d_steps")
for key, table in walker_tables.items():
    by_step = paper.compare_columns(table, NETWORKS, ["evolved fitness", *STEPS, "smallest, dt to dt/4"])
    paper.save_table(by_step, "table_side_view_steps" + SUFFIX[key])
    print(LADDER[key])
    display(by_step)

# %% [markdown]
# ## (c) Regrowth after a cut
# The left three columns of a walker are removed, and a second growth NCA, evolved by the GA
# to regrow the original (`regen-evolve`, the paper's section 4.1 on a 2D sheet), runs 10
# development steps from what is left. Similarity counts the cells of the 7x7 grid whose type
# matches the original; each body then walks in the side-view world. One walker per fitness
# ladder: the best feed-forward walker of a `sidev2` run and of a `sider3` run (the ladder over
# three steps, whose walkers keep their distance at finer steps).

# %%
if SCALE == "tiny":
    ff = next(r for r in runs if r.config.network == "ff")
    regen = paper.load_side_regen(SCALE, source=ff)
else:
    regen = paper.load_side_regen(SCALE)
rows = []
for name, run in regen.items():
    loc = run.locomotion
    fig, axes = plt.subplots(1, 3, figsize=(9, 2.6))
    for ax, (label, body, key) in zip(axes, (("original", run.target, "original"), ("after the left cut", run.damaged, "damaged"),
                                             ("regrown", run.regrown, "regrown"))):
        lattice = sim2d.build(body)
        render.side_frame(ax, lattice.position, lattice.quads, lattice.cell_type, xlim=(-0.5, 7.5), top=7.5,
                          caption=f"{label}: walks {loc[key]:.2f}")
    fig.suptitle(f"(c) {name}: {run.matches} of {run.grid_cells} cells regrown "
                 f"(similarity {run.similarity:.3f}), {len(run.history)} generations of {run.config.population}",
                 fontsize=10)
    fig.tight_layout()
    paper.save_figure(fig, "fig_side_view_2d_regrowth" + ("" if len(regen) == 1 else f"_{name}"))
    rows.append({"run": name, "network": run.config.network, "population": run.config.population,
                 "generations": len(run.history), "similarity": run.similarity, "original distance": loc["original"],
                 "damaged %": 100 * loc["damaged_ratio"], "regrown %": 100 * loc["regrown_ratio"]})
regrowth = pd.DataFrame(rows)
paper.save_table(regrowth, "table_side_view_regrowth")
regrowth
