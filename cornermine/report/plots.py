"""The report's figures, as PNG data URIs: the score distribution and the per-video
timelines (the paper's Fig. 6 layout). matplotlib's Agg backend, imported on first use."""

from __future__ import annotations

import base64
import io

import numpy as np


def png_uri(fig) -> str:
    """A matplotlib figure as a PNG data URI (the figure is closed)."""
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=110, bbox_inches="tight")
    import matplotlib.pyplot as plt

    plt.close(fig)
    return "data:image/png;base64," + base64.b64encode(buf.getvalue()).decode()


def distribution_plot(hist: np.ndarray, peaks: list[float], score: str,
                      minmax_hist: np.ndarray | None = None, mode: str = "min-max") -> str:
    """Histogram of the score over [0, 1]; with ``minmax_hist`` (a quantile mode) the
    min-max histogram of the same frames is drawn over it as an outline."""
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(9, 2.8))
    edges = np.linspace(0, 1, len(hist) + 1)
    ax.bar(edges[:-1], np.maximum(hist, 0), width=edges[1] - edges[0], align="edge",
           color="#4c72b0", edgecolor="white", linewidth=0.4, label=f"{score}, {mode}")
    if minmax_hist is not None:
        ax.stairs(minmax_hist, edges, color="#111827", lw=1.2, label=f"{score}, min-max (the paper's)")
        ax.legend(loc="upper center", fontsize=8, frameon=False)
    ax.set_yscale("symlog", linthresh=1)
    for p in peaks:
        ax.axvline(p, color="#c44e52", lw=1, alpha=0.7)
    ax.set_xlim(0, 1)
    ax.set_xlabel(f"{score} (normalised corner-case score)")
    ax.set_ylabel("frames")
    ax.set_title("Distribution of the corner-case score; red lines: exported event peaks",
                 fontsize=10)
    ax.spines[["top", "right"]].set_visible(False)
    return png_uri(fig)


def timeline_plot(series: dict[str, np.ndarray], events: list[dict], score: str) -> str:
    """The paper's Fig. 6 layout: upper panel eps with events, lower panel D_MSE."""
    import matplotlib.pyplot as plt

    t = series["time_s"]
    fig, (up, low) = plt.subplots(2, 1, figsize=(9, 4.2), sharex=True,
                                  gridspec_kw={"height_ratios": [1.1, 1]})
    up.plot(t, series[score], color="#d62728", lw=1.3, label=f"{score} (corner-case score)")
    for e in events:
        up.axvspan(e["start_s"] - 0.5 / e["fps"], e["end_s"] + 0.5 / e["fps"], color="#ffbf00",
                   alpha=0.35, lw=0)
        up.annotate(f"#{e['rank']}", (e["peak_s"], e["eps_peak"]), textcoords="offset points",
                    xytext=(0, 4), ha="center", fontsize=8, color="#7a4a00")
        up.plot([e["peak_s"]], [e["eps_peak"]], "v", color="#7a4a00", ms=5)
    up.set_ylim(0, 1.15)
    up.set_ylabel(score)
    up.legend(loc="upper left", fontsize=8, frameon=False)
    low.plot(t, series["mse"], "--", color="#1f77b4", lw=1, label="D_MSE unblurred")
    low.plot(t, series["mse_blur"], "-", color="#2ca02c", lw=1.3, label="D_MSE blurred")
    low.set_ylabel("D_MSE")
    low.set_xlabel("time (s)")
    low.legend(loc="upper left", fontsize=8, frameon=False)
    for ax in (up, low):
        ax.spines[["top", "right"]].set_visible(False)
        ax.grid(alpha=0.25)
    return png_uri(fig)
