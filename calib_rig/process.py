"""Start and stop the cell's processes by pid: what ros2 launch would have given, kept small.

Each child runs in its own session (process group) so that a stop reaches
whatever it started too. Stopping is SIGINT (rclpy's clean shutdown), then
SIGTERM, then SIGKILL, each after a grace period.
"""

from __future__ import annotations

import ctypes
import fcntl
import os
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO

# Set by the cell runner in the environment of each process it starts: the runner's pid.
RUNNER_PID_ENV = 'CALIB_RIG_RUNNER_PID'
_PR_SET_PDEATHSIG = 1   # linux/prctl.h


def end_with_runner() -> None:
    """In a process the cell runner started: be sent SIGTERM (a clean stop) when the runner dies.

    A runner killed outright (SIGKILL, the OOM killer) cannot stop its children; without this the motor
    node would go on turning the table with nobody watching and the recorder would hold the bag open.
    Linux's PR_SET_PDEATHSIG does it in the kernel. The variable is taken out of the environment so that
    a process this one starts is not tied to the runner; started by anyone else, nothing changes.
    """
    runner_pid = os.environ.pop(RUNNER_PID_ENV, '')
    if not runner_pid.isdigit() or not sys.platform.startswith('linux'):
        return
    libc = ctypes.CDLL(None, use_errno=True)
    if libc.prctl(_PR_SET_PDEATHSIG, int(signal.SIGTERM), 0, 0, 0) != 0:
        return
    if os.getppid() != int(runner_pid):   # the runner died before the request was in place
        os.kill(os.getpid(), signal.SIGTERM)


@dataclass
class ManagedProcess:
    name: str
    popen: subprocess.Popen
    log_path: str | None = None

    @property
    def pid(self) -> int:
        return self.popen.pid

    def alive(self) -> bool:
        return self.popen.poll() is None


def _signal_group(pid: int, sig: int) -> None:
    try:
        os.killpg(pid, sig)
    except (ProcessLookupError, PermissionError):
        pass


def stop_process(proc: ManagedProcess, *, grace_s: float = 5.0) -> int | None:
    """End one process and its group by pid; returns its exit code."""
    for sig in (signal.SIGINT, signal.SIGTERM, signal.SIGKILL):
        if not proc.alive():
            break
        _signal_group(proc.pid, sig)
        try:
            proc.popen.wait(timeout=grace_s)
        except subprocess.TimeoutExpired:
            continue
    # The leader may be gone while children of its group linger.
    _signal_group(proc.pid, signal.SIGKILL)
    return proc.popen.poll()


@dataclass
class ProcessGroup:
    """Processes started together and stopped together, newest first."""

    processes: list[ManagedProcess] = field(default_factory=list)

    def start(self, name: str, argv: Sequence[str], *, env: Mapping[str, str] | None = None,
              log_path: str | None = None, cwd: str | None = None,
              stdout=None, stderr=None, stdin=None) -> ManagedProcess:
        log_file = open(log_path, 'ab') if log_path else None
        try:
            popen = subprocess.Popen(
                list(argv), env=dict(env) if env is not None else None, cwd=cwd,
                stdin=subprocess.DEVNULL if stdin is None else stdin,
                stdout=log_file if log_file else stdout,
                stderr=subprocess.STDOUT if log_file else stderr,
                start_new_session=True)
        finally:
            if log_file:
                log_file.close()
        proc = ManagedProcess(name=name, popen=popen, log_path=log_path)
        self.processes.append(proc)
        return proc

    def first_dead(self) -> ManagedProcess | None:
        return next((p for p in self.processes if not p.alive()), None)

    def stop_all(self, *, grace_s: float = 5.0) -> dict[str, int | None]:
        codes = {}
        for proc in reversed(self.processes):
            codes[proc.name] = stop_process(proc, grace_s=grace_s)
        return codes

    def wait_any(self, timeout_s: float, *, poll_s: float = 0.05) -> ManagedProcess | None:
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            dead = self.first_dead()
            if dead is not None:
                return dead
            time.sleep(poll_s)
        return None


DOMAIN_LOCK_DIR = Path('/tmp/calib_rig_test_domains')
# Domains 1..100 fit Fast DDS's default port mapping with room for many participants.
DOMAIN_RANGE = range(1, 101)


def claim_ros_domain(*, seed: int | None = None) -> tuple[int, IO]:
    """A ROS_DOMAIN_ID no other holder on this machine has: an exclusive flock on a file per domain.

    The id is the caller's while the returned handle stays open; tests and benchmarks
    each claim one, so two runs on one machine never hear each other.
    """
    DOMAIN_LOCK_DIR.mkdir(exist_ok=True)
    start = (os.getpid() if seed is None else seed) % len(DOMAIN_RANGE)
    for k in range(len(DOMAIN_RANGE)):
        domain = DOMAIN_RANGE[(start + k) % len(DOMAIN_RANGE)]
        handle = open(DOMAIN_LOCK_DIR / f'{domain}.lock', 'w')
        try:
            fcntl.flock(handle, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            handle.close()
            continue
        return domain, handle
    raise RuntimeError(f'no free ROS domain id in {DOMAIN_RANGE.start}..{DOMAIN_RANGE.stop - 1}: '
                       'too many concurrent test processes')


_RANGE = 'ROS_AUTOMATIC_DISCOVERY_RANGE'
_PEERS = 'ROS_STATIC_PEERS'
_TRANSPORTS = 'FASTDDS_BUILTIN_TRANSPORTS'
# Fast DDS reads the XML file this names once per process, at its first participant, and makes its
# default participant profile that of every participant the process makes.
DDS_PROFILES_ENV = 'FASTRTPS_DEFAULT_PROFILES_FILE'
# The private domain's profile: shared memory only, with queues deep enough that a process left
# unscheduled for a second loses no best-effort sample (the file says what was measured).
PRIVATE_SHM_PROFILE = Path(__file__).resolve().parents[1] / 'config' / 'dds' / 'private_shm.xml'

# The cell's private DDS domain, per transport (calib_rig.nodes.gateway --private-transport): the variables
# every process on it needs; None removes the variable. Shared memory only: no socket, so no other host.
# (FASTDDS_BUILTIN_TRANSPORTS=SHM says the same as the profile; it stays for a process that has no profile.)
PRIVATE_ENVIRONMENTS: dict[str, dict[str, str | None]] = {
    'shm': {_RANGE: 'SYSTEM_DEFAULT', _TRANSPORTS: 'SHM', _PEERS: None, DDS_PROFILES_ENV: str(PRIVATE_SHM_PROFILE)},
    'localhost': {_RANGE: 'LOCALHOST', _TRANSPORTS: 'DEFAULT', _PEERS: None, DDS_PROFILES_ENV: None},
}

SHM_DIR = Path('/dev/shm')
# Fast DDS's port numbers: 7400 + 250 domain + offset (RTPS's defaults); a domain's are its 250.
_PORT_BASE, _DOMAIN_GAIN = 7400, 250


def remove_shared_memory_ports(domain: int) -> int:
    """Remove the shared-memory port files of ``domain`` that earlier processes left; how many went.

    Fast DDS leaves a process's ports in /dev/shm when it ends and opens one that exists as it is,
    with the queue it was made with: a domain once used with the builtin queues (512 descriptors)
    keeps them for later processes, whatever their profile. For a domain claimed for a run (nobody
    else is on it) the runner removes them first, so its processes make their ports anew.
    """
    first = _PORT_BASE + _DOMAIN_GAIN * domain
    removed = 0
    for path in SHM_DIR.glob('*fastrtps_port*'):
        digits = path.name.split('fastrtps_port', 1)[1].split('_', 1)[0]
        if digits.isdigit() and first <= int(digits) < first + _DOMAIN_GAIN:
            try:
                path.unlink()
                removed += 1
            except FileNotFoundError:
                pass
    return removed


def private_environment(transport: str = 'shm') -> dict[str, str | None]:
    """The variables every process on the private domain needs to meet the gateway (None: unset it)."""
    return dict(PRIVATE_ENVIRONMENTS[transport])


def apply_environment(env: dict[str, str], overrides: Mapping[str, str | None]) -> dict[str, str]:
    """``env`` with ``overrides`` applied (None removes a variable): for a child process's environment."""
    out = dict(env)
    for key, value in overrides.items():
        if value is None:
            out.pop(key, None)
        else:
            out[key] = value
    return out


def stop_on_signals() -> threading.Event:
    """An Event set by SIGINT and SIGTERM: for a loop that spins rclpy itself.

    Raising KeyboardInterrupt from a signal handler lands wherever the main thread is, also inside
    rclpy's executor between taking a handle and giving it back; the node's destroy_node() then
    waits for that handle for ever (a gateway and a test listener hung so after SIGINT). The loop
    checks the Event between its spin_once calls instead, and the shutdown runs on a clean stack.
    """
    stop = threading.Event()
    for signum in (signal.SIGINT, signal.SIGTERM):
        signal.signal(signum, lambda _signum, _frame: stop.set())
    return stop
