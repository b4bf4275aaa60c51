"""Experiment design: the next recording that tells competing hypotheses apart (no ROS).

From competing hypotheses (the nominal model and the model plus one candidate effect, from a
diagnosis report.json or the candidate library's defaults) :func:`design_experiment` designs
the command theta_c that maximises the soft minimum over hypothesis pairs of the noise-weighted
output distance (2 x the Kullback-Leibler distance under Gaussian noise) after the nuisance
refit, within the torque, tip and travel limits, and scores the standard manoeuvres, a PRBS
and a chirp by the same criterion; or, with the d-optimal criterion, the command that best
pins down weakly identified parameters (log det of their Fisher information); or, with the
detection criterion, the command that maximises the expected share of the effects the finder
would name against the base, over a magnitude and shape prior (:func:`magnitude_prior`).
"""
from .design import (CRITERIA, DEFAULT_NOISE, NUISANCE, CommandScore, ExperimentDesign,
                     ExperimentProblem, ExperimentResult, chirp, design_experiment,
                     magnitude_prior, prbs, primitive_commands, standard_commands,
                     undetected_hypotheses, undetected_level)
from .hypotheses import (CONDITIONAL, ExperimentError, Hypothesis, conditional_hypotheses,
                         default_effect_values, default_hypotheses, hypotheses_from_report,
                         scaled_effect_values)
from .sources import (load_hypotheses, load_slew, parse_effects, parse_paths, prepare_hypotheses,
                      prior_commands, read_json, weak_parameters)

__all__ = ["CONDITIONAL", "CRITERIA", "CommandScore", "conditional_hypotheses", "DEFAULT_NOISE", "ExperimentDesign", "ExperimentError",
           "ExperimentProblem", "ExperimentResult", "Hypothesis", "NUISANCE", "chirp",
           "default_effect_values", "default_hypotheses", "design_experiment",
           "magnitude_prior", "primitive_commands",
           "hypotheses_from_report", "load_hypotheses", "load_slew", "parse_effects",
           "parse_paths", "prbs", "prepare_hypotheses", "prior_commands",
           "read_json", "scaled_effect_values", "standard_commands", "undetected_hypotheses",
           "undetected_level", "weak_parameters"]
