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
# # 2 · Grasp selection: baseline against ours (paper Table II)
#
# Baseline = the highest utility U (no force-map information); ours = the highest S_F among the
# top M by U. Zone and F*_min come from the select stage; margin, violations and success from
# executing both picks under the same force-map-blind controller (`grip.condition=nominal`).
# Then a picture of both grasps on each object: the surface coloured by admissible force (the
# force map's own colours: red low, blue high), the Shadow Hand's collision capsules posed by
# MuJoCo at each grasp, fingertips and their contacts.

# %% tags=["parameters"]
SWEEP_DIR = "multirun/report"

# %%
from stages import report, viewer  # first: it pins numpy's CPU code path (stages/__init__.py)
import json

import matplotlib.pyplot as plt
import numpy as np

summary = report.sweep_summary(SWEEP_DIR)
print(f"{len(summary)} run records in {SWEEP_DIR}")

# %% [markdown]
# ## Table II

# %%
table, notes = report.table_ii(summary)
report.print_table(table, notes, "Table II — grasp selection, ours beside the paper's")


# %% [markdown]
# ## Both grasps on each object
#
# An orthographic view from the side the grasp is on (painter's order over the vertices).
# The 3D page of each run (`view.html` beside its run.json) can be orbited with the mouse.

# %%
CAPSULE_LW_PER_M = 900.0   # matplotlib line width (points) per metre of capsule radius at this size


def view_basis(tips: np.ndarray, centre: np.ndarray) -> np.ndarray:
    """(3, 3) rows: right, up, towards the viewer, looking at the tips' side of the object."""
    towards = tips.mean(axis=0) - centre
    towards[2] = 0.0
    towards = towards / (np.linalg.norm(towards) or 1.0)
    up = np.array([0.0, 0.0, 1.0])
    right = np.cross(up, towards)
    towards = 0.8 * towards + 0.6 * up            # a little from above
    towards /= np.linalg.norm(towards)
    up = np.cross(towards, right)
    return np.stack([right, up, towards])


def draw_grasp(ax, surface: dict, pick: dict, hand: dict | None, color: str, title: str) -> None:
    points, colors = surface["points"], surface["colors"]
    tips = np.asarray(pick["tip_pos_m"], dtype=float)
    basis = view_basis(tips, points.mean(axis=0))
    uvw = points @ basis.T
    order = np.argsort(uvw[:, 2])                 # far to near
    ax.scatter(uvw[order, 0] * 1e3, uvw[order, 1] * 1e3, c=colors[order], s=1.5, lw=0)
    if hand:
        for c in hand["capsules"]:
            a, b = np.asarray(c[:3]) @ basis.T, np.asarray(c[3:6]) @ basis.T
            ax.plot([a[0] * 1e3, b[0] * 1e3], [a[1] * 1e3, b[1] * 1e3], color=color, alpha=0.45,
                    lw=max(1.0, c[6] * CAPSULE_LW_PER_M), solid_capstyle="round")
        for e in hand["edges"]:
            a, b = np.asarray(e[:3]) @ basis.T, np.asarray(e[3:6]) @ basis.T
            ax.plot([a[0] * 1e3, b[0] * 1e3], [a[1] * 1e3, b[1] * 1e3], color=color, alpha=0.6, lw=1)
    tip_uv = tips @ basis.T
    ax.scatter(tip_uv[:, 0] * 1e3, tip_uv[:, 1] * 1e3, c=color, s=40, edgecolors="k", zorder=5)
    for k, (point, force) in enumerate(zip(pick.get("contact_point_m") or [],
                                           pick.get("contact_force_n") or [])):
        if point is None:
            continue
        uv = np.asarray(point) @ basis.T
        ax.scatter([uv[0] * 1e3], [uv[1] * 1e3], c="w", s=18, edgecolors="k", zorder=6)
        ax.annotate(f"{pick['fingers'][k]} {report.fmt(force)} N", (uv[0] * 1e3, uv[1] * 1e3), fontsize=7,
                    xytext=(4, 4), textcoords="offset points")
    ax.set_aspect("equal")
    ax.set(title=title, xlabel="mm", ylabel="mm")


runs = report.ok_rows(summary)
if len(runs) and "select.ok" in runs:
    runs = runs[(runs["mode"] == "default") & runs["select.ok"].notna()]
for obj in report.OBJECTS:
    rows = runs[runs["object"] == obj] if len(runs) else runs
    if not len(rows):
        continue
    row = rows.iloc[0]
    selection = report.read_json(row, "select", "selection.json") or {}
    surface = viewer.object_surface(report.artifact(row, "forcemap", "forcemap.usda").parent)
    hand_cfg = viewer.run_hand_config(report.Path(row["run_dir"]))
    fig, axes = plt.subplots(1, 2, figsize=(12, 5.5), constrained_layout=True)
    for ax, method in zip(axes, ("baseline", "ours")):
        pick = selection.get(method)
        if not pick:
            ax.set_title(f"{obj} {method}: no pick ({selection.get('error')})")
            ax.axis("off")
            continue
        hand = viewer.grasp_view(pick, hand_cfg)["hand"]
        draw_grasp(ax, surface, pick, hand, viewer.GRASP_COLORS[method],
                   f"{obj} — {method}: zone {pick['zone']}, F*_min {report.fmt(pick['f_min_n'])} N")
    plt.show()
