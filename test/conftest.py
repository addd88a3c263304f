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


@pytest.hookimpl(hookwrapper=True)
def pytest_runtest_makereport(item, call):
    """Keep the node logs of a failed test: pytest keeps only its last three base
    directories, so a failure early in a long run would lose them. They are copied to
    ``build/test-failures/<test>`` (override with TEST_FAILURE_DIR) and the place is printed."""
    outcome = yield
    report = outcome.get_result()
    tmp = getattr(item, 'funcargs', {}).get('tmp_path')
    if report.when != 'call' or not report.failed or tmp is None or not os.path.isdir(tmp):
        return
    import re
    import shutil
    root = os.environ.get('TEST_FAILURE_DIR') or os.path.join(
        os.path.dirname(os.path.dirname(os.path.abspath(__file__))), 'build', 'test-failures')
    dest = os.path.join(root, re.sub(r'[^A-Za-z0-9_.-]+', '_', item.nodeid))
    shutil.rmtree(dest, ignore_errors=True)
    shutil.copytree(tmp, dest)
    report.sections.append(('node logs', f'copied to {dest}'))
