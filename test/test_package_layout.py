"""The package installs the ament_python layout that ament_index and `ros2 run` expect.

The checks against the installed prefix skip when flexlink_ros is not installed
in the running interpreter's prefix (tests run from a bare source tree), except
under ``make test`` (FLEXLINK_REQUIRE_INSTALLED=1), where they must run.
"""
from __future__ import annotations

import ast
import importlib.metadata
import importlib.util
import os
import subprocess
import sys
import sysconfig
import xml.etree.ElementTree as ET
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parent.parent
PACKAGE = 'flexlink_ros'
PREFIX = Path(sys.prefix)
SCRIPTS_DIR = Path(sysconfig.get_path('scripts'))
NODES = ('plant', 'servo', 'player', 'optimizer', 'recorder', 'bringup')
LAUNCHED_NODES = ('plant', 'servo', 'player', 'optimizer', 'recorder')
EXEC_DEPENDS = {
    'rclpy', 'std_msgs', 'sensor_msgs', 'geometry_msgs', 'trajectory_msgs',
    'std_srvs', 'rosgraph_msgs', 'python3-numpy', 'python3-scipy', 'python3-yaml',
}
CONSOLE_SCRIPTS = {
    'flexlink': 'flexlink_ros.cli.main:main',
    **{f'flexlink-{node}': f'flexlink_ros.nodes.{node}:main' for node in NODES},
}


def _installed_distribution() -> importlib.metadata.Distribution | None:
    """flexlink_ros's distribution if it is installed in this interpreter's prefix.

    Looks in the prefix's site-packages only, so that a flexlink_ros.egg-info
    left in the source tree (on sys.path when pytest runs from the checkout)
    neither counts as installed nor hides the installed one.
    """
    site = sysconfig.get_path('purelib')
    return next(iter(importlib.metadata.distributions(name=PACKAGE, path=[site])), None)


DIST = _installed_distribution()
if DIST is None and os.environ.get('FLEXLINK_REQUIRE_INSTALLED') == '1':
    raise RuntimeError(
        f'{PACKAGE} is not installed in {sys.prefix}, but FLEXLINK_REQUIRE_INSTALLED=1; '
        'run the tests through `make test`')
needs_install = pytest.mark.skipif(
    DIST is None,
    reason=f'{PACKAGE} is not installed in {sys.prefix} (running from the source tree); '
           '`make test` installs it into .venv first')


@pytest.fixture
def ament_prefix(monkeypatch: pytest.MonkeyPatch) -> Path:
    """AMENT_PREFIX_PATH pointing at this interpreter's prefix only."""
    pytest.importorskip('ament_index_python', reason='the ROS wheels are not installed')
    monkeypatch.setenv('AMENT_PREFIX_PATH', str(PREFIX))
    return PREFIX


# --------------------------------------------------------------------------- #
# Source tree
# --------------------------------------------------------------------------- #

def test_package_xml_is_format3_ament_python_with_runtime_depends():
    root = ET.parse(REPO / 'package.xml').getroot()
    assert root.tag == 'package'
    assert root.get('format') == '3'
    assert root.findtext('name') == PACKAGE
    assert root.findtext('version') == '0.1.0'
    assert root.findtext('license') == 'Apache-2.0'
    assert root.findtext('export/build_type') == 'ament_python'
    exec_depends = {e.text for e in root.findall('exec_depend')}
    assert EXEC_DEPENDS <= exec_depends, f'missing: {sorted(EXEC_DEPENDS - exec_depends)}'
    assert 'python3-pytest' in {e.text for e in root.findall('test_depend')}


def test_ament_index_marker_exists():
    assert (REPO / 'resource' / PACKAGE).is_file()


@pytest.mark.parametrize('node', NODES)
def test_ros2run_shim_is_executable_posix_sh(node):
    shim = REPO / 'scripts' / 'ros2run' / node
    assert shim.stat().st_mode & 0o777 == 0o755, oct(shim.stat().st_mode)
    text = shim.read_text()
    assert text.startswith('#!/bin/sh\n')
    assert f'flexlink-{node}' in text
    subprocess.run(['sh', '-n', str(shim)], check=True)


def test_launch_file_compiles_and_starts_every_node():
    path = REPO / 'launch' / 'flexlink.launch.py'
    tree = ast.parse(path.read_text(), filename=str(path))
    compile(tree, str(path), 'exec')
    functions = {n.name for n in ast.walk(tree) if isinstance(n, ast.FunctionDef)}
    assert 'generate_launch_description' in functions
    strings = {n.value for n in ast.walk(tree)
               if isinstance(n, ast.Constant) and isinstance(n.value, str)}
    assert {PACKAGE, 'namespace', 'flexlink', 'ros_params.yaml', 'wait_for_observers'} <= strings
    assert set(LAUNCHED_NODES) <= strings


# --------------------------------------------------------------------------- #
# Installed prefix
# --------------------------------------------------------------------------- #

@needs_install
def test_package_imports_from_installed_prefix_not_source_tree():
    if not (REPO / PACKAGE / '__init__.py').exists():
        pytest.skip(f'{PACKAGE}/__init__.py does not exist yet: nothing to import')
    spec = importlib.util.find_spec(PACKAGE)
    assert spec is not None and spec.origin is not None
    origin = Path(spec.origin).resolve()
    assert origin.is_relative_to(PREFIX.resolve()), (
        f'{PACKAGE} imported from {origin}, not from {PREFIX}: the source tree is '
        'on sys.path (run pytest with `python -P -m pytest` or via `make test`)')


@needs_install
def test_share_directory_has_package_xml_config_and_launch(ament_prefix):
    from ament_index_python.packages import get_package_share_directory

    share = Path(get_package_share_directory(PACKAGE))
    assert share == ament_prefix / 'share' / PACKAGE
    assert (share / 'package.xml').is_file()
    assert (share / 'launch' / 'flexlink.launch.py').is_file()
    # A wheel cannot hold an empty folder: config/ exists once a *.yaml does.
    if not any((REPO / 'config').glob('*.yaml')):
        pytest.skip('config/*.yaml not written yet, so share/flexlink_ros/config is absent')
    assert (share / 'config').is_dir()


@needs_install
def test_installed_share_files_match_the_source_tree(ament_prefix):
    """Catches a venv that was not reinstalled after the sources changed."""
    share = ament_prefix / 'share' / PACKAGE
    sources = [REPO / 'package.xml', *sorted((REPO / 'config').glob('*.yaml')),
               *sorted((REPO / 'launch').glob('*.py'))]
    for source in sources:
        installed = share / source.relative_to(REPO)
        assert installed.is_file(), f'{installed} missing: reinstall with `make venv`'
        assert installed.read_bytes() == source.read_bytes(), (
            f'{installed} differs from {source}: reinstall with `make venv`')


@needs_install
@pytest.mark.parametrize('node', NODES)
def test_ros2run_executable_is_installed(ament_prefix, node):
    from ament_index_python.packages import get_package_prefix

    prefix = Path(get_package_prefix(PACKAGE))
    exe = prefix / 'lib' / PACKAGE / node
    assert exe.is_file(), f'{exe} missing'
    assert os.access(exe, os.X_OK), f'{exe} is not executable (mode {oct(exe.stat().st_mode)})'
    # The shim execs ../../bin/flexlink-<node>, which pip must have created.
    target = exe.parent / '..' / '..' / 'bin' / f'flexlink-{node}'
    assert os.access(target, os.X_OK), f'{target} missing or not executable'


@needs_install
def test_console_scripts_are_declared():
    declared = {ep.name: ep.value for ep in DIST.entry_points if ep.group == 'console_scripts'}
    assert declared == CONSOLE_SCRIPTS


@needs_install
@pytest.mark.parametrize('script', sorted(CONSOLE_SCRIPTS))
def test_console_script_exists_in_venv_bin(script):
    path = SCRIPTS_DIR / script
    assert path.is_file(), f'{path} missing'
    assert os.access(path, os.X_OK), f'{path} is not executable'


@needs_install
def test_flexlink_help_runs():
    result = subprocess.run([str(SCRIPTS_DIR / 'flexlink'), '--help'], capture_output=True,
                            text=True, timeout=60, stdin=subprocess.DEVNULL)
    assert result.returncode == 0, result.stdout + result.stderr
    assert result.stdout.startswith('usage: flexlink'), result.stdout
