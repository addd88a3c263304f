"""Bad configuration, with the real executables (issue 8).

* Runtime parameters: for each node at least eight classes of invalid values (wrong type,
  NaN, +inf, below the minimum, above the maximum, an inconsistent pair, an unknown choice or
  soil profile, read-only, undeclared, deletion) are rejected across processes with a reason
  naming the parameter and the bound, and the old values stay; a multi-parameter request
  (``set_parameters_atomically``) is all or nothing.
* Soil-profile files: broken files are rejected at start-up (simulator and estimator exit
  non-zero, their output names file, profile and key), and a failed runtime reload keeps the
  old profile.
"""

import subprocess

import pytest
from rcl_interfaces.msg import Parameter as ParameterMsg
from rclpy.parameter import Parameter
from rclpy.parameter_client import AsyncParameterClient

from ros_helpers import executable, NodeProcess, Peer, REACT_TIMEOUT_S, ros_env, START_TIMEOUT_S
from test_robustness_inputs import Diagnostics

# Start-up, then parameter requests (ros_helpers: timeouts from measured start-up).
pytestmark = [pytest.mark.ros, pytest.mark.timeout(START_TIMEOUT_S + 4 * REACT_TIMEOUT_S)]

NAN, INF = float('nan'), float('inf')


class Params:
    """Remote parameters of one node process, through AsyncParameterClient."""

    def __init__(self, peer, node):
        self.peer = peer
        self.node = node
        self.client = AsyncParameterClient(peer.node, node)
        assert self.client.wait_for_services(timeout_sec=START_TIMEOUT_S), \
            f'{node} parameter services'
        # wait_for_services sees the node's request readers; the node's reply writer may not
        # have matched our reply reader yet, and rmw_fastrtps then drops the reply ("failed to
        # send response (timeout): client will not receive response"; ros2/rmw_fastrtps#467,
        # seen once in CI here). Harmless calls of each service, repeated until one is
        # answered, make sure both directions are matched before the test's own requests.
        for call in (lambda: self.client.get_parameters(['use_sim_time']),
                     lambda: self.client.set_parameters([]),
                     lambda: self.client.set_parameters_atomically([])):
            for _ in range(10):
                future = call()
                if self.peer.spin_until(future.done, 2.0):
                    break
            assert future.done(), f'{node}: parameter service never answered'

    def _wait(self, future):
        self.peer.spin_until(future.done, REACT_TIMEOUT_S)
        assert future.done(), f'{self.node}: parameter service timed out'
        return future.result()

    def get(self, names):
        values = self._wait(self.client.get_parameters(list(names))).values
        return {n: Parameter.from_parameter_msg(_msg(n, v)).value for n, v in zip(names, values)}

    def set_atomically(self, params):
        return self._wait(self.client.set_parameters_atomically(params)).result

    def set_each(self, params):
        return self._wait(self.client.set_parameters(params)).results


def _msg(name, value):
    return ParameterMsg(name=name, value=value)


def undeclare(name):
    """A parameter with type NOT_SET: a request to delete it."""
    return Parameter(name, Parameter.Type.NOT_SET, None)


# (parameters, words the reason must contain). Every row is one class of invalid value.
SIMULATOR_CASES = [
    ('wrong type', [Parameter('load_n', value='heavy')], ['load_n', 'type']),
    ('integer for a double', [Parameter('load_n', value=5)], ['load_n', 'type']),
    ('NaN', [Parameter('load_n', value=NAN)], ['load_n']),
    ('+inf', [Parameter('real_time_factor', value=INF)], ['real_time_factor']),
    ('below minimum', [Parameter('command_timeout_s', value=0.0)],
     ['command_timeout_s', '0.001']),
    ('above maximum', [Parameter('ctis_max_kpa', value=900.0)], ['ctis_max_kpa', '700']),
    ('inconsistent pair', [Parameter('ctis_min_kpa', value=500.0),
                           Parameter('ctis_max_kpa', value=400.0)],
     ['ctis_min_kpa', 'ctis_max_kpa']),
    ('nominal outside the pair', [Parameter('nominal_pressure_kpa', value=90.0)],
     ['nominal_pressure_kpa', 'ctis_min_kpa']),
    ('unknown soil profile', [Parameter('soil_profile', value='moon_dust')], ['moon_dust']),
    ('unknown choice', [Parameter('load_scenario', value='bumpy')],
     ['load_scenario', 'constant']),
    ('unknown profile in a list', [Parameter('terrain_sequence', value=['2.0:moon_dust'])],
     ['moon_dust']),
    ('rate above the step rate', [Parameter('wheel_rate_hz', value=5000.0)],
     ['wheel_rate_hz', '1000']),
    ('read-only', [Parameter('internal_step_s', value=0.002)], ['internal_step_s', 'read-only']),
    ('undeclared', [Parameter('no_such_parameter', value=1.0)], ['undeclared']),
    ('deletion', [undeclare('load_n')], ['load_n', 'undeclared']),
]
SIMULATOR_WATCH = ['load_n', 'real_time_factor', 'command_timeout_s', 'ctis_min_kpa',
                   'ctis_max_kpa', 'nominal_pressure_kpa', 'soil_profile', 'load_scenario',
                   'terrain_sequence', 'wheel_rate_hz', 'internal_step_s']

ESTIMATOR_CASES = [
    ('wrong type', [Parameter('gate_chi2', value='high')], ['gate_chi2', 'type']),
    ('bool for a double', [Parameter('accel_noise', value=True)], ['accel_noise', 'type']),
    ('NaN', [Parameter('accel_noise', value=NAN)], ['accel_noise']),
    ('-inf', [Parameter('stiffness_walk', value=-INF)], ['stiffness_walk']),
    ('below minimum', [Parameter('gate_chi2', value=0.5)], ['gate_chi2', '1']),
    ('above maximum', [Parameter('nis_alpha', value=0.9)], ['nis_alpha', '0.5']),
    ('integer below minimum', [Parameter('nis_window', value=2)], ['nis_window', '10']),
    ('inconsistent pair', [Parameter('sensor_timeout_s', value=0.8),
                           Parameter('invalid_after_s', value=0.6)],
     ['sensor_timeout_s', 'invalid_after_s']),
    ('unknown soil profile', [Parameter('nominal_profile', value='moon_dust')],
     ['nominal_profile', 'moon_dust']),
    ('read-only', [Parameter('tyre', value='hmmwv')], ['tyre', 'read-only']),
    ('read-only file', [Parameter('soil_profile_file', value='/nonexistent.yaml')],
     ['soil_profile_file', 'read-only']),
    ('undeclared', [Parameter('no_such_parameter', value=1.0)], ['undeclared']),
    ('deletion', [undeclare('gate_chi2')], ['gate_chi2', 'undeclared']),
]
ESTIMATOR_WATCH = ['gate_chi2', 'accel_noise', 'stiffness_walk', 'nis_alpha', 'nis_window',
                   'sensor_timeout_s', 'invalid_after_s', 'nominal_profile', 'tyre',
                   'soil_profile_file']

CONTROLLER_CASES = [
    ('wrong type', [Parameter('kp', value='fast')], ['kp', 'type']),
    ('string for a bool', [Parameter('automatic', value='yes')], ['automatic', 'type']),
    ('NaN', [Parameter('ki', value=NAN)], ['ki']),
    ('+inf', [Parameter('kd', value=INF)], ['kd']),
    ('below minimum', [Parameter('kp', value=-5.0)], ['kp', '0']),
    ('above maximum', [Parameter('force_max_n', value=2e6)], ['force_max_n', '1000000']),
    ('inconsistent pair', [Parameter('ctis_min_kpa', value=600.0),
                           Parameter('ctis_max_kpa', value=300.0)],
     ['ctis_min_kpa', 'ctis_max_kpa']),
    ('unknown choice', [Parameter('anti_windup', value='clamp')], ['anti_windup', 'clamp']),
    ('unknown mode', [Parameter('mode', value='sideways')], ['mode', 'deflection']),
    ('read-only', [Parameter('watchdog_period_s', value=0.01)],
     ['watchdog_period_s', 'read-only']),
    ('undeclared', [Parameter('no_such_parameter', value=1.0)], ['undeclared']),
    ('deletion', [undeclare('kp')], ['kp', 'undeclared']),
]
CONTROLLER_WATCH = ['kp', 'ki', 'kd', 'automatic', 'force_max_n', 'ctis_min_kpa',
                    'ctis_max_kpa', 'anti_windup', 'mode', 'watchdog_period_s']

# A valid change next to an invalid one: the request is all or nothing.
ATOMIC = {
    'simulator': [Parameter('load_n', value=12000.0), Parameter('ctis_max_kpa', value=900.0)],
    'estimator': [Parameter('gate_chi2', value=40.0), Parameter('nis_alpha', value=0.9)],
    'controller': [Parameter('kp', value=2e4), Parameter('ki', value=NAN)],
}
NODES = {
    'simulator': (SIMULATOR_CASES, SIMULATOR_WATCH),
    'estimator': (ESTIMATOR_CASES, ESTIMATOR_WATCH),
    'controller': (CONTROLLER_CASES, CONTROLLER_WATCH),
}


def same(a, b):
    if isinstance(a, float) and isinstance(b, float) and a != a and b != b:
        return True
    return list(a) == list(b) if isinstance(a, (list, tuple)) else a == b


@pytest.mark.parametrize('node', list(NODES))
def test_invalid_parameters_are_rejected_and_change_nothing(node, domain_id, tmp_path):
    cases, watch = NODES[node]
    with Peer(domain_id) as peer, \
            NodeProcess(node, [], domain_id, log_path=tmp_path / f'{node}.log') as proc:
        diag = Diagnostics(peer)
        remote = Params(peer, node)
        before = remote.get(watch)
        reasons = {}
        for label, params, words in cases:
            result = remote.set_atomically(params)
            reasons[label] = result.reason
            assert not result.successful, f'{node}: {label} accepted'
            for word in words:
                assert word in result.reason, f'{node}: {label}: {result.reason!r}'
            after = remote.get(watch)
            changed = [n for n in watch if not same(before[n], after[n])]
            assert not changed, f'{node}: {label} changed {changed}'
        # All or nothing: a valid change next to an invalid one changes nothing.
        params = ATOMIC[node]
        result = remote.set_atomically(params)
        assert not result.successful and params[1].name in result.reason, result.reason
        valid_name = params[0].name
        assert same(remote.get([valid_name])[valid_name], before.get(
            valid_name, remote.get([valid_name])[valid_name]))
        assert remote.get([valid_name])[valid_name] != params[0].value
        # The valid change alone is accepted (the rejections were not a broken service).
        result = remote.set_atomically(params[:1])
        assert result.successful, result.reason
        assert remote.get([valid_name])[valid_name] == params[0].value
        status = diag.fresh(peer, node)
        assert proc.alive(), f'{node} died'
    # The node counts what it rejected itself (rclpy rejects types, ranges, read-only and
    # undeclared names before the node's callback sees them).
    assert int(status['parameter_rejections']) >= 2
    assert status['last_parameter_rejection']
    print(f'{node}: ' + '; '.join(f'{k}: {v}' for k, v in reasons.items()))


# Found by this test: with dynamic_typing=False rclpy rejected wrong types and deletions
# before ParameterSet, with reasons that did not name the parameter (ros_params.py now
# declares dynamic typing and checks the type itself).
def test_type_and_deletion_rejections_name_the_parameter(domain_id, tmp_path):
    with Peer(domain_id) as peer, \
            NodeProcess('controller', [], domain_id, log_path=tmp_path / 'ctl.log'):
        remote = Params(peer, 'controller')
        wrong_type = remote.set_atomically([Parameter('kp', value='fast')])
        deletion = remote.set_atomically([undeclare('ki')])
    assert not wrong_type.successful and not deletion.successful
    assert 'kp' in wrong_type.reason, wrong_type.reason
    assert 'ki' in deletion.reason, deletion.reason


# -- soil-profile files -----------------------------------------------------------------------
GOOD = '''profiles:
  test_soil:
    description: a test soil (the numbers of dry_sand_lll)
    source: test
    n: 1.1
    kc: 0.99
    kphi: 1528.43
    cohesion: 1.04
    friction_angle: 28.0
    unit_weight: 16.4
'''

# (file name, content, words the error must name besides the file).
BROKEN = [
    ('syntax.yaml', 'profiles:\n  test_soil: {n: 1.1,\n', ['YAML', 'line']),
    ('no_profiles.yaml', 'soils:\n  test_soil: {}\n', ['profiles']),
    ('empty_profiles.yaml', 'profiles: {}\n', ['profiles']),
    ('list_document.yaml', '- test_soil\n', ['profiles']),
    ('bad_name.yaml', GOOD.replace('test_soil', 'Test-Soil'), ['Test-Soil']),
    ('not_mapping.yaml', 'profiles:\n  test_soil: 42\n', ['test_soil', 'mapping']),
    ('missing_key.yaml', GOOD.replace('    kphi: 1528.43\n', ''), ['test_soil', 'kphi']),
    ('unknown_key.yaml', GOOD.replace('kphi:', 'k_phi:'), ['test_soil', 'k_phi']),
    ('text_number.yaml', GOOD.replace('n: 1.1', 'n: one'), ['test_soil', "'n'"]),
    ('bool_number.yaml', GOOD.replace('cohesion: 1.04', 'cohesion: true'),
     ['test_soil', 'cohesion']),
    ('negative_exponent.yaml', GOOD.replace('n: 1.1', 'n: -1.1'), ['test_soil', "'n'"]),
    ('friction_angle.yaml', GOOD.replace('28.0', '120.0'), ['test_soil', 'friction_angle']),
    ('negative_weight.yaml', GOOD.replace('16.4', '-16.4'), ['test_soil', 'unit_weight']),
    ('source_number.yaml', GOOD.replace('source: test', 'source: 12'),
     ['test_soil', 'source']),
    ('missing.yaml', None, ['cannot read']),
]


def start_up(node, path, domain_id, profile_param):
    """Run ``node`` with an extra soil file; return the Popen (not waited for)."""
    args = ['--ros-args', '-p', f'soil_profile_file:={path}']
    if profile_param:
        args += ['-p', f'{profile_param}:=test_soil']
    return subprocess.Popen([executable(node), *args], env=ros_env(domain_id),
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                            start_new_session=True)


@pytest.mark.parametrize('node, profile_param', [('simulator', 'soil_profile'),
                                                 ('estimator', 'nominal_profile')])
def test_broken_soil_files_stop_the_start_up_naming_file_profile_and_key(
        node, profile_param, domain_id, tmp_path):
    paths = []
    for name, content, words in BROKEN:
        path = tmp_path / name
        if content is not None:
            path.write_text(content)
        paths.append((str(path), words))
    results = []
    for batch in range(0, len(paths), 4):           # 2 cores: four start-ups at a time
        procs = [(p, w, start_up(node, p, domain_id, profile_param))
                 for p, w in paths[batch:batch + 4]]
        for path, words, proc in procs:
            try:
                out, _ = proc.communicate(timeout=60)
            finally:
                if proc.poll() is None:
                    proc.kill()
            results.append((path, words, proc.returncode, out))
    for path, words, code, out in results:
        assert code not in (0, None), f'{node} started with {path}: {out[-500:]}'
        assert path in out, f'{node}: file not named: {out[-500:]}'
        for word in words:
            assert word in out, f'{node} {path}: {word!r} not named: {out[-500:]}'
    print(f'{node}: {len(results)} broken files rejected at start-up')


def test_failed_runtime_reload_keeps_the_old_profile(domain_id, tmp_path):
    """Simulator: load an extra file, switch to its profile, break the file and ask for a
    reload: rejected with file, profile and key; the running profile stays."""
    soil = tmp_path / 'soils.yaml'
    soil.write_text(GOOD)
    args = ['--ros-args', '-p', 'load_scenario:=constant']
    with Peer(domain_id) as peer, \
            NodeProcess('simulator', args, domain_id, log_path=tmp_path / 'sim.log') as sim:
        diag = Diagnostics(peer)
        remote = Params(peer, 'simulator')
        result = remote.set_atomically([Parameter('soil_profile_file', value=str(soil)),
                                        Parameter('soil_profile', value='test_soil')])
        assert result.successful, result.reason
        assert diag.fresh(peer, 'simulator')['soil_profile'] == 'test_soil'
        # Break the file (new mtime: the simulator re-reads it on the next request).
        soil.write_text(GOOD.replace('kphi:', 'k_phi:'))
        result = remote.set_atomically([Parameter('soil_profile', value='test_soil'),
                                        Parameter('soil_profile_file', value=str(soil))])
        assert not result.successful
        for word in (str(soil), 'test_soil', 'k_phi'):
            assert word in result.reason, result.reason
        # A file that does not exist: rejected as well.
        missing = str(tmp_path / 'missing.yaml')
        result = remote.set_atomically([Parameter('soil_profile_file', value=missing)])
        assert not result.successful and missing in result.reason, result.reason
        status = diag.fresh(peer, 'simulator')
        values = remote.get(['soil_profile', 'soil_profile_file'])
        assert sim.alive()
    assert status['soil_profile'] == 'test_soil'
    assert values == {'soil_profile': 'test_soil', 'soil_profile_file': str(soil)}
    # Still stepping on the old soil (its static sinkage is 104 mm; the lightly damped
    # sub-soil mode swings it between about 30 and 180 mm for the first seconds).
    assert float(status['sinkage_m']) > 0.02
