"""The output-error fitting layer shared by identification and diagnosis.

Plain Python (no ROS). A fit replays recorded commands through the closed-loop model and
matches the simulated hub angle (and tip deflection) to the recorded one by bounded nonlinear
least squares:

* :class:`FreeParameter` (parameters.py): one estimated quantity, its bounds, start and
  optimiser coordinate (linear or log); :func:`initial_angle_parameter` makes the nuisance
  initial hub angle of one recording.
* :class:`OutputErrorProblem` (problem.py): recordings, fitted samples, noise levels; the
  weighted residual and its finite-difference Jacobian, every perturbed simulation of one
  Jacobian in one batched call where the model allows it (:class:`Player`).
* :func:`solve` (solve.py): trust-region reflective (scipy) or a budgeted Levenberg-Marquardt
  loop with Broyden-updated known columns, returning :class:`OutputErrorResult` (estimates,
  covariance and standard errors, cost, why it stopped).

flexlink_ros.identification.grey_box (identification from bags) and
flexlink_ros.diagnosis.fitting (the finder's refits of candidate effects) are built on it.
"""
from __future__ import annotations

from .parameters import FreeParameter, coordinates, initial_angle_parameter
from .problem import Apply, OutputErrorProblem, Player, play, play_outputs, quiet, replace_values
from .solve import OutputErrorResult, Uncertainty, newey_west_stderr, solve, uncertainty

__all__ = ["Apply", "FreeParameter", "OutputErrorProblem", "OutputErrorResult", "Player",
           "Uncertainty", "coordinates", "initial_angle_parameter", "newey_west_stderr", "play",
           "play_outputs", "quiet", "replace_values", "solve", "uncertainty"]
