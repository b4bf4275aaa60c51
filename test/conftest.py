"""Fixtures shared by the flexlink_ros tests.

Every ROS process a test starts must stay on loopback, in its own ROS domain,
with its logs out of ~/.ros, and must be stopped and reaped however the test
ends. rclpy is imported lazily (inside fixtures only) so that tests that need
no ROS still collect and run without the ROS wheels.

At configure time the session gets ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST,
no RMW_IMPLEMENTATION / ROS_STATIC_PEERS / ROS_DISCOVERY_SERVER, a ROS_LOG_DIR
(kept if already set, as `make test` does, else a fresh temp dir), the nodes' Fast DDS
profile (FASTRTPS_DEFAULT_PROFILES_FILE, unless a profile is named already),
AMENT_PREFIX_PATH=sys.prefix if unset, and a non-zero default ROS_DOMAIN_ID.

Fixtures
--------
ros_domain_id -> int
    A ROS_DOMAIN_ID in 1..101, different for each test of the session (and
    also exported into os.environ for the duration of the test). Only domains
    listed in FLEXLINK_TEST_DOMAINS (e.g. "40-60,70") if it is set, and only
    domains on which no DDS participant of this machine is found (its RTPS
    metatraffic port is bound), so a running user graph is never joined.
ros_env -> dict[str, str]
    A copy of os.environ for child processes: the test's ROS_DOMAIN_ID,
    ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST, no RMW_IMPLEMENTATION,
    PYTHONUNBUFFERED=1 and the interpreter's script folder first on PATH (so
    console scripts such as ``flexlink-plant`` can be named directly).
spawn -> Spawner
    ``spawn(argv, env=None, **popen_kw) -> subprocess.Popen`` starts a child in
    its own session, stdin from /dev/null, stdout/stderr into files in
    tmp_path (``proc.stdout_path``, ``proc.stderr_path``). ``env=None`` means
    ``ros_env``; an explicit env replaces it whole (``{**ros_env, ...}``).
    ``spawn.output(proc)`` returns both files' text for assertion messages,
    ``spawn.stop(proc) -> int`` stops one child now and returns its exit code.
    At teardown every child's process group gets SIGINT, then SIGTERM, then
    SIGKILL; after a SIGKILL ``fastdds shm clean`` removes stale shared memory.
ros_context -> rclpy.context.Context
    The default rclpy context, initialised with the test's domain id (rclpy's
    own signal handlers off, so Ctrl-C still reaches pytest) and shut down at
    teardown.

Tests using ``spawn`` or ``ros_context`` are marked ``ros`` automatically.
"""
from __future__ import annotations

import itertools
import os
import signal
import subprocess
import sys
import sysconfig
import tempfile
import time
import zlib
from pathlib import Path
from typing import Any, Sequence

import pytest

DOMAIN_ID_MIN = 1
DOMAIN_ID_MAX = 101  # highest domain id whose ports are safe on Linux
# Highest id FLEXLINK_TEST_DOMAINS may name: ROS 2 accepts up to 232 (RTPS ports below 65536);
# above 101 the ports lie in Linux's ephemeral range, so such ids are used only when named.
DOMAIN_ID_NAMED_MAX = 232

# Variables that would let DDS discovery leave loopback.
_NETWORK_VARS = ('ROS_STATIC_PEERS', 'ROS_DISCOVERY_SERVER')

SCRIPTS_DIR = Path(sysconfig.get_path('scripts'))


# --------------------------------------------------------------------------- #
# Session environment
# --------------------------------------------------------------------------- #

def pytest_configure(config: pytest.Config) -> None:
    """Fix the ROS environment before any test module can import rclpy."""
    os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
    os.environ.pop('RMW_IMPLEMENTATION', None)
    for name in _NETWORK_VARS:
        os.environ.pop(name, None)
    if not os.environ.get('ROS_LOG_DIR'):
        os.environ['ROS_LOG_DIR'] = tempfile.mkdtemp(prefix='flexlink-ros-log-')
    if not os.environ.get('AMENT_PREFIX_PATH'):
        os.environ['AMENT_PREFIX_PATH'] = sys.prefix
    # Tests that take no domain fixture still stay off the default domain 0.
    os.environ['ROS_DOMAIN_ID'] = str(free_domain(allowed_domains(os.environ.get(DOMAINS_ENV))))
    # The nodes' Fast DDS profile (more initial announcements, see flexlink_ros.nodes.dds) for
    # the test process's own participants and every child, unless one is named already.
    from flexlink_ros.nodes.dds import dds_profile_env
    os.environ.update(dds_profile_env(os.environ))


# Tests over real DDS depend on discovery and scheduling on a 2-core machine; one in a few
# hundred runs loses a start-up race (a late endpoint match). They get up to two reruns, and
# every rerun is listed in the summary (-raR, also under xdist), so a flake is visible and a
# real failure still fails three times in a row.
ROS_RERUNS = 2


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    reruns = config.pluginmanager.hasplugin('rerunfailures')
    for item in items:
        if {'spawn', 'ros_context'} & set(getattr(item, 'fixturenames', ())):
            item.add_marker(pytest.mark.ros)
            if reruns:
                item.add_marker(pytest.mark.flaky(reruns=ROS_RERUNS, reruns_delay=1))


@pytest.hookimpl(hookwrapper=True)
def pytest_runtest_makereport(item: pytest.Item, call: pytest.CallInfo):
    # Remembered so that `spawn` can print its children's output on failure.
    outcome = yield
    report = outcome.get_result()
    if report.when == 'call':
        item.stash[_CALL_FAILED] = report.failed


_CALL_FAILED = pytest.StashKey[bool]()


# --------------------------------------------------------------------------- #
# ROS domain ids
# --------------------------------------------------------------------------- #

class _DomainIds:
    """Hands out ROS domain ids from a list (1..101, or FLEXLINK_TEST_DOMAINS), in turn.

    Without xdist the start is derived from the pid, so two pytest sessions running at once
    are unlikely to overlap. Under xdist worker w of n owns every n-th id of the list
    (w, w+n, w+2n, ...) and takes another's only when all of its own are busy, so two workers
    do not use the same id at once (a graph inside a network namespace, test_multihost's, is
    invisible to domain_in_use).
    """

    def __init__(self) -> None:
        worker = os.environ.get('PYTEST_XDIST_WORKER', '')  # 'gw3'
        run_uid = os.environ.get('PYTEST_XDIST_TESTRUNUID')
        if worker[2:].isdigit() and run_uid:
            self._worker = int(worker[2:])
            self._workers = max(1, int(os.environ.get('PYTEST_XDIST_WORKER_COUNT', '1')))
            base = zlib.crc32(run_uid.encode())
        else:
            self._worker, self._workers = 0, 1
            base = os.getpid()
        self._base = base
        self._counter = itertools.count()

    def share(self, ids: list[int]) -> list[int]:
        """This worker's part of ``ids`` (all of them when fewer ids than workers)."""
        mine = ids[self._worker::self._workers]
        return mine or ids

    def candidates(self, ids: list[int]) -> list[int]:
        """This worker's ids from the next one in turn, then (all of those busy) the rest."""
        mine = self.share(ids)
        k = (self._base + next(self._counter)) % len(mine)
        return mine[k:] + mine[:k] + [d for d in ids if d not in mine]


_DOMAINS = _DomainIds()

#: FLEXLINK_TEST_DOMAINS="40-60" (or "40,41,45") limits the domains the tests use.
DOMAINS_ENV = 'FLEXLINK_TEST_DOMAINS'
PROBED_PARTICIPANTS = 8   # DDS participant slots checked per domain


def allowed_domains(text: str | None) -> set[int] | None:
    """The domain ids FLEXLINK_TEST_DOMAINS allows (None: all of 1..101; named ids may go up
    to 232)."""
    if not text or not text.strip():
        return None
    out: set[int] = set()
    for part in text.replace(' ', '').split(','):
        lo, _, hi = part.partition('-')
        try:
            a, b = int(lo), int(hi or lo)
        except ValueError:
            raise pytest.UsageError(f'{DOMAINS_ENV}={text!r}: expected ids or ranges '
                                    f'such as 40-60,70') from None
        out.update(d for d in range(a, b + 1) if DOMAIN_ID_MIN <= d <= DOMAIN_ID_NAMED_MAX)
    if not out:
        raise pytest.UsageError(f'{DOMAINS_ENV}={text!r}: no domain id in '
                                f'{DOMAIN_ID_MIN}..{DOMAIN_ID_NAMED_MAX}')
    return out


def domain_in_use(domain_id: int) -> bool:
    """True if a DDS participant of this machine is on ``domain_id``: its metatraffic unicast
    port (RTPS: 7400 + 250 d + 10 + 2 i for participant i) is bound. A user's graph on that
    domain is then never touched by a test."""
    import socket
    for i in range(PROBED_PARTICIPANTS):
        port = 7400 + 250 * domain_id + 10 + 2 * i
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as sock:
            try:
                sock.bind(('0.0.0.0', port))
            except OSError:
                return True
    return False


def free_domain(allowed: set[int] | None = None) -> int:
    """The next handed-out domain id that is allowed (default 1..101) and has no participant
    on it: one of this xdist worker's own ids unless every one of those is busy."""
    ids = sorted(allowed) if allowed is not None else list(range(DOMAIN_ID_MIN,
                                                                 DOMAIN_ID_MAX + 1))
    for domain_id in _DOMAINS.candidates(ids):
        if not domain_in_use(domain_id):
            return domain_id
    raise RuntimeError(f'no free ROS domain id (every allowed id has DDS participants; '
                       f'set {DOMAINS_ENV})')


@pytest.fixture
def ros_domain_id(monkeypatch: pytest.MonkeyPatch) -> int:
    """A ROS_DOMAIN_ID (1..101, within FLEXLINK_TEST_DOMAINS if set) with no DDS participant
    on it, for this test only; also set in os.environ."""
    domain_id = free_domain(allowed_domains(os.environ.get(DOMAINS_ENV)))
    monkeypatch.setenv('ROS_DOMAIN_ID', str(domain_id))
    return domain_id


@pytest.fixture
def ros_env(ros_domain_id: int) -> dict[str, str]:
    """Environment for ROS child processes of this test."""
    env = dict(os.environ)
    for name in ('RMW_IMPLEMENTATION', *_NETWORK_VARS):
        env.pop(name, None)
    env['ROS_DOMAIN_ID'] = str(ros_domain_id)
    env['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
    env['PYTHONUNBUFFERED'] = '1'
    # Node processes import the installed package, as the -P test process does: one numba
    # kernel cache for both, not a second one compiled from the source tree.
    env['PYTHONSAFEPATH'] = '1'
    env['PATH'] = os.pathsep.join([str(SCRIPTS_DIR), env.get('PATH', os.defpath)])
    return env


# --------------------------------------------------------------------------- #
# Child processes
# --------------------------------------------------------------------------- #

def _live_group_members(pgid: int) -> bool:
    """True if any non-zombie process is still in process group ``pgid``."""
    proc_root = Path('/proc')
    if not proc_root.is_dir():
        try:
            os.killpg(pgid, 0)
        except (ProcessLookupError, PermissionError):
            return False
        return True
    for stat in proc_root.glob('[0-9]*/stat'):
        try:
            text = stat.read_text()
        except OSError:
            continue
        # "pid (comm) state ppid pgrp ..."; comm may contain spaces/parens.
        fields = text[text.rfind(')') + 2:].split()
        if len(fields) > 2 and int(fields[2]) == pgid and fields[0] != 'Z':
            return True
    return False


def _signal_group(pgid: int, sig: int) -> None:
    try:
        os.killpg(pgid, sig)
    except (ProcessLookupError, PermissionError):
        pass


class Spawner:
    """Starts child processes for one test and always stops them."""

    sigint_timeout = 5.0
    sigterm_timeout = 3.0
    output_tail = 6000  # characters of each stream in output()

    def __init__(self, directory: Path, env: dict[str, str]) -> None:
        self._dir = directory
        self._env = env
        self.procs: list[subprocess.Popen] = []
        self.killed: list[subprocess.Popen] = []

    def __call__(self, argv: Sequence[Any], env: dict[str, str] | None = None,
                 **popen_kw: Any) -> subprocess.Popen:
        argv = [os.fspath(a) for a in argv]
        stem = f'{len(self.procs):02d}-{Path(argv[0]).name}'
        out_path = self._dir / f'{stem}.stdout'
        err_path = self._dir / f'{stem}.stderr'
        popen_kw.setdefault('stdin', subprocess.DEVNULL)
        popen_kw['start_new_session'] = True
        with open(out_path, 'wb') as out, open(err_path, 'wb') as err:
            popen_kw.setdefault('stdout', out)
            popen_kw.setdefault('stderr', err)
            proc = subprocess.Popen(argv, env=self._env if env is None else env, **popen_kw)
        proc.stdout_path = out_path
        proc.stderr_path = err_path
        self.procs.append(proc)
        return proc

    def output(self, proc: subprocess.Popen) -> str:
        """Both output files of ``proc`` (their tails), for assertion messages."""
        parts = [f'$ {" ".join(map(str, proc.args))}  (pid {proc.pid}, exit {proc.returncode})']
        for label, path in (('stdout', proc.stdout_path), ('stderr', proc.stderr_path)):
            try:
                text = path.read_text(errors='replace')
            except OSError as exc:
                text = f'<unreadable: {exc}>'
            if len(text) > self.output_tail:
                text = '...' + text[-self.output_tail:]
            parts.append(f'--- {label} ({path}) ---\n{text.rstrip()}')
        return '\n'.join(parts)

    def stop(self, proc: subprocess.Popen) -> int:
        """Stop ``proc`` and its process group now; returns its exit code."""
        self._stop([proc])
        return proc.returncode

    def stop_all(self) -> None:
        self._stop(self.procs)

    def _stop(self, procs: list[subprocess.Popen]) -> None:
        # A reaped leader with an empty group may have had its pid reused.
        pending = [p for p in procs if p.poll() is None or _live_group_members(p.pid)]
        for sig, timeout in ((signal.SIGINT, self.sigint_timeout),
                             (signal.SIGTERM, self.sigterm_timeout),
                             (signal.SIGKILL, None)):
            for proc in pending:
                _signal_group(proc.pid, sig)
            if sig == signal.SIGKILL:
                self.killed.extend(pending)
                for proc in pending:
                    proc.wait()
                break
            deadline = time.monotonic() + timeout
            while pending and time.monotonic() < deadline:
                pending = [p for p in pending
                           if p.poll() is None or _live_group_members(p.pid)]
                if pending:
                    time.sleep(0.02)
            if not pending:
                break

    def clean_shared_memory(self) -> None:
        """Remove Fast DDS shared-memory files that SIGKILLed processes left."""
        fastdds = SCRIPTS_DIR / 'fastdds'
        if not os.access(fastdds, os.X_OK):
            return
        env = dict(self._env)
        # The fastdds wrapper runs "python3" from PATH: make that this venv's.
        env['PATH'] = os.pathsep.join([str(SCRIPTS_DIR), env.get('PATH', os.defpath)])
        try:
            subprocess.run([str(fastdds), 'shm', 'clean'], env=env, timeout=30,
                           stdin=subprocess.DEVNULL, capture_output=True, check=False)
        except (OSError, subprocess.SubprocessError):
            pass


@pytest.fixture
def spawn(request: pytest.FixtureRequest, tmp_path: Path, ros_env: dict[str, str]):
    """``spawn(argv, env=None, **popen_kw) -> Popen``; see the module docstring."""
    spawner = Spawner(tmp_path, ros_env)
    try:
        yield spawner
    finally:
        spawner.stop_all()
        if spawner.killed:
            spawner.clean_shared_memory()
        if request.node.stash.get(_CALL_FAILED, False) or spawner.killed:
            for proc in spawner.procs:
                killed = ' (SIGKILLed)' if proc in spawner.killed else ''
                sys.stderr.write(f'\n{spawner.output(proc)}{killed}\n')


# --------------------------------------------------------------------------- #
# In-process rclpy
# --------------------------------------------------------------------------- #

@pytest.fixture
def ros_context(ros_domain_id: int):
    """rclpy's default context, initialised on this test's domain."""
    import rclpy
    from rclpy.signals import SignalHandlerOptions

    rclpy.init(domain_id=ros_domain_id, signal_handler_options=SignalHandlerOptions.NO)
    try:
        yield rclpy.get_default_context()
    finally:
        rclpy.try_shutdown()


def load_benchmark(name: str):
    """The module benchmarks/<name>.py (benchmarks are scripts, not a package), registered
    under its name so that its dataclasses and worker functions pickle."""
    import importlib.util
    spec = importlib.util.spec_from_file_location(
        name, Path(__file__).resolve().parent.parent / "benchmarks" / f"{name}.py")
    mod = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = mod
    spec.loader.exec_module(mod)
    return mod
