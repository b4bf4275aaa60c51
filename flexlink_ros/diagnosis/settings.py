"""The settings of a diagnosis: every option of :func:`~flexlink_ros.diagnosis.diagnose`.

One frozen dataclass, validated on construction: a bad value is a :class:`DiagnosisError`
naming the option and the value. ``DiagnosisSettings.describe()`` lists every option with its
default and one line of what it does (the source of the docstring of ``diagnose``).
"""
from __future__ import annotations

import math
import numbers
from dataclasses import dataclass, field, fields

from .candidates import CANDIDATE_NAMES
from .data import DiagnosisError
from .null import ALPHA, N_NULL

#: A candidate must lower BIC by more than this on the training samples ("very strong"
#: evidence on Kass and Raftery's scale) ...
BIC_THRESHOLD = 10.0
#: ... and improve the held-out likelihood by more than this (relative RMSE equivalent) ...
MIN_HELDOUT = 0.002
#: ... removing at least this share of the held-out residual's excess over the noise.
MIN_SHARE = 0.3


def _opt(default, doc: str):
    return field(default=default, metadata={"doc": doc})


@dataclass(frozen=True)
class DiagnosisSettings:
    """Every option of a diagnosis (defaults reproduce ``diagnose()``'s); see ``describe()``."""

    free: tuple[str, ...] | None = _opt(
        None, "physical parameters refitted before any effect is tried (None: "
        "candidates.base_free)")
    candidates: tuple[str, ...] | None = _opt(
        None, "library entries to try (None: all of candidates.CANDIDATE_NAMES)")
    heldout_bags: tuple[str, ...] = _opt(
        (), "recordings held out whole for validation (empty: alternate blocks of block_s)")
    block_s: float = _opt(1.0, "length of the alternate held-out blocks, s")
    max_effects: int = _opt(3, "most effects the forward selection adds")
    bic_threshold: float = _opt(
        BIC_THRESHOLD, "delta BIC a candidate must beat on the training samples (the weakest "
        "threshold; the null's calibration can only make it stricter)")
    min_heldout: float = _opt(
        MIN_HELDOUT, "held-out improvement (relative RMSE equivalent) a candidate must exceed")
    min_share: float = _opt(
        MIN_SHARE, "share of the held-out residual's excess over the noise a candidate must "
        "explain")
    screen_top: int = _opt(3, "candidates refitted in full per round (the best screened)")
    max_iter: int = _opt(8, "Jacobians of the nominal refit (half of them in the final fit)")
    candidate_iter: int = _opt(5, "Jacobians of each candidate refit")
    n_bootstrap: int = _opt(
        5, "replicates of the parametric bootstrap of the found effects' parameters (0: none)")
    n_null: int = _opt(
        N_NULL, "replicas of the null (the fitted model with noise in the loop) calibrating "
        "every round's threshold and the structure test (0: the fixed thresholds alone)")
    alpha: float = _opt(ALPHA, "family-wise false-alarm rate of a round and of the structure test")
    null_seed: int = _opt(20261218, "seed of the null replicas' sensor noise")
    local_noise: bool = _opt(
        False, "noise levels as the median over 1 s windows (data.local_difference_noise), "
        "not over whole recordings")
    rest_offsets: bool = _opt(
        False, "a free offset per rest run of the hub in every likelihood (data.rest_groups)")
    whiten: bool = _opt(
        False, "whiten every likelihood by the refitted nominal's null colour "
        "(null.whitening_filters; needs n_null >= 3)")

    def __post_init__(self) -> None:
        for name in ("free", "candidates"):
            v = getattr(self, name)
            if v is not None:
                object.__setattr__(self, name, _names(name, v))
        object.__setattr__(self, "heldout_bags", _names("heldout_bags", self.heldout_bags))
        if self.candidates is not None:
            unknown = [n for n in self.candidates if n not in CANDIDATE_NAMES]
            if unknown:
                raise DiagnosisError(f"candidates: unknown candidate effect(s) "
                                     f"{', '.join(unknown)}; known: {', '.join(CANDIDATE_NAMES)}")
        _number(self, "block_s", lambda v: v > 0, "> 0")
        _integer(self, "max_effects", 0)
        _number(self, "bic_threshold", lambda v: v >= 0, ">= 0")
        _number(self, "min_heldout", lambda v: 0 <= v < 1, "in [0, 1)")
        _number(self, "min_share", lambda v: 0 <= v <= 1, "in [0, 1]")
        _integer(self, "screen_top", 1)
        _integer(self, "max_iter", 1)
        _integer(self, "candidate_iter", 1)
        _integer(self, "n_bootstrap", 0)
        _integer(self, "n_null", 0)
        _number(self, "alpha", lambda v: 0 < v < 1, "in (0, 1)")
        _integer(self, "null_seed", 1)
        for name in ("local_noise", "rest_offsets", "whiten"):
            v = getattr(self, name)
            if not isinstance(v, bool):
                if type(v).__name__ == "bool_":   # numpy's bool
                    object.__setattr__(self, name, bool(v))
                else:
                    raise DiagnosisError(f"{name} must be True or False (got {v!r})")
        if self.whiten and self.n_null < 3:   # the whitening filters come from the null's replicas
            raise DiagnosisError(f"whiten needs n_null >= 3 (got n_null={self.n_null})")

    @classmethod
    def describe(cls) -> str:
        """One line per option: name, default, what it does."""
        return "\n".join(f"{f.name} (default {f.default!r}): {f.metadata['doc']}"
                         for f in fields(cls))

    def as_dict(self) -> dict:
        """The options as keyword arguments of ``diagnose()``."""
        return {f.name: getattr(self, f.name) for f in fields(self)}


def _names(name: str, value) -> tuple[str, ...]:
    if isinstance(value, str):
        raise DiagnosisError(f"{name} must be a sequence of names, not the string {value!r}")
    try:
        out = tuple(value)
    except TypeError:
        raise DiagnosisError(f"{name} must be a sequence of names (got {value!r})") from None
    bad = [v for v in out if not isinstance(v, str)]
    if bad:
        raise DiagnosisError(f"{name} must hold names (str), got {bad[0]!r}")
    return out


def _number(s: DiagnosisSettings, name: str, ok, rule: str) -> None:
    v = getattr(s, name)
    if (isinstance(v, bool) or not isinstance(v, numbers.Real) or not math.isfinite(v)
            or not ok(v)):
        raise DiagnosisError(f"{name} must be a finite number {rule} (got {v!r})")


def _integer(s: DiagnosisSettings, name: str, lo: int) -> None:
    v = getattr(s, name)
    if isinstance(v, bool) or not isinstance(v, numbers.Integral) or v < lo:
        raise DiagnosisError(f"{name} must be an integer >= {lo} (got {v!r})")
