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
# # 4 · The interaction mode λ (paper Table IV)
#
# The adaptive controller targets about λ·F*_k per finger (DESIGN §6), so the margin
# F*_min / f_max should be about 1/λ: 3.33, 1.43, 1.03 for gently, default, firmly. The paper
# reports the plastic cup; the sweep has all three objects (a goblet stem admits far more than a
# Shadow Hand fingertip can push: there the target saturates at the hand's limit).

# %% tags=["parameters"]
SWEEP_DIR = "multirun/report"

# %%
from stages import report  # first: it pins numpy's CPU code path (stages/__init__.py)
import matplotlib.pyplot as plt
import numpy as np

summary = report.sweep_summary(SWEEP_DIR)
print(f"{len(summary)} run records in {SWEEP_DIR}")

# %% [markdown]
# ## Table IV

# %%
table, notes = report.table_iv(summary)
report.print_table(table, notes, "Table IV — interaction mode λ (adaptive, ours), beside the paper's (plastic cup)")

# %% [markdown]
# ## Margin and peak force against λ

# %%
if len(table):
    fig, axes = plt.subplots(1, 2, figsize=(11, 4), constrained_layout=True)
    lam = np.linspace(0.25, 1.0, 50)
    axes[0].plot(lam, 1 / lam, "k--", lw=0.8, label="1/λ")
    paper = report.PAPER_TABLE_IV
    axes[0].plot([p["lambda"] for p in paper.values()], [p["margin"] for p in paper.values()],
                 "ks", mfc="none", label="paper (plastic cup)")
    axes[1].plot([p["lambda"] for p in paper.values()], [p["f_max_n"] for p in paper.values()],
                 "ks", mfc="none", label="paper (plastic cup)")
    for obj, rows in table.groupby("object", sort=False):
        rows = rows.sort_values("lambda")
        axes[0].plot(rows["lambda"], rows["margin"], "o-", label=obj)
        axes[1].plot(rows["lambda"], rows["f_max_n"], "o-", label=obj)
    axes[0].set(xlabel="λ", ylabel="margin F*_min / f_max", title="margin")
    axes[1].set(xlabel="λ", ylabel="f_max [N]", yscale="log", title="largest finger peak force")
    for ax in axes:
        ax.legend(fontsize=8)
    plt.show()
else:
    print("no adaptive runs in this sweep")
