"""Optimized input shaping for the flexible link (no ROS).

The paper's second-order and two-stage high-fidelity formulations solved by SLSQP with exact
gradients, the robust design over an uncertainty set, the ZV / ZVD / EI / two-hump EI / SI
shapers, step and minimum-jerk baselines, and the figures a user
judges a slew by (playback on the stick-slip plant, insensitivity to the flexible frequency).
"""
from .design_models import (HighFidelityDesignModel, Mode, SecondOrderDesignModel,
                            closed_loop_modes, sampled_loop_matrices)
from .problem import MODELS, SlewProblem, rate_at_ticks, rate_to_samples
from .results import DesignResult, StageReport, playback
from .robust import Uncertainty
from .solver import optimize, solve_stage

__all__ = ["DesignResult", "HighFidelityDesignModel", "MODELS", "Mode", "SecondOrderDesignModel",
           "SlewProblem", "StageReport", "closed_loop_modes", "optimize", "playback",
           "rate_at_ticks", "rate_to_samples", "sampled_loop_matrices", "solve_stage",
           "Uncertainty"]
