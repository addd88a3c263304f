"""The safety-limit guard of the planners' loops, ROS-free: tighten any time, loosen only at
standstill.

:class:`LimitGuard` is a mixin of :class:`~tyre_soil_ros.loop.planner.PlannerLoop` (one
wheel) and :class:`~tyre_soil_ros.loop.vehicle_planner.VehiclePlannerLoop` (the vehicle), so
both apply the same rule (doc/planner.md, "Changing a limit"): a parameter change that
loosens a safety limit (``core.mobility.compare_limits`` and the loop's own guarded
parameters, :class:`~tyre_soil_ros.core.mobility.LimitChange`) is refused unless the vehicle
stands still, i.e. a fresh speed below ``standstill_speed_mps`` (an unknown or stale speed
is not standstill); the refusal names every loosened parameter with its old and new value.
Accepted changes are logged with old and new values (:meth:`LimitGuard.log_limit_changes`)
and the last of each kind is kept for /diagnostics.

The host loop provides: ``values`` (with ``standstill_speed_mps``), ``speed_mps`` (None
before any), ``speed_stale(now_ns)``, ``limit_changes(candidate)`` (LimitChange list),
``validate_candidate(candidate)`` (None or the reason the values cannot be used) and
``_reject(reason, text)`` (counts a rejection).
"""

from collections import deque

from .actions import Event


class LimitGuard:
    """Mixin: the loosen-at-standstill rule and the log of limit changes (module
    docstring)."""

    def _init_limit_log(self):
        self.tightenings = 0
        self.loosenings = 0
        self.last_tightening = ''
        self.last_loosening = ''
        self.limit_log = deque(maxlen=8)

    def standstill(self, now_ns):
        """True when a fresh measured speed is below ``standstill_speed_mps``."""
        return (not self.speed_stale(now_ns)
                and self.speed_mps < self.values['standstill_speed_mps'])

    def _speed_text(self, now_ns):
        if self.speed_stale(now_ns):
            return 'the speed is unknown or stale'
        return f'the vehicle moves at {self.speed_mps:.2f} m/s'

    def check_parameters(self, candidate, now_ns):
        """The node's validator: None, or the reason ``candidate`` (all values) is refused."""
        reason = self.validate_candidate(candidate)
        if reason:
            return reason
        loosened = [c for c in self.limit_changes(candidate) if not c.tightened]
        if loosened and not self.standstill(now_ns):
            self._reject('loosen_while_moving', 'refused loosening: '
                         + '; '.join(c.text() for c in loosened))
            return (f'refused: loosening a safety limit while {self._speed_text(now_ns)} '
                    f'(standstill below {self.values["standstill_speed_mps"]:g} m/s): '
                    + '; '.join(c.text() for c in loosened)
                    + '. Stop the vehicle first; tightening is accepted at any speed')
        return None

    def log_limit_changes(self, changes):
        """Count and log accepted limit ``changes`` (LimitChange list); returns their
        events (old and new values, the speed they were made at)."""
        actions = []
        speed = 'unknown' if self.speed_mps is None else f'{self.speed_mps:.2f} m/s'
        for change in changes:
            text = f'{change.text()} at speed {speed}'
            self.limit_log.append(text)
            if change.tightened:
                self.tightenings += 1
                self.last_tightening = text
                actions.append(Event('info', f'limit tightened: {text}'))
            else:
                self.loosenings += 1
                self.last_loosening = text
                actions.append(Event('warning', f'limit loosened at standstill: {text}'))
        return actions
