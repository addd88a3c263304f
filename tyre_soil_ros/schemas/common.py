"""Parameters more than one node declares, and the cross-checks they share."""

from ..core.errors import ParameterError
from ..core.soil import IdentificationOptions, SUBSOIL_DAMPINGS
from .param import Param

_OPTIONS = IdentificationOptions()

#: Executors a node can spin with (node_main.spin).
EXECUTORS = ('events', 'single')

#: The parameter every node declares in its schema.
EXECUTOR_PARAM = Param('executor', 'events', 'Executor that spins the node: events (rclpy '
                       'EventsExecutor, dispatching 0.1 s of events per call) or single '
                       '(SingleThreadedExecutor, spin_once)',
                       choices=EXECUTORS, read_only=True)

#: Real-time scheduling of a node's process (node_main.apply_realtime_priority). 0 for a
#: node started on its own: a SCHED_FIFO process that ran away would leave the rest of the
#: machine 5 % of each CPU (Linux's sched_rt_runtime_us); the loop's launchers choose
#: bringup.LOOP_REALTIME_PRIORITY. 98 at most: 99 is the kernel's own threads'.
REALTIME_PRIORITY_PARAM = Param(
    'realtime_priority', 0, 'SCHED_FIFO priority (1-98) of every thread of the node\'s '
    'process, set once the node is built (the DDS threads included); needs CAP_SYS_NICE or an '
    'rtprio limit (ulimit -r) of at least the priority: refused, the node logs a warning and '
    'runs at normal priority. 0: normal scheduling', '', 0, 98, read_only=True)

#: The loop's nodes exit when they receive nothing from their peers (node_main,
#: loop.deafness: a DDS defect after restarts). 10 s: a fed process lists a matched
#: publisher in its ROS graph 1-4 ms after matching it (bench/bench_restart_hearing.py);
#: the state, once in, lasts, so waiting longer only delays the cure (the next start).
DEAF_EXIT_PARAM = Param('deaf_exit_s', 10.0,
                        'Seconds a subscribed topic may stay matched with publishers the ROS '
                        'graph does not list (the process receives no data from its peers, a '
                        'DDS defect after restarts) before the node exits with 75 for its '
                        'supervisor to start it again; 0: never', 's', 0.0, 3600.0)


#: The soil model's damping and compliance split (the simulator's plant and the estimator's
#: priors use the same identification, so the same bounds and unit: the core's).
SOIL_DAMPING_PARAM = Param('soil_damping_pa_s_per_m', _OPTIONS.damping_pa_s_per_m,
                           'Per-area soil damping R (Cs = R A)', 'Pa s/m', 0.0, 1e8)
SUBSOIL_FRACTION_PARAM = Param('subsoil_compliance_fraction',
                               _OPTIONS.subsoil_compliance_fraction,
                               'Share f of the soil compliance taken by the sub-soil '
                               '(1/Kss = f / K_soil)', '', 0.01, 0.99)
#: The sub-soil dashpot Css (doc/model.md §4): Lysmer's radiation damping of the patch, or
#: none (the paper's element set).
SUBSOIL_DAMPING_PARAM = Param('subsoil_damping', _OPTIONS.subsoil_damping,
                              'Sub-soil damping Css in parallel with Kss: lysmer (radiation '
                              "damping of the patch, Lysmer's analog) or none (the paper's "
                              'element set, Css = 0)', choices=SUBSOIL_DAMPINGS)


def check_ctis_range(values):
    """Raise ParameterError unless ``ctis_min_kpa`` < ``ctis_max_kpa``."""
    if values['ctis_min_kpa'] >= values['ctis_max_kpa']:
        raise ParameterError(f'ctis_min_kpa = {values["ctis_min_kpa"]:g} must be below '
                             f'ctis_max_kpa = {values["ctis_max_kpa"]:g}')
