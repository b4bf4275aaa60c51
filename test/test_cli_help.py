"""`flexlink --help` and `flexlink <cmd> --help` import no heavy numerics (the time is in
benchmarks/bench_cli_help.py; here the behaviour: which modules get imported)."""
from __future__ import annotations

import json
import subprocess
import sys

import pytest

HEAVY = ("numpy", "scipy", "matplotlib", "numba", "rclpy", "rosbags", "mcap")
PROBE = """
import json, sys
from flexlink_ros.cli.main import build_parser, main
cmd = sys.argv[1:]
try:
    main(cmd + ["--help"])
except SystemExit as exc:
    code = exc.code
print(json.dumps({"code": code, "heavy": [m for m in %r if m in sys.modules]}))
""" % (HEAVY,)


def _subcommands() -> list[str]:
    from flexlink_ros.cli.main import build_parser
    parser = build_parser()
    action = next(a for a in parser._actions if a.dest == "subcommand")
    return sorted(action.choices)


@pytest.mark.parametrize("cmd", [""] + _subcommands())
def test_help_imports_no_heavy_module(cmd):
    argv = [sys.executable, "-c", PROBE] + ([cmd] if cmd else [])
    out = subprocess.run(argv, capture_output=True, text=True, timeout=120, check=True)
    res = json.loads(out.stdout.strip().splitlines()[-1])
    assert res["code"] == 0
    assert res["heavy"] == [], f"flexlink {cmd} --help imported {res['heavy']}"


def test_help_choices_mirror_their_homes():
    from flexlink_ros.cli import _choices
    from flexlink_ros.identification import DEFAULT_FREE
    from flexlink_ros.optimization import MODELS
    from flexlink_ros.optimization.baselines import BASELINES, BASES, MODE_CHOICES
    assert _choices.OPTIMIZATION_MODELS == tuple(MODELS)
    from flexlink_ros.optimization.robust import DEFAULT_COVERAGE
    assert _choices.ROBUST_DEFAULT_COVERAGE == DEFAULT_COVERAGE
    from flexlink_ros.experiment import ExperimentProblem
    assert _choices.EXPERIMENT_INTERVALS == ExperimentProblem().intervals
    assert _choices.EXPERIMENT_MAX_ITERATIONS == ExperimentProblem().max_iterations
    assert _choices.SHAPE_BASELINES == tuple(BASELINES)
    assert _choices.SHAPE_BASES == tuple(BASES)
    assert _choices.SHAPE_MODE_CHOICES == tuple(MODE_CHOICES)
    assert _choices.GREY_BOX_DEFAULT_FREE == tuple(DEFAULT_FREE)
    from flexlink_ros.optimization.problem import SlewProblem
    d = SlewProblem()
    assert _choices.SLEW_PROBLEM_DEFAULTS == {k: getattr(d, k)
                                              for k in _choices.SLEW_PROBLEM_DEFAULTS}


def test_optimization_package_names_resolve():
    import flexlink_ros.optimization as opt
    for name in opt.__all__:
        assert getattr(opt, name) is not None
    with pytest.raises(AttributeError):
        opt.no_such_name  # noqa: B018
