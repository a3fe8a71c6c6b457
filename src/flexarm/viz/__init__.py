"""Visualisation: matplotlib figures (and Meshcat, see the viz issue)."""

from flexarm.viz.figures import result_figure, sweep_figure

__all__ = ["result_figure", "sweep_figure"]
