"""Pictures of missions and solutions (matplotlib, Agg backend)."""

from m3pdsl.plot.mission import bezier_curve, plot_mission, region_polygon

__all__ = ["bezier_curve", "plot_mission", "region_polygon"]
