# ---
# jupyter:
#   jupytext:
#     text_representation:
#       extension: .py
#       format_name: percent
# ---

# %% [markdown]
# # Cell types and a morphology
#
# The paper's four voxel materials (section 2.1) in their colours, and a robot body drawn
# from a cached morphology. The morphology comes from `data/morphologies/`, which holds
# bodies in Voxelyze's `.vxa` format (open them in VoxCad).

# %% tags=["parameters"]
from softregen import paper

SCALE = paper.scale()

# %%
import matplotlib.pyplot as plt
import numpy as np
import pandas as pd

from softregen import materials, morphology, render

# %% [markdown]
# ## The materials

# %%
table = pd.DataFrame([
    {"id": m.id, "cell type": m.label, "E (Pa)": m.youngs_modulus, "CTE": m.cte,
     "density (kg/m3)": m.density, "Poisson": m.poisson_ratio,
     "mu static": m.static_friction, "mu kinetic": m.kinetic_friction}
    for m in materials.CELL_TYPES[1:]
])
paper.save_table(table, "table_cell_types")
table

# %% [markdown]
# ## A morphology
# At cached scale the body is read from `data/morphologies/walker.vxa` (the best-moving Voxelyze reference body); at tiny scale a
# small body is written and read back, exercising the same `.vxa` round trip.

# %%
if SCALE == "tiny":
    body = np.zeros((3, 5, 5), np.uint8)
    body[0, :, 0] = body[0, :, 4] = 3
    body[1, :, :] = 1
    body[2, 2, 1:4] = 2
    path = morphology.write_vxa(body, paper.scratch_dir("cell_types") / "body.vxa")
else:
    path = paper.require(paper.data_dir() / "morphologies" / "walker.vxa",
                         "make -f data.mk data/morphologies/walker.vxa")
m = morphology.read_vxa(path)
print(path, m.shape, morphology.counts(m))

# %%
fig = plt.figure(figsize=(8, 3.2))
ax = fig.add_subplot(1, 2, 1, projection="3d")
render.voxels(ax, m, title=f"{path.stem}: {morphology.num_voxels(m)} voxels")
ax2 = fig.add_subplot(1, 2, 2)
ax2.axis("off")
ax2.legend(handles=render.legend_handles(), loc="center", frameon=False)
paper.save_figure(fig, "fig_cell_types")
