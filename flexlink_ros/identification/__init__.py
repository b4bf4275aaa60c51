"""System identification from recordings: the paper's second-order fit and a grey-box fit of
the physical parameters through the full simulator, with standard errors, correlations,
identifiability warnings, residual analysis, parameter files, plots, and the paper's
identify -> design -> play -> identify iteration.

Plain Python (no ROS). Recordings come from bags (flexlink_ros.bags.read_recording) or from the
simulator (Recording.from_sim). The stable API other packages build on:

* :func:`fit_second_order` (recordings, t_window) -> :class:`SecondOrderFit`
* :func:`fit_grey_box` (params, recordings, free, signals=, bounds=, max_nfev=, ...) ->
  :class:`GreyBoxFit` (params, values, stderr, correlation, names, fit, residuals, simulated,
  cost, n_data, warnings, nfev, wall_time_s, aic, bic, ...)
* :func:`simulate_recording` (params, recording) -> SimResult on the recording's grid
* :mod:`.output_error`: the output-error layer under the grey-box fit and the diagnosis
  (:class:`FreeParameter`, ``OutputErrorProblem``, ``solve``)
* :func:`residual_analysis` (recording, residual, input) -> :class:`ResidualAnalysis`
* :func:`bootstrap` (fit, n) -> :class:`Bootstrap`; :func:`iterate` (start, testbed, ...)

Plots (flexlink_ros.identification.plots) import matplotlib lazily; reports and parameter
files are in flexlink_ros.identification.report.
"""
from .data import check_recordings, reader_warnings, window_mask
from .grey_box import (DEFAULT_FREE, Bootstrap, GreyBoxFit, bootstrap, fit_grey_box,
                       free_parameters, simulate_recording)
from .iteration import IterationResult, Round, SimulatedTestbed, design_slew, iterate, recording_metrics
from .output_error import FreeParameter
from .residuals import ResidualAnalysis, residual_analysis
from .second_order import SecondOrderFit, fit_second_order, step_guess
from .statistics import FitQuality, nrmse, rmse

__all__ = ["DEFAULT_FREE", "Bootstrap", "FitQuality", "FreeParameter", "GreyBoxFit",
           "IterationResult", "ResidualAnalysis", "Round", "SecondOrderFit", "SimulatedTestbed",
           "bootstrap", "check_recordings", "design_slew", "fit_grey_box", "fit_second_order",
           "free_parameters", "iterate", "nrmse", "reader_warnings", "recording_metrics",
           "residual_analysis", "rmse", "simulate_recording", "step_guess", "window_mask"]
