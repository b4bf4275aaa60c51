"""Simulation of the testbed: the stick-slip plant, the sampled PD loop, commands and metrics."""
from .closed_loop import Sensor, SimResult, command_samples, pd_torque, simulate
from .commands import from_rates, min_jerk, step
from .metrics import PlaybackMetrics, playback_metrics
from .plant import Plant, PlantState

__all__ = ["Plant", "PlantState", "PlaybackMetrics", "Sensor", "SimResult", "command_samples",
           "from_rates", "min_jerk", "pd_torque", "playback_metrics", "simulate", "step"]
