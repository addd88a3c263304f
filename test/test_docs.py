"""The README documents every topic of the contract and every parameter of every node."""

import os

import pytest

from tyre_soil_ros import controller_node, estimator_node, interfaces, simulator_node

README = os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), 'README.md')


@pytest.fixture(scope='module')
def readme():
    with open(README, encoding='utf-8') as stream:
        return stream.read()


def test_every_topic_is_in_the_readme(readme):
    topics = [v[0] for v in vars(interfaces).values()
              if isinstance(v, tuple) and len(v) == 3 and isinstance(v[1], type)]
    assert len(topics) >= 18
    missing = [t for t in topics if f'`{t}`' not in readme]
    assert not missing


@pytest.mark.parametrize('module', [simulator_node, estimator_node, controller_node])
def test_every_parameter_is_in_the_readme(readme, module):
    missing = [p.name for p in module.SCHEMA if f'`{p.name}`' not in readme]
    assert not missing


def test_readme_parameter_tables_match_the_schemas(readme):
    import importlib.util
    path = os.path.join(os.path.dirname(README), 'doc', 'update_readme.py')
    spec = importlib.util.spec_from_file_location('update_readme', path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    assert module.render(readme, module.tables()) == readme, \
        'README.md is out of date: run python doc/update_readme.py'
