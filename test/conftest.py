"""Fixtures shared by the suite: a ROS domain of each test's own, and processes ended by pid."""

from __future__ import annotations

import fcntl
import os
import sys
from pathlib import Path

import pytest

from calib_rig.process import ProcessGroup

REPO = Path(__file__).resolve().parents[1]
PYTHON = sys.executable
_DOMAIN_LOCK_DIR = Path('/tmp/calib_rig_test_domains')
# Domains 1..100 fit Fast DDS's default port mapping with room for many participants.
_DOMAIN_RANGE = range(1, 101)


@pytest.fixture
def ros_domain_id():
    """A ROS_DOMAIN_ID no other test (of this run or any concurrent one) holds.

    The claim is an exclusive flock on a file per domain, held for the test's
    life, so two runs on one machine never hear each other.
    """
    _DOMAIN_LOCK_DIR.mkdir(exist_ok=True)
    start = os.getpid() % len(_DOMAIN_RANGE)
    for k in range(len(_DOMAIN_RANGE)):
        domain = _DOMAIN_RANGE[(start + k) % len(_DOMAIN_RANGE)]
        handle = open(_DOMAIN_LOCK_DIR / f'{domain}.lock', 'w')
        try:
            fcntl.flock(handle, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            handle.close()
            continue
        try:
            yield domain
        finally:
            handle.close()
        return
    pytest.fail('no free ROS domain id in 1..100: too many concurrent test processes')


@pytest.fixture
def ros_env(ros_domain_id):
    """The environment for a child process of this test: its own domain, localhost discovery."""
    env = dict(os.environ)
    env['ROS_DOMAIN_ID'] = str(ros_domain_id)
    env['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
    env['PYTHONUNBUFFERED'] = '1'
    return env


@pytest.fixture
def processes():
    """Start processes through this group; every one is ended by its pid at teardown."""
    group = ProcessGroup()
    try:
        yield group
    finally:
        group.stop_all(grace_s=3.0)
