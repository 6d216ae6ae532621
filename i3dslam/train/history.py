"""Loss history of a training run and its loss-curve plot (matplotlib, Agg backend)."""

from __future__ import annotations

from pathlib import Path

STAGE_TITLES = {
    "transfer": "stage 1: transfer",
    "descriptor": "stage 2: descriptors (L_Joint)",
    "image": "stage 3: image branch (distilled)",
}


def epoch_means(steps: list[dict[str, float]]) -> dict[str, float]:
    """Mean of each loss term over the steps of one epoch."""
    keys = sorted({k for s in steps for k in s})
    return {k: sum(s[k] for s in steps if k in s) / sum(k in s for s in steps) for k in keys}


def plot_history(history: list[dict], png: Path) -> Path:
    """One panel per stage: every loss term's epoch mean against the epoch.

    Args:
        history: entries ``{"stage": str, "epoch": int, "losses": {term: mean}}``, with
            ``"val": {"score": float, ...}`` where the epoch was validated.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    stages = [s for s in STAGE_TITLES if any(h["stage"] == s for h in history)]
    fig, axes = plt.subplots(1, max(1, len(stages)), figsize=(6 * max(1, len(stages)), 4))
    axes = axes if hasattr(axes, "__len__") else [axes]
    for ax, stage in zip(axes, stages):
        rows = [h for h in history if h["stage"] == stage]
        terms = sorted({k for h in rows for k in h["losses"]})
        for term in terms:
            xs = [h["epoch"] + 1 for h in rows if term in h["losses"]]
            ys = [h["losses"][term] for h in rows if term in h["losses"]]
            ax.plot(xs, ys, marker="o", lw=2.5 if term == "total" else 1.2, label=term)
        val = [(h["epoch"] + 1, h["val"]["score"]) for h in rows if "val" in h]
        if val:  # validation recall on a second axis: its scale is not the losses'
            ax_val = ax.twinx()
            ax_val.plot(*zip(*val), color="black", ls="--", marker=".", label="validation")
            ax_val.set_ylabel("validation recall@1")
            ax_val.legend(fontsize=8, loc="upper right")
        ax.set_title(STAGE_TITLES[stage])
        ax.set_xlabel("epoch")
        ax.set_ylabel("loss (epoch mean)")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8, loc="upper left")
    fig.tight_layout()
    png.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(png, dpi=100)
    plt.close(fig)
    return png
