"""The main job: the paper's workflow end to end through the ROS 2 graph (flexlink demo)."""
from .main_job import JobOptions, StepFailed, run_main_job

__all__ = ["JobOptions", "StepFailed", "run_main_job"]
