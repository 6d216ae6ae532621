"""Loss history: epoch means and the loss-curve plot of every training stage."""

from __future__ import annotations

import matplotlib.image

from i3dslam.train.history import epoch_means, plot_history


def test_epoch_means_average_each_term_over_the_steps_that_have_it():
    steps = [{"total": 1.0, "gan": 2.0}, {"total": 3.0}]
    assert epoch_means(steps) == {"gan": 2.0, "total": 2.0}


def _ink(png) -> float:
    """Share of pixels that are not white."""
    pixels = matplotlib.image.imread(png)[..., :3]
    return float((pixels.mean(axis=2) < 0.99).mean())


def test_a_stage_3_run_gets_its_curves_and_validation_drawn(tmp_path):
    history = [
        {"stage": "image", "epoch": e, "losses": {"total": 7.4 - 0.1 * e}, "val": {"score": 0.5}}
        for e in range(5)
    ]
    empty = plot_history([], tmp_path / "empty.png")
    drawn = plot_history(history, tmp_path / "image.png")
    assert _ink(drawn) > _ink(empty) + 0.01
