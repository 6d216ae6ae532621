"""Trajectory evaluation with evo (APE / RPE), kept apart from the stages that produce runs.

``evaluate_vo(run_dir, gt_path)`` scores a ``vo`` run folder, ``evaluate_run(run_dir,
gt_path)`` a ``localize`` run folder; ``trajectory_metrics`` holds the metrics themselves,
``plots`` the figures, ``formatting`` how a metric is printed in a table. Timestamps are
associated by ``i3dslam.timesync`` (evo's matching). Nothing here imports a stage's runner.
"""

from .run_eval import evaluate_run
from .vo_eval import evaluate_vo

__all__ = ["evaluate_run", "evaluate_vo"]
