"""The topic tables list every topic of the interface with its type (ROS tier: it needs the
message types): the README's for one wheel, doc/vehicle_nodes.md's for the vehicle's own."""

from repo_paths import repo_path
from tyre_soil_ros import interfaces


def topic_table(page='README.md'):
    """{topic name: type} of a page's table under '## Topics'."""
    with open(repo_path(page), encoding='utf-8') as stream:
        text = stream.read()
    section = text.split('\n## Topics\n', 1)[1].split('\n## ', 1)[0]
    rows = [line.split('|') for line in section.splitlines() if line.startswith('| `')]
    return {cells[1].strip().strip('`'): cells[2].strip() for cells in rows}


def type_name(msg_type):
    """'pkg/Type' of a message class."""
    return f'{msg_type.__module__.split(".")[0]}/{msg_type.__name__}'


def test_every_topic_is_in_the_readme_table_with_its_type():
    topics = {v.name: type_name(v.type) for v in vars(interfaces).values()
              if isinstance(v, interfaces.Topic)}
    assert len(topics) >= 20
    wheel = topic_table()
    vehicle = topic_table('doc/vehicle_nodes.md')
    assert not set(wheel) & set(vehicle)
    assert all(name.startswith('vehicle/') for name in vehicle)
    assert {**wheel, **vehicle} == topics
