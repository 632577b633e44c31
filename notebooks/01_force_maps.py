# ---
# jupyter:
#   jupytext:
#     formats: py:percent
#   kernelspec:
#     display_name: Python 3 (ipykernel)
#     language: python
#     name: python3
# ---

# %% [markdown]
# # 1 · Force maps and the zone table (paper Table I)
#
# For each object of the sweep: the admissible lateral force per zone — the median of the force map
# over the zone's cells, with its minimum and maximum (DESIGN §3) — beside the paper's Table I,
# one sentence per difference and its cause; then the thickness and force maps (height × angle)
# and the force stage's own picture of the coloured mesh.
#
# Run with `python -m stages.report render SWEEP_DIR` (papermill sets `SWEEP_DIR`).

# %% tags=["parameters"]
SWEEP_DIR = "multirun/report"

# %%
from stages import report  # first: it pins numpy's CPU code path (stages/__init__.py)
import matplotlib.pyplot as plt
import numpy as np
from IPython.display import Image, display
from matplotlib.colors import LogNorm

summary = report.sweep_summary(SWEEP_DIR)
print(f"{len(summary)} run records in {SWEEP_DIR}")

# %% [markdown]
# ## Table I — admissible lateral force per zone [N]
#
# `ours_n` is the zone median (`min_n`..`max_n` its range), `paper_n` the paper's value,
# `thickness_mm` the median measured wall thickness over the zone's cells.

# %%
table, notes = report.table_i(summary)
report.print_table(table, notes, "Table I — admissible lateral force per zone [N], ours beside the paper's")

# %% [markdown]
# ## Heat maps: thickness T and admissible force F over (angle, height)
#
# Horizontal lines mark the zone extents of conf/object (labels only aggregate, DESIGN §4).

# %%
maps = report.one_per_object(summary, "forcemap.f_max_n")
for obj, row in maps.items():
    npz = report.artifact(row, "forcemap", "forcemap.npz")
    zones = (report.read_json(row, "forcemap", "zones.json") or {}).get("zones", {})
    with np.load(npz) as data:
        height_mm, angle_deg = data["height_m"] * 1e3, np.degrees(data["angle_rad"])
        thickness_mm, force_n = data["thickness_m"] * 1e3, data["force_n"]
    fig, axes = plt.subplots(1, 2, figsize=(11, 3.6), constrained_layout=True)
    t_plot = axes[0].pcolormesh(angle_deg, height_mm, thickness_mm, shading="nearest", cmap="viridis")
    fig.colorbar(t_plot, ax=axes[0], label="thickness T [mm]")
    positive = force_n[force_n > 0]
    f_plot = axes[1].pcolormesh(angle_deg, height_mm, force_n, shading="nearest", cmap="RdYlBu",
                                norm=LogNorm(vmin=positive.min(), vmax=positive.max()))
    fig.colorbar(f_plot, ax=axes[1], label="admissible force F [N] (log)")
    for ax, title in zip(axes, ("wall thickness along the normal", "admissible lateral force")):
        for label, zone in zones.items():
            for z in (zone["z_min_m"], zone["z_max_m"]):
                ax.axhline(z * 1e3, color="k", lw=0.6, ls="--")
            ax.text(2, 0.5e3 * (zone["z_min_m"] + zone["z_max_m"]), label, fontsize=8,
                    va="center", bbox={"fc": "w", "alpha": 0.7, "lw": 0})
        ax.set(xlabel="angle [deg]", ylabel="height [mm]", title=f"{obj}: {title}")
    plt.show()
    picture = report.artifact(row, "forcemap", "forcemap.png")
    if picture is not None:
        display(Image(filename=str(picture), width=900))

# %% [markdown]
# ## Force profile along the height (angular median)

# %%
fig, ax = plt.subplots(figsize=(7, 4))
for obj, row in maps.items():
    with np.load(report.artifact(row, "forcemap", "forcemap.npz")) as data:
        ax.semilogx(np.median(data["force_n"], axis=1), data["height_m"] * 1e3, label=obj)
ax.set(xlabel="admissible force, angular median [N]", ylabel="height [mm]",
       title="force along the object's axis")
ax.legend()
plt.show()
