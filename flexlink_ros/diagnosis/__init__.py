"""The missing-physics finder: when simulation and recordings disagree, which physics is missing?

:func:`diagnose` re-fits the nominal model's physical parameters, locates where and in which
regime the residual is significant, ranks a library of candidate effects (candidates.py) by BIC
and by held-out validation with greedy forward selection, fits the winners with uncertainties
and returns a :class:`DiagnosisReport` (report.json content, an HTML page, the improved
parameters). Its options are a :class:`DiagnosisSettings`; :class:`Diagnosis` runs the same
procedure step by step. Files are written by the command line (flexlink_ros/cli/diagnose.py).
Plain Python: no ROS.
"""
from .candidates import CANDIDATE_NAMES, Candidate, library
from .core import Diagnosis, Localisation, SelectionRound, Stage, diagnose
from .data import DiagnosisError, encoder_lattice, noise_levels
from .report import CandidateResult, DiagnosisReport
from .settings import BIC_THRESHOLD, MIN_HELDOUT, MIN_SHARE, DiagnosisSettings

__all__ = ["BIC_THRESHOLD", "CANDIDATE_NAMES", "Candidate", "CandidateResult", "Diagnosis",
           "DiagnosisError", "DiagnosisReport", "DiagnosisSettings", "Localisation",
           "MIN_HELDOUT", "MIN_SHARE", "SelectionRound", "Stage", "diagnose", "encoder_lattice",
           "library", "noise_levels"]
