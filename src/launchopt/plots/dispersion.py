"""The landing histogram of a dispersion study: the Monte-Carlo ranges, the target band and the
normal law of the linear estimate."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure


def save_dispersion_plot(d, png: str | Path, title: str = "") -> Path:
    """Draw the dispersion ``d`` (:class:`launchopt.study.dispersion.Dispersion`) into ``png``."""
    ranges = np.asarray(d.ranges)
    ranges = ranges[np.isfinite(ranges)]
    fig = Figure(figsize=(8, 4.8))
    ax = fig.add_subplot(1, 1, 1)
    lo, hi = d.target - d.radius, d.target + d.radius
    ax.axvspan(lo, hi, color="#c7e9c0", alpha=0.7, label=f"target {d.target:g} +- {d.radius:g} "
                                                         f"({100 * d.probability:.1f} % of the throws)")
    for edge in (lo, hi):
        ax.axvline(edge, color="#238b45", lw=1.2)
    if ranges.size:
        ax.hist(ranges, bins=120, density=True, color="#4292c6", alpha=0.85,
                label=f"Monte Carlo, {d.samples} throws: mean {d.mean['range']:.4g}, std {d.std['range']:.3g}")
    sigma = d.linear["range"]
    if sigma > 0 and math.isfinite(sigma):
        span = max(4 * sigma, 4 * d.std["range"] if math.isfinite(d.std["range"]) else 0.0)
        x = np.linspace(d.nominal["range"] - span, d.nominal["range"] + span, 400)
        pdf = np.exp(-0.5 * ((x - d.nominal["range"]) / sigma) ** 2) / (sigma * math.sqrt(2 * math.pi))
        ax.plot(x, pdf, color="#d94801", lw=2, label=f"linear estimate: normal, std {sigma:.3g}")
    ax.axvline(d.nominal["range"], color="k", lw=1, ls="--", label=f"nominal range {d.nominal['range']:.5g}")
    ax.set_xlabel("range (landing distance of the centre of mass / payload)")
    ax.set_ylabel("probability density")
    inputs = ", ".join(f"{k} {v:.3g}" for k, v in d.sigmas.items())
    ax.set_title((title + "\n" if title else "") + f"landing dispersion; standard deviations: {inputs}", fontsize=10)
    ax.set_ylim(0, 1.45 * ax.get_ylim()[1])  # room above the peak for the legend
    ax.legend(fontsize=8, loc="upper left")
    ax.grid(alpha=0.3)
    fig.tight_layout()
    png = Path(png)
    FigureCanvasAgg(fig)
    fig.savefig(png, dpi=110)
    return png
