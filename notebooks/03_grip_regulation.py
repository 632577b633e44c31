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
# # 3 · Grip regulation: under / over / adaptive (paper Table III)
#
# The plastic cup (1.9 g): the paper fixes the force-map-selected grasp and compares
# under-stiffness (0.3·K_base), over-stiffness (2.0·K_base), both blind to the map, with the
# adaptive controller at λ = 0.7. Rows of the baseline grasp are shown as well where the sweep
# ran them. Forces against time are read from each run's `grip.mcap` with the mcap reader
# (channel `/grip/fingers`: per-finger window-averaged force and admissible bound).

# %% tags=["parameters"]
SWEEP_DIR = "multirun/report"

# %%
from stages import report  # first: it pins numpy's CPU code path (stages/__init__.py)
import matplotlib.pyplot as plt
import numpy as np

summary = report.sweep_summary(SWEEP_DIR)
print(f"{len(summary)} run records in {SWEEP_DIR}")

# %% [markdown]
# ## Table III

# %%
table, notes = report.table_iii(summary)
report.print_table(table, notes, "Table III — grip conditions on the plastic cup, ours beside the paper's")

# %% [markdown]
# ## Force against time, from grip.mcap
#
# Solid: each finger's force; dashed: its admissible bound F*_k at the contact; shading: phases.

# %%
FINGERS_TOPIC = "/grip/fingers"
PHASE_COLORS = {"approach": "#eeeeee", "squeeze": "#e0f0ff", "lift": "#fff0d0", "hold": "#e8ffe8"}


def plot_log(ax, mcap_path, title: str) -> None:
    series = report.read_mcap_series(mcap_path).get(FINGERS_TOPIC, [])
    if not series:
        ax.set_title(f"{title}: no {FINGERS_TOPIC} messages")
        return
    t = np.array([s for s, _ in series])
    force = np.array([m["force_n"] for _, m in series], dtype=float)
    bound = np.array([[np.nan if b is None else b for b in m["bound_n"]] for _, m in series])
    phases = [m["phase"] for _, m in series]
    start = 0
    for i in range(1, len(phases) + 1):
        if i == len(phases) or phases[i] != phases[start]:
            ax.axvspan(t[start], t[min(i, len(t) - 1)], color=PHASE_COLORS.get(phases[start], "w"), lw=0)
            start = i
    for k, finger in enumerate(series[0][1]["fingers"]):
        line, = ax.plot(t, force[:, k], lw=1.2, label=finger)
        ax.plot(t, bound[:, k], ls="--", lw=0.8, color=line.get_color())
    ax.set_yscale("symlog", linthresh=0.01)
    ax.set(xlabel="simulated time [s]", ylabel="force [N]", title=title)
    ax.legend(fontsize=7, ncol=5, loc="upper left")


rows = [r for _, r in table.iterrows()] if len(table) else []
if rows:
    fig, axes = plt.subplots(len(rows), 1, figsize=(10, 2.8 * len(rows)), constrained_layout=True,
                             squeeze=False)
    for ax, row in zip(axes[:, 0], rows):
        mcap = report.Path(row["dir.grip"]) / "grip.mcap"
        plot_log(ax, mcap, f"{row['grasp']} · {row['condition']}: f_max {report.fmt(row['f_max_n'])} N, "
                           f"violations {report.fmt(row['violations'])}, held {report.fmt(row['held'])}")
    plt.show()
else:
    print("no grip runs of the plastic cup in this sweep")
