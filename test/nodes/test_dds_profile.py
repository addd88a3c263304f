"""The Fast DDS profile bringup and the launch files give the nodes (config/fastdds_profile.xml):
who sets it, what it sets, and that Fast DDS loads it without an error."""

import os
import subprocess
import sys
import xml.etree.ElementTree as ET

from ros_helpers import config_file, next_domain_id, ros_env
from tyre_soil_ros.bringup import DDS_PROFILES_VARIABLE, dds_profiles_file, node_environment

NS = {'f': 'http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles'}
PROFILE = config_file('fastdds_profile.xml')
#: A participant, made the way every node makes one; Fast DDS reads the profile then.
PARTICIPANT = ('import rclpy; rclpy.init(); node = rclpy.create_node("profile_check"); '
               'node.destroy_node(); rclpy.shutdown(); print("made")')


def test_the_nodes_get_the_shipped_profile_unless_the_user_set_one(tmp_path):
    env = node_environment({'PATH': os.environ.get('PATH', '')})
    assert os.path.basename(env[DDS_PROFILES_VARIABLE]) == 'fastdds_profile.xml'
    assert os.path.isfile(env[DDS_PROFILES_VARIABLE])
    own = str(tmp_path / 'mine.xml')
    assert node_environment({DDS_PROFILES_VARIABLE: own})[DDS_PROFILES_VARIABLE] == own
    assert dds_profiles_file({DDS_PROFILES_VARIABLE: own}) == own
    # An empty value is no file: the shipped one.
    assert dds_profiles_file({DDS_PROFILES_VARIABLE: ''}) == env[DDS_PROFILES_VARIABLE]


def test_the_profile_sets_only_the_participant_announcement_period():
    root = ET.parse(PROFILE).getroot()
    profiles = root.find('f:profiles', NS)
    participants = profiles.findall('f:participant', NS)
    assert [p.get('is_default_profile') for p in participants] == ['true']
    assert len(list(profiles)) == 1               # no writer, reader or transport profile
    discovery = participants[0].find('f:rtps/f:builtin/f:discovery_config', NS)
    assert [child.tag.split('}')[1] for child in discovery] == ['leaseAnnouncement']
    period = discovery.find('f:leaseAnnouncement', NS)
    seconds = int(period.find('f:sec', NS).text) + int(period.find('f:nanosec', NS).text) / 1e9
    # Fast DDS's leaseDuration (kept at its default, 20 s) must exceed the period.
    assert seconds == 0.5 and seconds < 20.0


def _participant(profile):
    env = ros_env(next_domain_id(), **{DDS_PROFILES_VARIABLE: profile})
    return subprocess.run([sys.executable, '-c', PARTICIPANT], env=env, capture_output=True,
                          text=True, timeout=120, check=False)


def test_fast_dds_loads_the_profile_without_an_error(tmp_path):
    out = _participant(PROFILE)
    assert out.returncode == 0 and 'made' in out.stdout, out.stdout + out.stderr
    # (Fast DDS logs its XML parser's errors to stdout.)
    assert 'XMLPARSER' not in out.stdout + out.stderr, out.stdout + out.stderr
    # The check sees an error when there is one: the same profile with a misspelt element.
    broken = tmp_path / 'broken.xml'
    broken.write_text(open(PROFILE, encoding='utf-8').read().replace(
        'leaseAnnouncement>', 'leaseAnnouncment>'), encoding='utf-8')
    out = _participant(str(broken))
    assert 'XMLPARSER' in out.stdout + out.stderr
