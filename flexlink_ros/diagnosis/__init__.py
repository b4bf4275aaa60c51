"""The missing-physics finder: when simulation and recordings disagree, which physics is missing?

:func:`diagnose` re-fits the nominal model's physical parameters, locates where and in which
regime the residual is significant, ranks a library of candidate effects (candidates.py) by BIC
and by held-out validation with greedy forward selection, fits the winners with uncertainties
and returns a :class:`DiagnosisReport` (report.json, a self-contained HTML page, an improved
parameter file). Plain Python: no ROS.
"""
from .candidates import CANDIDATE_NAMES, Candidate, library
from .core import BIC_THRESHOLD, MIN_HELDOUT, diagnose
from .data import DiagnosisError, encoder_lattice, noise_levels
from .report import CandidateResult, DiagnosisReport

__all__ = ["BIC_THRESHOLD", "CANDIDATE_NAMES", "Candidate", "CandidateResult", "DiagnosisError",
           "DiagnosisReport", "MIN_HELDOUT", "diagnose", "encoder_lattice", "library",
           "noise_levels"]
