"""Trajectory evaluation with evo (APE / RPE), shared by ``eval-vo``, ``eval`` and benchmarks."""
