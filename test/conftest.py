"""Shared pytest fixtures."""

import os
import sys

import pytest

sys.path.insert(0, os.path.dirname(__file__))

from ros_helpers import next_domain_id  # noqa: E402


@pytest.fixture
def domain_id(monkeypatch):
    """A fresh ROS_DOMAIN_ID for this test, exported to the environment."""
    dom = next_domain_id()
    monkeypatch.setenv('ROS_DOMAIN_ID', str(dom))
    monkeypatch.setenv('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
    return dom


@pytest.fixture(scope='session')
def profiles():
    """The shipped soil library."""
    from tyre_soil_ros.core.profiles import load_profiles
    return load_profiles()
