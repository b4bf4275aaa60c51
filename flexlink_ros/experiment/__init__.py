"""Experiment design: the next recording that tells competing hypotheses apart (no ROS).

From competing hypotheses (the nominal model and the model plus one candidate effect, from a
diagnosis report.json or the candidate library's defaults) :func:`design_experiment` designs
the command theta_c that maximises the soft minimum over hypothesis pairs of the noise-weighted
output distance (2 x the Kullback-Leibler distance under Gaussian noise) after the nuisance
refit, within the torque, tip and travel limits, and scores the standard manoeuvres, a PRBS
and a chirp by the same criterion.
"""
from .design import (DEFAULT_NOISE, NUISANCE, CommandScore, ExperimentDesign, ExperimentProblem,
                     ExperimentResult, chirp, design_experiment, prbs, standard_commands)
from .hypotheses import (ExperimentError, Hypothesis, default_effect_values, default_hypotheses,
                         hypotheses_from_report)

__all__ = ["CommandScore", "DEFAULT_NOISE", "ExperimentDesign", "ExperimentError",
           "ExperimentProblem", "ExperimentResult", "Hypothesis", "NUISANCE", "chirp",
           "default_effect_values", "default_hypotheses", "design_experiment",
           "hypotheses_from_report", "prbs", "standard_commands"]
