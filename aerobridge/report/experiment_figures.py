"""Figures of the downwash experiments (the paper's Figures 6 and 14), matplotlib Agg."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

from aerobridge.sim.downwash import stand_outflow_below_m_s
from aerobridge.sim.experiment import ApproachStats


def approaches_figure(stats: list[ApproachStats], path: Path) -> Path:
    """Scatter of the receiver's displacement per approach, like the paper's Figure 14b."""
    fig, ax = plt.subplots(figsize=(7, 4.5))
    rng = np.random.default_rng(0)  # horizontal jitter of the dots only
    for i, s in enumerate(stats):
        d = s.displacements_m
        ax.scatter(i + rng.uniform(-0.12, 0.12, len(d)), d, s=12, alpha=0.6)
        ax.hlines(s.mean_m, i - 0.25, i + 0.25, colors="k")
    ax.set_xticks(range(len(stats)), [s.approach for s in stats])
    ax.set_ylabel("receiver max horizontal displacement [m]")
    ax.set_title(f"Approach trajectories ({len(stats[0].iterations)} iterations each)")
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path


def heights_figure(rows: list[tuple[float, float]], path: Path) -> Path:
    fig, ax = plt.subplots(figsize=(6, 4))
    ax.plot([r[0] for r in rows], [r[1] for r in rows], "o-")
    ax.set_xlabel("vertical separation, EBS right above [m]")
    ax.set_ylabel("receiver mean displacement [m]")
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path


def thrust_sweep_figure(
    separations_m: tuple[float, ...], sweep: dict[float, list[float]], path: Path
) -> Path:
    """Thrust change and airflow below the lower propeller against separation (Figure 6)."""
    fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(11, 4))
    cm = [100 * s for s in separations_m]
    for overlap, loss in sweep.items():
        ax1.plot(cm, loss, "o-", label=f"{overlap:.0%} overlap")
        ax2.plot(
            cm,
            [stand_outflow_below_m_s(a, overlap) for a in separations_m],
            "o-",
            label=f"{overlap:.0%} overlap",
        )
    ax1.set_xlabel("alt between propellers [cm]")
    ax1.set_ylabel("thrust change [gF]")
    ax1.legend()
    ax2.set_xlabel("alt between propellers [cm]")
    ax2.set_ylabel("airflow below lower propeller [m/s]")
    ax2.legend()
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path
