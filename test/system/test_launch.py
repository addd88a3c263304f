"""The launch file for real Jazzy installs (skipped where the launch packages are missing)."""

import importlib.util
import os

import pytest
from repo_paths import REPO

LAUNCH = os.path.join(REPO, 'launch',
                      'pressure_adaptation.launch.py')


def test_launch_file_is_valid_python():
    with open(LAUNCH, encoding='utf-8') as stream:
        compile(stream.read(), LAUNCH, 'exec')


@pytest.mark.skipif(importlib.util.find_spec('launch') is None
                    or importlib.util.find_spec('launch_ros') is None,
                    reason='launch / launch_ros not importable (no PyPI wheels): '
                           'tested on real Jazzy installs only')
def test_launch_description_has_the_four_nodes():
    """simulator, estimator, and controller or planner (by condition on mode)."""
    spec = importlib.util.spec_from_file_location('launch_file', LAUNCH)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    description = module.generate_launch_description()
    nodes = [e for e in description.entities if type(e).__name__ == 'Node']
    assert len(nodes) == 4
