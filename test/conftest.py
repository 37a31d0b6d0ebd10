"""Fixtures shared by the suite: a ROS domain of each test's own, and processes ended by pid."""

from __future__ import annotations

import os
import sys
from pathlib import Path

import pytest

from calib_rig.process import ProcessGroup, claim_ros_domain

REPO = Path(__file__).resolve().parents[1]
PYTHON = sys.executable


@pytest.fixture
def ros_domain_id():
    """A ROS_DOMAIN_ID no other test (of this run or any concurrent one) holds, for the test's life."""
    try:
        domain, handle = claim_ros_domain()
    except RuntimeError as exc:
        pytest.fail(str(exc))
    try:
        yield domain
    finally:
        handle.close()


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
