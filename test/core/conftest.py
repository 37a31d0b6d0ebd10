"""Fixtures of the core tests (helpers in core_synthetic.py)."""

import pytest

from calib_rig.core.plan import Plan
from calib_rig.core.spec import load_spec
from core_synthetic import SENSORS, SyntheticRun, plan_by_name, synthetic_run


@pytest.fixture(scope='session')
def default_plan() -> Plan:
    return plan_by_name('default')


@pytest.fixture(scope='session')
def short_plan() -> Plan:
    return plan_by_name('short')


@pytest.fixture(scope='session')
def thesis_plan() -> Plan:
    return plan_by_name('thesis_single_mounting')


@pytest.fixture(scope='session')
def adis_spec():
    return load_spec(SENSORS / 'adis16400.yaml')


@pytest.fixture(scope='session')
def default_run(default_plan) -> SyntheticRun:
    return synthetic_run(default_plan)


@pytest.fixture(scope='session')
def short_run(short_plan) -> SyntheticRun:
    return synthetic_run(short_plan, seed=11)
