"""The Fast DDS profiles (config/fastdds_profile.xml, the one bringup and the launch files give
the nodes; config/fastdds_udp_profile.xml, UDPv4 on loopback only): who sets them, what they
set, that Fast DDS loads them without an error, and that a node with the UDP-only profile
uses no shared memory and is heard."""

import os
import subprocess
import sys
import xml.etree.ElementTree as ET

import pytest
from ros_helpers import config_file, NodeProcess, next_domain_id, Peer, ros_env
from tyre_soil_ros import interfaces as itf
from tyre_soil_ros.bringup import DDS_PROFILES_VARIABLE, dds_profiles_file, node_environment

NS = {'f': 'http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles'}
PROFILE = config_file('fastdds_profile.xml')
UDP_PROFILE = config_file('fastdds_udp_profile.xml')
SHM_FILES = '/dev/shm/fastrtps_'
RANGE_VARIABLE = 'ROS_AUTOMATIC_DISCOVERY_RANGE'
#: The variables that give a node the UDP-only profile (doc/robustness.md, "A restarted node
#: that hears nothing"): under LOCALHOST rmw_fastrtps would replace its transports.
UDP_ONLY = {DDS_PROFILES_VARIABLE: UDP_PROFILE, RANGE_VARIABLE: 'SYSTEM_DEFAULT'}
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


def test_the_udp_profile_is_the_loop_profile_over_udpv4_on_loopback_only():
    root = ET.parse(UDP_PROFILE).getroot()
    profiles = root.find('f:profiles', NS)
    transports = profiles.findall('f:transport_descriptors/f:transport_descriptor', NS)
    assert [t.find('f:type', NS).text for t in transports] == ['UDPv4']
    assert [a.text for a in transports[0].findall('f:interfaceWhiteList/f:address', NS)] \
        == ['127.0.0.1']
    participants = profiles.findall('f:participant', NS)
    assert [p.get('is_default_profile') for p in participants] == ['true']
    rtps = participants[0].find('f:rtps', NS)
    assert rtps.find('f:useBuiltinTransports', NS).text == 'false'
    assert [t.text for t in rtps.findall('f:userTransports/f:transport_id', NS)] \
        == [transports[0].find('f:transport_id', NS).text]
    builtin = rtps.find('f:builtin', NS)
    for name in ('metatrafficUnicastLocatorList', 'initialPeersList'):
        assert [a.text for a in builtin.findall(f'f:{name}/f:locator/f:udpv4/f:address', NS)] \
            == ['127.0.0.1'], name
    assert builtin.find('f:metatrafficMulticastLocatorList', NS) is None
    # The loop profile's one setting, the same.
    loop = ET.parse(PROFILE).getroot().find(
        'f:profiles/f:participant/f:rtps/f:builtin/f:discovery_config', NS)
    assert _settings(builtin.find('f:discovery_config', NS)) == _settings(loop)


def _settings(element):
    """(tag, text) of every element under ``element``, in order, without whitespace."""
    return [(e.tag, (e.text or '').strip()) for e in element.iter()]


def _participant(profile, **extra):
    env = ros_env(next_domain_id(), **{DDS_PROFILES_VARIABLE: profile, **extra})
    return subprocess.run([sys.executable, '-c', PARTICIPANT], env=env, capture_output=True,
                          text=True, timeout=120, check=False)


@pytest.mark.parametrize('profile, extra', [(PROFILE, {}),
                                            (UDP_PROFILE, UDP_ONLY)],
                         ids=['loop', 'udp'])
def test_fast_dds_loads_the_profile_without_an_error(tmp_path, profile, extra):
    extra = {k: v for k, v in extra.items() if k != DDS_PROFILES_VARIABLE}
    out = _participant(profile, **extra)
    assert out.returncode == 0 and 'made' in out.stdout, out.stdout + out.stderr
    # (Fast DDS logs its XML parser's errors to stdout.)
    assert 'XMLPARSER' not in out.stdout + out.stderr, out.stdout + out.stderr
    # The check sees an error when there is one: the same profile with a misspelt element.
    broken = tmp_path / 'broken.xml'
    broken.write_text(open(profile, encoding='utf-8').read().replace(
        'leaseAnnouncement>', 'leaseAnnouncment>'), encoding='utf-8')
    out = _participant(str(broken), **extra)
    assert 'XMLPARSER' in out.stdout + out.stderr


def _shm_mappings(pid):
    with open(f'/proc/{pid}/maps', encoding='utf-8') as stream:
        return sum(SHM_FILES in line for line in stream)


def _udp_addresses(pid):
    """The local IPv4 addresses of the process's UDP sockets (/proc/net/udp by inode)."""
    inodes = set()
    for fd in os.listdir(f'/proc/{pid}/fd'):
        try:
            target = os.readlink(f'/proc/{pid}/fd/{fd}')
        except OSError:
            continue
        if target.startswith('socket:['):
            inodes.add(target[8:-1])
    with open('/proc/net/udp', encoding='ascii') as stream:
        rows = [line.split() for line in stream.readlines()[1:]]
    return {'.'.join(str(b) for b in reversed(bytes.fromhex(row[1].split(':')[0])))
            for row in rows if row[9] in inodes}


@pytest.mark.parametrize('udp_only', [True, False], ids=['udp_profile', 'plain_localhost'])
def test_a_node_with_the_udp_profile_uses_no_shared_memory_and_is_heard(udp_only):
    """The simulator: with the UDP-only profile's variables (:data:`UDP_ONLY`) it maps no
    /dev/shm/fastrtps_* file, its UDP sockets are on 127.0.0.1 only, and a peer with plain
    localhost discovery (shared memory + UDPv4, the test's own) receives its wheel samples;
    with localhost discovery and the loop's profile (the check's counter-case) rmw_fastrtps
    gives it shared memory."""
    domain_id = next_domain_id()
    extra = UDP_ONLY if udp_only else {DDS_PROFILES_VARIABLE: PROFILE}
    with NodeProcess('simulator', [], domain_id, env=extra) as sim, Peer(domain_id) as peer:
        got = peer.collect(itf.WHEEL_SENSOR.name, itf.WHEEL_SENSOR.type, itf.WHEEL_SENSOR.qos)
        # Generous: a node's start-up takes seconds on a loaded machine.
        assert peer.spin_until(lambda: len(got) >= 10 or not sim.alive(), 90.0) and got, \
            'no wheel samples from the simulator'
        assert sim.alive()
        maps, addresses = _shm_mappings(sim.proc.pid), _udp_addresses(sim.proc.pid)
    if udp_only:
        assert maps == 0
        assert addresses == {'127.0.0.1'}
    else:
        assert maps > 0
