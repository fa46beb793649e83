# ---
# jupyter:
#   jupytext:
#     text_representation:
#       extension: .py
#       format_name: percent
# ---

# %% [markdown]
# # The robots in motion: GIFs of locomotion and regrowth
#
# Animated GIFs for the README and for slides: the best evolved 2D and 3D robots walking
# (Figs. 3d and 4c as films), the three regeneration targets walking, and each target regrowing
# after its left side is cut (Fig. 8 as a film). Every frame is the body's skin
# (`render.surface_mesh`) in the paper's colours; the view follows the body over a checkerboard
# of one-voxel squares, and the caption gives the time and the distance travelled since the
# settle time, in voxel lengths.
#
# At `SCALE=cached` the evolved robots' trajectories are read from
# `data/evolution/<run>/best_trajectory.npz` (written by `softregen grow RUN --trajectory`); the
# targets are simulated here at the paper's 3D settings (a few seconds each) and regrown from the
# cached models in `data/regen/<body>/model.pt` with seed 0, as `softregen regrow` does. At
# `SCALE=tiny` a toy body is simulated for a few milliseconds and the toy regeneration model is
# regrown. For the same views to turn around in a browser, see `softregen view`.

# %% tags=["parameters"]
from softregen import paper

SCALE = paper.scale()

# %%
import time

import numpy as np
import pandas as pd
import torch
from IPython.display import Image, display

from softregen import evolve, render, train, view

torch.set_num_threads(1)  # the NCA's grids are tiny: one thread is fastest
out = paper.figures_dir()
EVOLVED = {"2d": "2d_ff_p300_g500_s0", "3d": "3d_ff_p100_g300_s0"}  # runs at the paper's scale
FRAMES = 6 if SCALE == "tiny" else 72  # locomotion frames per GIF (at 15 per second)
written = []


def gif(name, make):
    """Write figures/<name>.gif with ``make(path)``; note its size and time."""
    path = out / f"{name}.gif"
    t0 = time.perf_counter()
    make(path)
    written.append({"gif": path.name, "KB": round(path.stat().st_size / 1e3), "s": round(time.perf_counter() - t0, 1)})
    return path


# %% [markdown]
# ## The best evolved robots
# Left the 2D sheet (seen from above: it lies flat on the floor), right the 3D body of the
# paper-scale runs (`data/MANIFEST.md`: the 3D one is a chaotic hopper, see Fig. 4's robustness
# table).

# %%
if SCALE == "tiny":
    sheet = np.zeros((1, 5, 5), np.uint8)
    sheet[0, 1:4, 1:4] = [[3, 1, 4], [2, 1, 2], [4, 1, 3]]
    evolved = {"2d": evolve.simulate_trajectory(sheet, 2, record_every=10, sim_time=0.03, settle_time=0.01),
               "3d": evolve.simulate_trajectory(train.tiny_body(), 3, record_every=10, sim_time=0.02,
                                                settle_time=0.005)}
else:
    evolved = {}
    for dim, run in EVOLVED.items():
        path = paper.require(paper.data_dir() / "evolution" / run / "best_trajectory.npz",
                             f"make -f data.mk data/evolution/{run}/best_trajectory.npz")
        evolved[dim] = view.load_trajectory(path)
for dim, tr in evolved.items():
    path = gif(f"gif_locomotion_{dim}", lambda p, tr=tr, dim=dim: render.locomotion_gif(
        p, tr["morphology"], tr["pos"], tr["t"], settle_time=float(tr["settle_time"]), max_frames=FRAMES,
        elev=55.0 if dim == "2d" else 22.0, title=f"best {dim.upper()} robot"))
    display(Image(filename=str(path)))

# %% [markdown]
# ## The regeneration targets walking
# Each target body of `data/regen/` simulated for 0.55 s at the paper's 3D settings.

# %%
models = {name: run.model for name, run in paper.load_regen(SCALE).items()}  # name -> (NCA, payload)
sim = dict(sim_time=0.02, settle_time=0.005, record_every=10) if SCALE == "tiny" else dict(record_every=50)
for name, (model, payload) in models.items():
    tr = evolve.simulate_trajectory(payload["target"], 3, **sim)
    path = gif(f"gif_locomotion_{name}", lambda p, tr=tr, name=name: render.locomotion_gif(
        p, tr["morphology"], tr["pos"], tr["t"], settle_time=float(tr["settle_time"]), max_frames=FRAMES, title=name))
    display(Image(filename=str(path)))

# %% [markdown]
# ## Regrowth after a cut
# Each trained NCA grows its target from the seed (60 steps), the left three columns are cut
# away, and it regrows the body (200 steps); the caption gives the similarity to the target.

# %%
steps = dict(grow_steps=8, regrow_steps=8, every=2) if SCALE == "tiny" else dict(grow_steps=60, regrow_steps=200, every=6)
for name, (model, payload) in models.items():
    states, labels, _ = view.regrowth_history(model, payload["target"], "left", seed=0,
                                              cell=payload["seed_cell"], **steps)
    path = gif(f"gif_regrowth_{name}", lambda p, s=states, lab=labels: render.regrowth_gif(p, s, lab))
    display(Image(filename=str(path)))

# %%
pd.DataFrame(written)
