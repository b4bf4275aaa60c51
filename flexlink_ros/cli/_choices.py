"""Choices and defaults the parsers print in --help, kept here so that building the parser
imports no numerics (numpy, scipy). Each mirrors its home, named beside it;
test/test_cli_help.py checks that they agree."""
from __future__ import annotations

OPTIMIZATION_MODELS = ("second_order", "high_fidelity")     # optimization.problem.MODELS
ROBUST_DEFAULT_COVERAGE = 3.0                               # optimization.robust.DEFAULT_COVERAGE
SHAPE_BASELINES = ("step", "min_jerk", "zv", "zvd", "ei", "ei2", "si")  # optimization.baselines.BASELINES
SHAPE_BASES = ("step", "min_jerk")                          # optimization.baselines.BASES
SHAPE_MODE_CHOICES = ("both", "flexible", "servo")          # optimization.baselines.MODE_CHOICES
GREY_BOX_DEFAULT_FREE = ("actuator.inertia", "actuator.viscous", "actuator.coulomb",
                         "link.tip_mass", "link.stiffness_scale",
                         "link.structural_damping")         # identification.DEFAULT_FREE
EXPERIMENT_INTERVALS = 12                                   # experiment.ExperimentProblem.intervals
EXPERIMENT_MAX_ITERATIONS = 5                               # experiment.ExperimentProblem.max_iterations
# optimization.problem.SlewProblem's defaults that `flexlink optimize/shape --help` print
SLEW_PROBLEM_DEFAULTS = {"target": 1.5707963267948966, "tf": 2.0, "intervals": 20,
                         "terminal_weight": 5.0, "stage1_weights": (1.0, 1.0, 1.0),
                         "effort_weight": 0.5, "stage2_terminal_weight": 20.0,
                         "friction_smoothing": 0.003, "substeps": 2, "max_iterations": 200,
                         "robust_weight": 30.0, "robust_torque_ratio": 1.3}
