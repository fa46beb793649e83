# ---
# jupyter:
#   jupytext:
#     text_representation:
#       extension: .py
#       format_name: percent
# ---

# %% [markdown]
# # The paper's headline numbers beside ours
#
# Every number the paper reports for its experiment (run costs, the evolution runs' sizes,
# Tables 1-3 cell by cell, training steps and times, the claims of its text), each with where
# the paper prints it (`softregen.paper_values`: table or section, and the line of the paper's
# LaTeX source), next to ours and the scale ours ran at (read from the cached run folders'
# config and provenance, so the table follows the cache). Our bodies stand for the paper's
# Biped, Tripod and Multiped as `softregen.paper.regen_targets` matches them: the evolved
# targets of `data/morphologies/{biped,tripod,multiped}.json` once their runs are cached, until
# then the Voxelyze reference bodies walker-047, legged-025 and legged-038 by position only,
# which are neither the paper's bodies nor evolved, so their distances and ratios measure other
# robots. Our costs are wall times on the shared 2-core machine (`provenance.json`: cores, load
# from other work); the paper's are on its hardware (8 CPUs, 1 CPU core, a GTX 1650).
#
# At `SCALE=tiny` the toy runs of the other notebooks stand in, so every row's code runs.

# %% tags=["parameters"]
from softregen import paper

SCALE = paper.scale()

# %%
import numpy as np
import pandas as pd

from softregen import campaign, damage, damage_sweep, paper_values

NETWORKS = {"ff": "feed forward", "lstm": "recurrent"}
# The campaigns of Figs. 3b and 4b (softregen.campaign) and the network the paper found fitter;
# at SCALE=tiny one short toy run stands in for each.
CAMPAIGNS = {2: ("fig3b", "lstm"), 3: ("fig4b", "ff")}
toy = {2: dict(sim_time=0.03, settle_time=0.02), 3: dict(sim_time=0.01, settle_time=0.005)}
evolution = {dim: paper.load_campaign(name, SCALE, **(dict(name="table_paper_comparison", networks={"ff": "ff"},
                                                           seeds=(0,), population=4, generations=2, **toy[dim])
                                                      if SCALE == "tiny" else {}))
             for dim, (name, _) in CAMPAIGNS.items()}
regen = paper.load_regen(SCALE)
evolved = paper.load_evolved_regen(SCALE)

rows = []


def add(topic, target, quantity, ours, ours_text=None, body="", scale="", paper_target=None):
    """One row: the paper's value of (topic, paper_target or target, quantity) beside ours."""
    key = paper_target if paper_target is not None else target
    try:
        pv = paper_values.get(topic, key, quantity)
        paper_value, printed, where = pv.value, pv.printed, pv.where
    except KeyError:
        paper_value, printed, where = None, "", ""
    if ours_text is None:
        ours_text = "" if ours is None or (isinstance(ours, float) and np.isnan(ours)) else (
            f"{ours:.3g}" if isinstance(ours, float) else str(ours))
    rows.append({"topic": topic, "paper target": key or "", "quantity": quantity, "paper": printed,
                 "ours": ours_text, "our body / run": body, "our scale": scale, "where in the paper": where,
                 "paper value": paper_value if isinstance(paper_value, (int, float)) else None,
                 "our value": ours if isinstance(ours, (int, float, np.floating)) else None})


def hours(seconds):
    return None if seconds is None else seconds / 3600


def cores(prov):
    return (prov.get("machine") or {}).get("cpus")


# %% [markdown]
# ## Evolution of 2D and 3D robots (sections 3.1, 3.2; Figs. 3-4)
# The campaigns of the paper's design (`softregen.campaign`: Fig. 3b's 10 + 10 runs of 300 x 500
# in 2D, Fig. 4b's 24 + 24 rescored runs of 100 x 300 in 3D) stand beside the paper's runs: their
# settings, the runs finished so far, one run's compute, the best robot, each network's final
# mean best with its 95 % bootstrap CI, and feed forward against LSTM at the last generation,
# read against the paper's finding by the bootstrap CI of the difference ("not resolved" below
# five finished runs a side). Unfinished runs are counted, and left out of the means. A run's
# hours are its generations' compute on one core (`campaign.compute_walls`: pauses left out).

# %%
for dim, (name, better) in CAMPAIGNS.items():
    topic = f"evolution-{dim}d"
    camp = campaign.campaign(name)
    runs = evolution[dim]
    cfg = runs[0].config
    design = f"campaign {name}"
    scale = f"{cfg.population} x {cfg.generations} (population x generations) per run"
    add(topic, "", "population", cfg.population, body=design, scale=scale)
    add(topic, "", "generations", cfg.generations, body=design, scale=scale)
    add(topic, "", "mutation sigma" if dim == 2 else "truncation",
        cfg.sigma if dim == 2 else cfg.truncation / cfg.population, body=design, scale=scale)
    by_net = {net: [r for r in runs if r.config.network == net] for net in NETWORKS}
    done = {net: [r for r in rs if r.finished] for net, rs in by_net.items()}
    add(topic, "", "runs per network", min(len(d) for d in done.values()),
        "; ".join(f"{NETWORKS[net]} {len(done[net])} finished"
                  + (f" + {len(rs) - len(done[net])} unfinished" if len(rs) > len(done[net]) else "")
                  + f" of {camp.runs_per_network}" for net, rs in by_net.items()),
        body=design, scale=scale)
    hours_of = {net: [float(campaign.compute_walls(r.generations["wall_s"]).sum()) / 3600 for r in d]
                for net, d in done.items() if d}
    if hours_of:
        every_h = [h for hs in hours_of.values() for h in hs]
        add(topic, "", "hours per run", float(np.median(every_h)),
            "; ".join(f"{NETWORKS[net]} median {np.median(hs):.2f} h ({min(hs):.2f}-{max(hs):.2f})"
                      for net, hs in hours_of.items()) + " of generation compute on one core, on the machines of the sessions that ran them",
            body=f"{len(every_h)} finished runs of {design}", scale=scale)
    best = max(runs, key=lambda r: r.best_fitness)
    add(topic, "", "best fitness reached", best.best_fitness, body=best.name,
        scale=f"the best of {len(runs)} runs; {best.config.network}, seed {best.seed}, "
              f"{len(best.generations)} of {best.config.generations} generations; best in generation {best.best_generation}")
    for net, curve in paper.fitness_by_network([r for d in done.values() for r in d], NETWORKS).items():
        last = curve.iloc[-1]
        add(topic, "", f"best fitness reached, mean of {NETWORKS[net]} runs", float(last["mean"]),
            f"{last['mean']:.3g} [{last['low']:.3g}, {last['high']:.3g}]",
            body=f"{int(last['runs'])} finished runs of {design}", scale=f"generation {len(curve) - 1}, 95 % bootstrap CI")
    c = paper.compare_networks(runs, NETWORKS, paper_better=better, paper_runs=camp.runs_per_network)
    text = (f"{c['reading']}: no finished runs on both sides yet" if c["difference"] is None else
            f"{c['reading']}: {c['difference']:.3g} [{c['low']:.3g}, {c['high']:.3g}], Mann-Whitney p = {c['p_mwu']:.2g}")
    add(topic, "", "feed forward minus LSTM, last generation", c["difference"], text,
        body=f"{design}: {c['runs']} finished runs (of {camp.runs_per_network} + {camp.runs_per_network})",
        scale=f"{scale}, 95 % bootstrap CI")
# Each run's best robot, finished or not, is listed once in Fig. 4d's table
# (`figures/fig4d_best_robots_3d.md`, from `fig_evolution_3d`) rather than repeated here.

# %% [markdown]
# ## Evolutionary regeneration (section 4.1, Table 1)

# %%
for name, r in evolved.items():
    p, cfg, loc = r.paper, r.config, r.locomotion
    scale = f"{cfg.population} x {len(r.generations)} (population x generations), {cfg.network}"
    add("regen-evolve", "", "population", cfg.population, body=name, scale=scale, paper_target="")
    add("regen-evolve", "", "generations", len(r.generations), body=name, scale=scale, paper_target="")
    prov = r.provenance
    h = hours(prov.get("generation_s_total") or prov.get("wall_s"))
    add("regen-evolve", p, "hours", h, None if h is None else f"{h:.2f} h of generation compute on "
        f"{cores(prov)} shared cores", body=name, scale=scale, paper_target=p)
    add("table1", p, "network", NETWORKS[cfg.network], body=name, scale=scale, paper_target=p)
    add("table1", p, "similarity", r.similarity, f"{100 * r.similarity:.1f}% ({r.matches}/{r.grid_cells})",
        body=name, scale=scale, paper_target=p)
    for q, key in (("original distance", "original"), ("damaged distance", "damaged"),
                   ("regrown distance", "regrown")):
        add("table1", p, q, loc[key], body=name, scale="SimConfig.paper_3d(): 0.55 s, 0.05 s settle", paper_target=p)
    for q in ("damaged", "regrown"):
        v = loc[f"{q}_ratio"]
        add("table1", p, q, v, f"{100 * v:.1f}%", body=name, scale="distance / original", paper_target=p)

# Both network types were evolved for every target; the paper found the better one to be the
# network the target's locomotion evolved with (`Target.locomotion_network`: feed forward for
# all of ours so far, as the targets come from feed-forward evolution runs).
every = paper.load_evolved_regen(SCALE, locomotion=False, every_network=True)
loco = {t.name: t.locomotion_network for t in paper.evolved_targets()}
by_target = {}
for name, r in every.items():
    by_target.setdefault(paper.target_of(name), []).append(r)
parts, agree, compared = [], 0, 0
for target, rs in by_target.items():
    cells = {r.config.network: (float(r.history["best"].max()) if len(r.history) else None, r) for r in rs}
    walks = f" (walks by {NETWORKS[loco[target]]})" if loco.get(target) else ""
    parts.append(f"{target}{walks}: " + ", ".join(
        f"{NETWORKS[n]} {c:.0f}" + ("" if r.finished else f" ({len(r.history)} of {r.config.generations} gen.)")
        for n, (c, r) in cells.items() if c is not None))
    if loco.get(target) and len(cells) == 2 and all(r.finished for _, r in cells.values()):
        compared += 1
        agree += max(cells, key=lambda n: cells[n][0]) == loco[target]
add("regen-evolve", "", "better network is the locomotion network's", agree,
    f"{agree} of {compared} targets with both runs finished; " + "; ".join(parts),
    body="all targets", scale="best matched cells of 729", paper_target="")

# %% [markdown]
# ## Differentiable regeneration (section 4.2, Tables 2-3)

# %%
add("train-regen", "", "step budget", None, "; ".join(f"{n} {r.config['config']['steps']}" for n, r in regen.items()),
    body="all", scale="train-regen --steps (stopped earlier by --stop-similarity)", paper_target="")
for name, r in regen.items():
    p, s, ev = r.paper, r.summary, r.eval
    scale = f"{s['steps']} of {r.config['config']['steps']} steps ({s['stop']}), 1 CPU thread"
    add("train-regen", p, "training steps", s["steps"], body=name, scale=scale, paper_target=p)
    add("train-regen", p, "training minutes", s["train_wall_s"] / 60,
        f"{s['train_wall_s'] / 60:.2f} min ({s['it_per_s']:.1f} it/s, CPU)", body=name, scale=scale, paper_target=p)
    add("regrow", "", "growth steps", ev["grow_steps"], body=name, scale=f"{ev['trials']} trials", paper_target="")
    add("regrow", "", "growth similarity", float(np.mean(ev["growth"]["final"])),
        f"{100 * np.mean(ev['growth']['final']):.2f}% (exact in "
        f"{sum(x is not None for x in ev['growth']['first_exact_step'])}/{ev['trials']} trials)",
        body=name, scale=f"{ev['trials']} trials", paper_target="")
    add("regrow", p, "regrowth steps", ev["regrow_steps"], body=name, scale="", paper_target=p)
    for cut in damage.CUTS:
        v = float(np.mean(ev["damage"][cut]["final"]))
        add("table3", p, cut, v, f"{100 * v:.1f}%", body=name,
            scale=f"mean of {ev['trials']} trials, {ev['regrow_steps']} steps", paper_target=p)
    loc = r.locomotion
    for cut in damage.CUTS:
        for which in ("damaged", "regrown"):
            v = loc[cut][f"{which}_ratio"] if loc else None
            add("table2", p, f"{cut} {which}", v, "" if v is None else f"{100 * v:.1f}%", body=name,
                scale="trial 0's bodies, distance / original", paper_target=p)

# %% [markdown]
# ## The claims of the text

# %%
cut_means = [float(np.mean(r.eval["damage"][c]["final"])) for r in regen.values() for c in damage.CUTS]
add("regrow", "", "lowest similarity after a cut", min(cut_means), f"{100 * min(cut_means):.1f}%",
    body="all bodies, all cuts", scale="mean over trials", paper_target="")
ratios = [r.locomotion[c]["regrown_ratio"] for r in regen.values() if r.locomotion for c in damage.CUTS]
ratios = [x for x in ratios if x is not None]
if ratios:
    add("regrow", "", "regrown locomotion", min(ratios),
        f"lowest {100 * min(ratios):.0f}%; {sum(x > 0.8 for x in ratios)} of {len(ratios)} cuts above 80%",
        body="all bodies, all cuts", scale="distance / original", paper_target="")
further = [(n, ev.locomotion["regrown"], diff.locomotion["left"]["regrown"])
           for n, ev, diff in paper.regen_pairs(regen, evolved, by_paper=SCALE == "tiny") if diff.locomotion]
if further:
    add("regrow", "", "Fig. 9: differentiable-regrown travels further than evolution-regrown", None,
        f"{sum(d > e for _, e, d in further)} of {len(further)} "
        f"({', '.join(f'{n}: {d:.2f} vs {e:.2f}' for n, e, d in further)})",
        body="left cut", scale="voxel lengths", paper_target="")

# %% [markdown]
# ## Damage beyond the seven of the paper (issue 28, `fig_damage_sweeps`)
#
# The paper claims recovery from "severe" and "extreme" damage but tests six cuts and a radius-3
# sphere. Our sweeps remove a growing share of each body (random voxels, one connected chunk, a
# sphere on the body) and regrow it by both methods: the row gives, per target and method, the
# largest share removed (0.1 steps, up to the first failure) at which the median of 20 trials
# still regrows to >= 99 %, per damage kind, and the mean similarity after the repeated damage.
# The cached sweeps agree with the paper's claim for the differentiable NCA, and go beyond it:
# its median trial regrows to >= 99 % with 80-90 % of each body removed and stays at 98.8-99.6 %
# after ten rounds of sphere damage; the evolved NCA (the left cut only) reaches 99 % at no
# fraction and falls to 54-69 % after ten rounds (`fig_damage_sweeps`).

# %%
sweeps = paper.load_damage_sweeps(SCALE)
add("damage-sweep", "", "severe damage", None, "measured below, per target and method", paper_target="")
for name, s in sweeps.items():
    tab = damage_sweep.table(s["trials"])
    rep = damage_sweep.repeat_final(s["repeat"]).set_index("method")
    spec = s["summary"]["provenance"]["config"]["repeat"]
    for method, g in tab.groupby("method", sort=False):
        least = min(s["summary"]["provenance"]["config"]["fractions"])
        text = ", ".join(f"{k} {v:g}" if v else f"{k} < {least:g}" for k, v in zip(g["kind"], g["largest_regrown"]))
        add("damage-sweep", "", f"largest share removed, median regrown >= 99 % ({method})",
            float(g["largest_regrown"].min()), text, body=name, scale="20 trials per point, 0.1 steps",
            paper_target="")
        add("damage-sweep", "", f"similarity after {spec} ({method})", rep.loc[method, "mean_similarity"],
            f"{100 * rep.loc[method, 'mean_similarity']:.1f}%", body=name, scale="mean of 20 trials",
            paper_target="")

# In the paper's order of topics; within a topic, the targets in the order they were added.
ORDER = ("evolution-2d", "evolution-3d", "regen-evolve", "table1", "train-regen", "regrow", "table2", "table3",
         "damage-sweep")
table = pd.DataFrame(rows)
table = table.sort_values("topic", key=lambda c: c.map(ORDER.index), kind="stable").reset_index(drop=True)
paper.save_table(table, "table_paper_comparison")
table
