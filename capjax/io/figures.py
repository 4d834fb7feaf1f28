"""Figures like the paper's: shapes mirrored about the axis, tensions along the arc length."""

from __future__ import annotations

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402


def plot_result(ds, path, title: str = "") -> None:
    fig, axes = plt.subplots(1, 3, figsize=(13, 4.2))
    ax = axes[0]
    k = ds.sizes["time"]
    idx = np.unique(np.linspace(0, k - 1, min(k, 6)).astype(int))
    cmap = plt.get_cmap("viridis")
    for j, i in enumerate(idx):
        r = ds["r"].values[i]
        y = ds["y"].values[i]
        c = cmap(j / max(1, len(idx) - 1))
        ax.plot(y, r, color=c, label=f"t = {ds['time'].values[i]:.3g}")
        ax.plot(y, -r, color=c)
    ax.set_aspect("equal")
    ax.set_xlabel("y (axis)")
    ax.set_ylabel("r")
    ax.legend(fontsize=7)
    ax.set_title("shapes")
    ax = axes[1]
    last = k - 1
    s = ds["arc_length"].values[last]
    ax.plot(s, ds["tension_s"].values[last], "--r", label="$T_s$")
    ax.plot(s, ds["tension_phi"].values[last], "-.b", label=r"$T_\phi$")
    ax.plot(s, ds["tension_mean"].values[last], "-k", label="$T_m$")
    ax.set_xlabel("arc length s")
    ax.set_title(f"tensions at t = {ds['time'].values[last]:.3g}")
    ax.legend()
    ax = axes[2]
    ax.plot(ds["time"], ds["deformation"], "-k", label="D")
    ax2 = ax.twinx()
    ax2.plot(ds["time"], ds["area_change_percent"], "--", color="C1", label="area change %")
    ax.set_xlabel("t")
    ax.set_ylabel("D")
    ax2.set_ylabel("area change (%)")
    ax.set_title("deformation")
    fig.suptitle(title)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
