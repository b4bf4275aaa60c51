"""Optimized input shaping for the flexible link (no ROS).

The paper's second-order and two-stage high-fidelity formulations solved by SLSQP with exact
gradients, the robust design over an uncertainty set, the ZV / ZVD / EI / two-hump EI / SI
shapers, step and minimum-jerk baselines, and the figures a user
judges a slew by (playback on the stick-slip plant, insensitivity to the flexible frequency).

The names below are imported on first use (PEP 562), so that importing one light submodule
(e.g. ``optimization.problem`` for the command line's --help) does not import scipy.
"""
from __future__ import annotations

import importlib

_EXPORTS = {
    "HighFidelityDesignModel": "design_models", "Mode": "design_models",
    "SecondOrderDesignModel": "design_models", "closed_loop_modes": "design_models",
    "sampled_loop_matrices": "design_models",
    "MODELS": "problem", "SlewProblem": "problem", "rate_at_ticks": "problem",
    "rate_to_samples": "problem",
    "DesignResult": "results", "StageReport": "results", "playback": "results",
    "optimize": "solver", "solve_stage": "solver",
    "Uncertainty": "robust",
}

__all__ = sorted(_EXPORTS)


def __getattr__(name: str):
    module = _EXPORTS.get(name)
    if module is None:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    value = getattr(importlib.import_module(f".{module}", __name__), name)
    globals()[name] = value
    return value


def __dir__():
    return sorted(set(globals()) | set(_EXPORTS))
