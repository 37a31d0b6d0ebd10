"""Shared by the replay tests: the committed fixtures, and the bag tests' helpers (tree_hash, copy_prefix)."""

from __future__ import annotations

import sys
from pathlib import Path

import pytest
import yaml

REPO = Path(__file__).resolve().parents[2]
DATA = REPO / 'test' / 'data'
FIXTURES = ('two_legs', 'single_mounting', 'out_of_spec_fail')
sys.path.insert(0, str(REPO / 'test' / 'bag'))   # bag_helpers: tree_hash, copy_prefix, ...


def fixture_bag(name: str) -> Path:
    return DATA / name / 'bag'


def expected(name: str) -> dict:
    return yaml.safe_load((DATA / name / 'expected.yaml').read_text())


@pytest.fixture(params=FIXTURES)
def fixture_name(request) -> str:
    return request.param
