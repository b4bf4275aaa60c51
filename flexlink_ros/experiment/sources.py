"""Where a design's inputs come from: a model, a diagnosis report, an identification result.

One home for what `flexlink experiment` and the optimizer node's ``~/design_experiment`` both
read, so the two agree: the hypotheses and sensor noise (:func:`load_hypotheses`), the
weakly identified parameters of a grey-box fit (:func:`weak_parameters`) and the standard
2 s slew scored among the comparisons (:func:`load_slew`), the commands of the recordings
already made (:func:`prior_commands`) and what a design makes of them
(:func:`prepare_hypotheses`). Errors are :class:`ExperimentError` naming the file and field.
"""
from __future__ import annotations

import json
import math
import sys
from pathlib import Path

import numpy as np

from ..params import Params
from .hypotheses import ExperimentError, Hypothesis, default_hypotheses, hypotheses_from_report

#: The standard 2 s optimized slew, scored among the comparison commands; looked for in the
#: working directory, the source tree, then the installed share directory.
STANDARD_SLEW = Path("bags") / "designs" / "high_fidelity_90deg_2s.json"
STANDARD_SLEW_FILES = (STANDARD_SLEW, Path(__file__).resolve().parents[2] / STANDARD_SLEW,
                       Path(sys.prefix) / "share" / "flexlink_ros" / "designs"
                       / STANDARD_SLEW.name)

#: Relative standard error above which a fitted parameter counts as weakly identified.
WEAK_RELATIVE_STDERR = 0.10


def read_json(path: str | Path, what: str) -> dict:
    """A JSON object from ``path``; ExperimentError naming ``what`` (an option) otherwise."""
    try:
        doc = json.loads(Path(path).read_text())
    except FileNotFoundError:
        raise ExperimentError(f"{what} {path}: file not found") from None
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise ExperimentError(f"{what} {path}: not readable JSON ({exc})") from None
    if not isinstance(doc, dict):
        raise ExperimentError(f"{what} {path}: not a JSON object")
    return doc


def parse_effects(text: str | None) -> list[str] | None:
    """'a, b' -> ['a', 'b']; None or '' -> None (every library effect)."""
    if not text:
        return None
    return [e.strip() for e in text.split(",") if e.strip()] or None


def load_hypotheses(params: Params, report: str | Path | None = None,
                    effects: list[str] | None = None, what: str = "--report"
                    ) -> tuple[list[Hypothesis], dict[str, float]]:
    """(hypotheses, sensor noise) from a diagnosis report.json or from the model alone.

    With ``report``: its improved model and undecided candidates, its estimated noise. Without:
    the model and the library effects (``effects``, default all) at small magnitudes, the
    parameter file's sensor noise. Noise levels that are 0 or absent are left out (the design
    then uses :data:`flexlink_ros.experiment.DEFAULT_NOISE`).
    """
    if report and effects:
        raise ExperimentError("effects can only be chosen without a report (the report names "
                              "them)")
    if report:
        doc = read_json(report, what)
        hyps = hypotheses_from_report(doc, params)
        noise = {k: float(v) for k, v in (doc.get("noise") or {}).items()
                 if isinstance(v, (int, float)) and not isinstance(v, bool) and v > 0}
        return hyps, noise
    s = params.sensor
    noise = {k: v for k, v in (("theta", s.noise_theta), ("tip", s.noise_tip)) if v > 0}
    return default_hypotheses(params, effects), noise


def weak_parameters(identification: dict, what: str = "--identification") -> list[str]:
    """Dotted names a grey-box fit (`flexlink identify --json`, GreyBoxResult.to_dict) left
    weakly identified: marked not identifiable, or relative standard error above
    :data:`WEAK_RELATIVE_STDERR` (or none: not finite). Not identifiable ones first."""
    ident = identification.get("identifiable")
    rel = identification.get("relative_stderr") or {}
    if not isinstance(ident, dict):
        raise ExperimentError(f"{what}: no 'identifiable' table (not a grey-box result)")
    out = [n for n, ok in ident.items() if ok is False]
    for n, r in rel.items():
        if n in out or isinstance(r, bool):
            continue
        # None: JSON's form of a non-finite standard error (plain() writes NaN and inf so)
        if r is None or (isinstance(r, (int, float)) and (not math.isfinite(r)
                                                          or r > WEAK_RELATIVE_STDERR)):
            out.append(n)
    return out


def load_slew(path: str | Path | None, defaults: tuple[Path, ...] = (),
              what: str = "--standard-slew") -> np.ndarray | None:
    """theta_c samples of the standard optimized slew: ``path``, else the first of
    ``defaults`` that exists, else None."""
    if path and not Path(path).exists():
        raise ExperimentError(f"{what} {path}: file not found")
    for f in ([Path(path)] if path else list(defaults)):
        if f.exists():
            try:
                return np.asarray(json.loads(f.read_text())["theta_c"], dtype=float)
            except (OSError, ValueError, KeyError, TypeError):
                raise ExperimentError(f"{what} {f}: no 'theta_c' list") from None
    return None


def parse_paths(text: str | None) -> list[str]:
    """'a.bag, b' -> ['a.bag', 'b']; None or '' -> []."""
    return [p.strip() for p in (text or "").split(",") if p.strip()]


#: A prior bag starting further than this from theta = 0 (rad) is scored shifted (see
#: :func:`prior_commands`): worth a warning when an absolute-angle effect is a hypothesis.
SHIFT_WARN_RAD = 1e-3


def absolute_angle_effects(hypotheses) -> list[str]:
    """The effects among ``hypotheses`` (the ones they test, and those their models switch
    on) whose term depends on the absolute hub angle (``Effect.absolute_angle``: gravity,
    cogging), in library order."""
    from .. import effects as _effects
    named = set()
    for h in hypotheses:
        for alt in [h, *getattr(h, "alternatives", ())]:
            named.add(alt.effect)
            named.update(alt.params.effects)
    return [n for n in _effects.LIBRARY_ORDER
            if n in named and n in _effects.EFFECTS and _effects.EFFECTS[n].absolute_angle]


def prior_commands(bags: list[str], rate: float, what: str = "--prior-bags", *,
                   hypotheses=(), warn=None) -> list[np.ndarray]:
    """theta_c of each recorded bag (the ``command`` topic, on the servo tick grid), shifted
    to start at 0 (a design simulates every command from rest at 0; only gravity and cogging
    depend on the absolute angle, and those by a fraction of the travel).

    With ``warn`` (a callable taking one line), a bag that starts away from 0 (more than
    SHIFT_WARN_RAD) while an absolute-angle effect is among ``hypotheses`` is warned about,
    naming the bag, its start and the effects: what they predict for the shifted command is
    not what the recording saw.

    Raises ExperimentError naming the bag: unreadable, or recorded at another servo rate than
    ``rate`` (Hz, the model's).
    """
    from ..bags import read_recording
    from ..errors import FlexlinkError
    out = []
    for b in bags:
        try:
            rec = read_recording(b)
        except FlexlinkError as exc:
            raise ExperimentError(f"{what} {b}: {exc}") from None
        if abs(rec.rate - rate) > 1e-6 * rate:
            raise ExperimentError(f"{what} {b}: recorded at {rec.rate:g} Hz, the model's "
                                  f"servo runs at {rate:g} Hz")
        if len(rec.theta_c) < 2:
            raise ExperimentError(f"{what} {b}: fewer than 2 command samples")
        start = float(rec.theta_c[0])
        out.append(np.asarray(rec.theta_c, dtype=float) - start)
        if warn is not None and abs(start) > SHIFT_WARN_RAD:
            angle = absolute_angle_effects(hypotheses)
            if angle:
                warn(f"{what} {b}: starts at {math.degrees(start):.3g} deg and is scored "
                     f"shifted to 0, so {' and '.join(angle)} (which depend on the absolute "
                     "hub angle) predict for it what they would from 0, not what it recorded")
    return out


def prepare_hypotheses(hypotheses: list[Hypothesis], noise: dict[str, float], problem,
                       prior: list[np.ndarray] | None, from_report: bool
                       ) -> tuple[list[Hypothesis], dict | None]:
    """The hypotheses a design scores, after the recordings already made (``prior``).

    One home for what `flexlink experiment`, the optimizer node and the main job do: with a
    prior and the library hypotheses (not ``from_report``: a report's candidates carry their
    own fitted magnitudes), each effect moves to the largest magnitude the prior leaves
    undecided (:func:`~flexlink_ros.experiment.undetected_hypotheses`); with the detection
    criterion each effect becomes a family over the magnitude prior
    (:func:`~flexlink_ros.experiment.magnitude_prior`). Returns (hypotheses, the undecided
    magnitudes' table or None).
    """
    from .design import magnitude_prior, undetected_hypotheses
    if prior and problem.criterion == "d-optimal":
        raise ExperimentError("recordings already made (after the standard three, prior "
                              "bags): only with the discrimination or detection criterion")
    undecided = None
    if prior and not from_report:
        hypotheses, undecided = undetected_hypotheses(hypotheses, noise, problem, prior)
    if problem.criterion == "detection":
        hypotheses = magnitude_prior(hypotheses)
    return hypotheses, undecided
