# SPDX-License-Identifier: Apache-2.0
"""
Plant simulator node: exact zero-order-hold integration of dx/dt = A x + B u.

Topics (relative, so namespaces and remaps apply):
  state   sensor_msgs/JointState out: x_k in ``position``, ``header.stamp`` = t_k
  input   sensor_msgs/JointState in: u in ``effort``, ``header.stamp`` = stamp of the state
          it answers
  /clock  rosgraph_msgs/Clock out (lockstep only): simulated time, published before each state
  state_readers  std_msgs/UInt32 in (lockstep only): the controller's count of the other
          readers of ``state``, which the first state waits for (plant_sim.start_gate)

Modes:
  lockstep  x_{k+1} is computed only when the input stamped t_k arrives (deterministic,
            faster than real time); t_k = k * dt counted in integer nanoseconds.
  realtime  wall-clock timer at 1/dt; the latest input is held; an input older than
            ``input_timeout`` is replaced by zero (a stale tick). The simulated time follows
            the wall clock: x_k is the state at t_0 + k * dt, t_0 the first tick's time, and a
            tick that comes late (a loaded host, a stalled process) first integrates every
            period it missed with the held input, as the physical plant would have moved on
            (counted as ``late``); only the newest state is published.

Parameters: the ``plant`` section of the schema (ptstab_ros/parameters.yaml; A, B, n and u_max
are the entries the controller reads too), declared and checked by ptstab_ros.node_parameters;
what depends on the plant's dimensions is checked here.
"""
from __future__ import annotations

import math
import sys
import time
from typing import Any

from diagnostic_msgs.msg import DiagnosticArray
import numpy as np
from plant_sim.integrator import as_vector, infer_dimensions, zoh_matrices
from plant_sim.start_gate import StartGate
from ptstab_ros import param_docs, spinning
from ptstab_ros.diagnostics import OK, PLANT_DIAGNOSTIC_NAME, publishers_report, to_status
from ptstab_ros.graph import graph_publishers, matchable_subscriptions
from ptstab_ros.node_parameters import check_changes, declare, read
from ptstab_ros.one_writer import OneWriter
from ptstab_ros.param_schema import ParameterError, schema
from ptstab_ros.protocol import (
    CLOCK,
    DESIGN_QOS,
    DIAGNOSTICS,
    INPUT,
    JointStateReader,
    NS_PER_S,
    PEER_QOS,
    PUB_QOS,
    SerializedJointState,
    STATE,
    state_names,
    STATE_READERS,
)
from rcl_interfaces.msg import SetParametersResult
import rclpy
from rclpy.clock import Clock as WallClock, ClockType
from rclpy.duration import Duration
from rclpy.event_handler import PublisherEventCallbacks, SubscriptionEventCallbacks
from rclpy.exceptions import ParameterException
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.task import Future
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from std_msgs.msg import UInt32
from std_srvs.srv import Trigger

__all__ = ['PlantNode', 'PlantConfigError', 'PARAMETERS', 'main']

# Lockstep: re-publish the current state when no matching input came within this time,
# so a late, restarted or message-losing controller resumes the loop.
RESEND_TIMEOUT = 0.5
# Lockstep start: what the first state waits for is logged after this long, then this often.
WAIT_LOG_AFTER = 5.0
WAIT_LOG_PERIOD = 10.0
# After the last state, exit once every reader acknowledged it, or (lockstep, the controller
# the only reader) the input answering it arrived, but wait no longer than this. Fast DDS
# acknowledges on its heartbeat period (3 s by default), so the acknowledgement alone can take
# that long.
FINAL_ACK_TIMEOUT = 3.5
WARN_THROTTLE = 1.0
# The controller followed on `input` is let go after this long without an input (s), so that
# a restarted controller is followed (ptstab_ros.one_writer).
FOLLOW_SILENCE = 1.0
# Period of the graph check of `input`'s publishers (s of wall time).
WRITERS_PERIOD = 1.0
PARAMETERS = schema().node('plant')


class PlantConfigError(ValueError):
    """A parameter given at start-up is invalid (message names the parameter)."""


class PlantNode(Node):
    """Simulated linear plant with an actuator limit |u_i| <= u_max (see module docstring)."""

    def __init__(self, node_name: str = 'plant', **kwargs: Any) -> None:
        super().__init__(node_name, **kwargs)
        declare(self, PARAMETERS)
        self._configure()
        self.add_on_set_parameters_callback(self._on_set_parameters)
        self.add_post_set_parameters_callback(self._after_set_parameters)

        self.finished = Future()
        self.steps = 0
        self.dropped = 0          # inputs whose stamp is not the current state's
        self.nonfinite = 0        # inputs with NaN/inf, never integrated
        self.malformed = 0        # inputs with the wrong number of efforts
        self.clipped = 0          # inputs with some |u_i| > u_max
        self.waiting = 0          # realtime periods before the first input (u = 0)
        self.stale = 0            # realtime periods after it whose input was too old (u = 0)
        self.late = 0             # realtime periods integrated without a tick of their own
        self.resends = 0          # lockstep re-publications of an unanswered state

        self._k = 0
        self._t0_ns = 0           # stamp of x_0: 0 in lockstep, the first tick's in realtime
        self._x = np.empty(self.n + self.m)        # [x; u], so one mat-vec does a step
        self._x[:self.n] = self._x0
        self._u = self._x[self.n:]
        # The state message is serialized once (ptstab_ros.protocol); _position is a view on its
        # values, so each step writes x_{k+1} straight into the bytes that are published.
        self._state = SerializedJointState(state_names(self.n), 'position')
        self._position = self._state.values
        self._position[:] = self._x0
        self._stamp = (0, 0)          # (sec, nanosec) of the state last published
        self._stamp_ns = 0
        self._clock_msg = Clock()

        self._state_pub = self.create_publisher(
            JointState, STATE, PUB_QOS,
            event_callbacks=PublisherEventCallbacks(matched=lambda _info: self._try_start(),
                                                    use_default_callbacks=False))
        # Raw, with each input's publisher GID: input only from the controller followed.
        self._input_reader = JointStateReader('effort')
        self._writer = OneWriter(INPUT, self.allow_multiple_publishers, FOLLOW_SILENCE)
        self._input_sub = spinning.create_subscription_with_gid(
            self, JointState, INPUT,
            self._on_input_lockstep if self.lockstep else self._on_input_rt, PEER_QOS,
            event_callbacks=SubscriptionEventCallbacks(
                matched=lambda _info: self._try_start(), use_default_callbacks=False))
        self._diag_pub = self.create_publisher(
            DiagnosticArray, DIAGNOSTICS, 10,
            event_callbacks=PublisherEventCallbacks(use_default_callbacks=False))
        self._reporting = False
        self.create_timer(WRITERS_PERIOD, self._check_writers,
                          clock=WallClock(clock_type=ClockType.STEADY_TIME))
        self.create_service(Trigger, '~/reset', self._on_reset)
        spinning.drop_parameter_events_handlers(self)  # fewer entities per executor wake-up

        self._started = False
        self._gate = StartGate(self.min_subscribers, self.start_settle)
        self._reported: int | None = None    # the controller's count of readers of state
        self._start_wait = time.monotonic()
        self._next_wait_log = self._start_wait + WAIT_LOG_AFTER
        self._final_deadline: float | None = None
        self._first_publish: float | None = None   # when x_1 went out
        self._last_publish = time.monotonic()
        if self.lockstep:
            self._clock_pub = self.create_publisher(
                Clock, CLOCK, PUB_QOS,
                event_callbacks=PublisherEventCallbacks(use_default_callbacks=False))
            self.create_timer(min(RESEND_TIMEOUT / 2, 0.1), self._watchdog)
            self._readers_sub = self.create_subscription(
                UInt32, STATE_READERS, self._on_readers, DESIGN_QOS,
                event_callbacks=SubscriptionEventCallbacks(
                    matched=lambda _info: self._try_start(), use_default_callbacks=False))
        else:
            self._latest_u = np.zeros(self.m)
            self._latest_u_time = -math.inf
            self.create_timer(self.dt, self._tick_realtime)
        self.get_logger().info(
            f'{self.mode} plant n={self.n} m={self.m} dt={self.dt} u_max={self.u_max} '
            f'stop_time={self.stop_time}')

    # ---------------------------------------------------------------- parameters
    def _configure(self) -> None:
        """Read and check the start-up parameters (PlantConfigError names the bad one)."""
        try:
            p = read(self, PARAMETERS)
            self.n, self.m = infer_dimensions(len(p['A']), len(p['B']), p['n'])
            self._A = np.array(p['A']).reshape(self.n, self.n)
            self._B = np.array(p['B']).reshape(self.n, self.m)
            self.u_max = p['u_max']
            self._x0 = as_vector('x0', p['x0'], self.n) if p['x0'] else np.zeros(self.n)
            # Stamps are k * dt_ns exactly; integrating over dt_ns / 1e9 keeps the simulated
            # time and the stamps identical (dt_ns / 1e9 == dt for dt with <= 9 decimals).
            # dt >= 1e-9 s (the schema): dt_ns >= 1.
            self.dt_ns = round(p['dt'] * NS_PER_S)
            self.dt = self.dt_ns / NS_PER_S
            self.mode = p['mode']
            self.lockstep = self.mode == 'lockstep'
            self.min_subscribers = p['min_subscribers']
            self.start_settle = p['start_settle']
            self.allow_multiple_publishers = p['allow_multiple_publishers']
            self.stop_time = p['stop_time']
            self.input_timeout = p['input_timeout']
        except ValueError as exc:
            raise PlantConfigError(str(exc)) from None
        self._G = np.hstack(zoh_matrices(self._A, self._B, self.dt))

    def _on_set_parameters(self, params: list[Parameter]) -> SetParametersResult:
        """Refuse run-time changes that do not fit the running plant, with a reason."""
        # The schema checks each value; the plant, that A, B and x0 keep its dimensions.
        sizes = {'A': self.n * self.n, 'B': self.n * self.m, 'x0': self.n}
        try:
            for name, value in check_changes(params, PARAMETERS).items():
                if name in sizes:
                    as_vector(name, value, sizes[name])
        except ValueError as exc:
            return SetParametersResult(successful=False, reason=str(exc))
        return SetParametersResult(successful=True)

    def _after_set_parameters(self, params: list[Parameter]) -> None:
        rebuild = False
        for p in params:
            if p.name == 'A':
                self._A = np.array(p.value, dtype=float).reshape(self.n, self.n)
                rebuild = True
            elif p.name == 'B':
                self._B = np.array(p.value, dtype=float).reshape(self.n, self.m)
                rebuild = True
            elif p.name == 'x0':
                self._x0 = np.array(p.value, dtype=float)
            elif p.name == 'u_max':
                self.u_max = float(p.value)
            elif p.name == 'stop_time':
                self.stop_time = float(p.value)
            elif p.name == 'input_timeout':
                self.input_timeout = float(p.value)
            elif p.name == 'allow_multiple_publishers':
                self._writer.allow = bool(p.value)
        if rebuild:
            self._G = np.hstack(zoh_matrices(self._A, self._B, self.dt))

    # ---------------------------------------------------------------- stepping
    def _set_stamp(self) -> None:
        self._put_stamp(*divmod(self._t0_ns + self._k * self.dt_ns, NS_PER_S))

    def _put_stamp(self, sec: int, nanosec: int) -> None:
        self._stamp = (sec, nanosec)
        self._stamp_ns = sec * NS_PER_S + nanosec
        self._state.set_stamp(sec, nanosec)
        clock = self._clock_msg.clock
        clock.sec, clock.nanosec = sec, nanosec

    def _publish_state(self) -> None:
        # The state first: it is the loop's critical path (the controller answers it), and
        # /clock, at the same stamp, follows at once while the controller computes.
        self._state_pub.publish(self._state.data())
        if self.lockstep:
            self._clock_pub.publish(self._clock_msg)
        self._last_publish = time.monotonic()
        if self.steps == 1:
            self._first_publish = self._last_publish

    def _step(self) -> None:
        """x_{k+1} = Ad x_k + Bd u, written into the prebuilt state message."""
        np.matmul(self._G, self._x, out=self._position)
        self._x[:self.n] = self._position
        self._k += 1
        self.steps += 1

    def _stop_k(self) -> int:
        """Return the first sample index at or after stop_time."""
        return -(-round(self.stop_time * NS_PER_S) // self.dt_ns)

    def _stop_reached(self) -> bool:
        return self.stop_time > 0 and self._k >= self._stop_k()

    def _read_input(self, data: bytes, gid: bytes | None) -> tuple[int, Any] | None:
        """
        Return (stamp in ns, efforts) of an input from the followed controller, else None.

        An input of another publisher is refused (counted, an error logged) unless
        allow_multiple_publishers; a malformed one is counted.
        """
        if gid is not None and not self._writer.accept(gid):
            writer = self._writer
            self.get_logger().error(
                f'input: a second publisher ({writer.name(gid)}) refused; input only from '
                f'{writer.name(writer.followed) if writer.followed else "the controller"} '
                '(allow_multiple_publishers:=true takes every one)',
                throttle_duration_sec=WARN_THROTTLE)
            return None
        try:
            return self._input_reader.read(data)
        except ValueError as exc:
            self.malformed += 1
            self.get_logger().warning(f'input: {exc}; dropped',
                                      throttle_duration_sec=WARN_THROTTLE)
            return None

    def _load_input(self, effort: Any) -> bool:
        """Copy a checked, clipped input into u; False (and counted) if it is unusable."""
        if len(effort) != self.m:
            self.malformed += 1
            self.get_logger().warning(
                f'input: expected {self.m} efforts, got {len(effort)}; dropped',
                throttle_duration_sec=WARN_THROTTLE)
            return False
        clipped = False
        u_max = self.u_max
        for i, value in enumerate(effort):
            if not math.isfinite(value):
                self.nonfinite += 1
                self.get_logger().warning(f'input: non-finite effort {value}; dropped',
                                          throttle_duration_sec=WARN_THROTTLE)
                return False
            if value > u_max:
                value, clipped = u_max, True
            elif value < -u_max:
                value, clipped = -u_max, True
            self._u[i] = value
        self.clipped += clipped
        return True

    def _on_input_lockstep(self, data: bytes, gid: bytes | None) -> None:
        taken = self._read_input(data, gid)
        if taken is None:
            return
        stamp_ns, effort = taken
        if not self._started or stamp_ns != self._stamp_ns:
            self.dropped += 1
            return
        if self._final_deadline is not None:
            # The answer to the last state proves its delivery to the controller; another
            # reader of state (a recorder) may not have it yet: its acknowledgement decides
            # (_poll_final). Exiting on the answer alone lost a recorder's last 5 states once
            # in CI (the writer went with them).
            if self._state_pub.get_subscription_count() <= 1:
                self._set_finished()
            return
        if not self._load_input(effort):
            return
        self._step()
        self._set_stamp()
        self._publish_state()
        if self._stop_reached():
            self._finish()

    def _finish(self) -> None:
        """Stop stepping: the last state is out; exit once it was delivered (see _poll_final)."""
        self._final_deadline = time.monotonic() + FINAL_ACK_TIMEOUT

    def _poll_final(self) -> None:
        if (self._state_pub.wait_for_all_acked(Duration(seconds=0))
                or time.monotonic() > self._final_deadline):
            self._set_finished()

    def _set_finished(self) -> None:
        if not self.finished.done():
            self.finished.set_result(self._k)

    def _try_start(self) -> None:
        if self._started or not self.lockstep:
            return
        shown = matchable_subscriptions(self, self._state_pub.topic_name, PUB_QOS)
        given_up = self._gate.report_given_up
        ready = self._gate.ready(self._state_pub.get_subscription_count(), shown,
                                 self._input_sub.get_publisher_count(),
                                 len(self.get_node_names_and_namespaces()),
                                 self._reported, self._readers_sub.get_publisher_count() > 0)
        if self._gate.report_given_up and not given_up:
            self.get_logger().warning(
                f'lockstep start: the controller sees {self._reported} other reader(s) of '
                f'state, {self._gate.last[0] - 1} matched here after '
                f'{self._gate.report_wait_s:g} s: starting without the rest')
        if not ready:
            now = time.monotonic()
            if now >= self._next_wait_log:
                self._next_wait_log = now + WAIT_LOG_PERIOD
                self.get_logger().info(f'lockstep start: waiting {now - self._start_wait:.0f} s'
                                       f' for {self._gate.waiting_for()}')
        if ready:
            self._started = True
            self._set_stamp()
            self._publish_state()
            if self._stop_reached():
                self._finish()

    def _on_readers(self, msg: UInt32) -> None:
        self._reported = int(msg.data)
        self._try_start()

    def _watchdog(self) -> None:
        if not self._started:
            self._try_start()
        elif self._final_deadline is not None:
            self._poll_final()
        elif time.monotonic() - self._last_publish > RESEND_TIMEOUT:
            self.resends += 1
            self._publish_state()

    def _on_input_rt(self, data: bytes, gid: bytes | None) -> None:
        taken = self._read_input(data, gid)
        if taken is not None and self._load_input(taken[1]):
            self._latest_u[:] = self._u
            self._latest_u_time = time.monotonic()

    def _tick_realtime(self) -> None:
        if self._final_deadline is not None:
            self._poll_final()
            return
        now_ns = self.get_clock().now().nanoseconds
        if self._started:
            # The period grid of the wall clock: the samples due by now (at least the next
            # one; rounding absorbs the timer's jitter), up to stop_time.
            due = max(self._k + 1, round((now_ns - self._t0_ns) / self.dt_ns))
            if self.stop_time > 0:
                due = min(due, max(self._k + 1, self._stop_k()))
            periods = due - self._k
            self.late += periods - 1
            if self._latest_u_time == -math.inf:
                self.waiting += periods    # no controller yet: the open loop, u = 0
                self._u[:] = 0.0
            elif time.monotonic() - self._latest_u_time > self.input_timeout:
                self.stale += periods
                self.get_logger().warning(
                    'input: none within input_timeout; integrating u = 0',
                    throttle_duration_sec=WARN_THROTTLE)
                self._u[:] = 0.0
            else:
                self._u[:] = self._latest_u
            for _ in range(periods):
                self._step()
        else:
            self._started = True
            self._t0_ns = now_ns
        self._set_stamp()
        self._publish_state()
        if self._stop_reached():
            self._finish()

    def _check_writers(self) -> None:
        """
        Look for other publishers of `input`; report them on /diagnostics (ERROR).

        The plant reports only while there is one (and once when it is gone), so
        /diagnostics carries the controller's reports alone in a run with one writer.
        """
        writer = self._writer
        writer.update_graph(graph_publishers(self, self._input_sub.topic_name))
        report = writer.report()
        if not report['extra'] and not self._reporting:
            return
        self._reporting = bool(report['extra'])
        values: list[tuple[str, Any]] = [('mode', self.mode), ('steps', self.steps),
                                         ('t', self._k * self.dt_ns / NS_PER_S)]
        level, message = publishers_report(OK, self.mode, values, report)
        msg = DiagnosticArray()
        msg.header.stamp = self.get_clock().now().to_msg()
        msg.status = [to_status(level, message, values, PLANT_DIAGNOSTIC_NAME, self.get_name())]
        self._diag_pub.publish(msg)

    def _on_reset(self, _request: Trigger.Request, response: Trigger.Response
                  ) -> Trigger.Response:
        self._k = 0
        if not self.lockstep:
            self._t0_ns = self.get_clock().now().nanoseconds  # the grid restarts with x0
        self._x[:self.n] = self._x0
        self._position[:] = self._x0
        self._set_stamp()
        if self._started and self.lockstep:
            self._publish_state()
        response.success = True
        response.message = f'state reset to x0 = {self._x0.tolist()}, t = 0'
        return response

    def summary(self) -> str:
        """
        One line of counters for the exit log.

        ``wall`` runs from publishing x_1 to publishing the last state, so start-up and
        discovery do not count in ``steps_per_s``.
        """
        wall = 0.0 if self._first_publish is None else self._last_publish - self._first_publish
        rate = f'{(self.steps - 1) / wall:.0f}' if wall > 0 else '-'
        return (f'plant summary: steps={self.steps} t={self._k * self.dt_ns / NS_PER_S:g} '
                f'dropped={self.dropped} nonfinite={self.nonfinite} '
                f'malformed={self.malformed} clipped={self.clipped} waiting={self.waiting} '
                f'stale={self.stale} late={self.late} '
                f'resends={self.resends} refused={self._writer.refused} wall={wall:.3f}s '
                f'steps_per_s={rate}')


def main(args: list[str] | None = None) -> int:
    """Entry point of the `plant` executable; exit 0 at stop_time or Ctrl-C, 2 on bad input."""
    param_docs.exit_on_help('plant', args)
    try:
        spinning.init(args)
    except Exception as exc:  # rcl reports malformed --ros-args as a generic RCLError
        print(f'plant: error: {exc}'.splitlines()[0], file=sys.stderr)
        return 2
    node = None
    try:
        node = PlantNode()
        spinning.spin(node, node.finished.done)
        return 0
    except (PlantConfigError, ParameterError, ParameterException) as exc:
        print(f'plant: error: {exc}'.splitlines()[0], file=sys.stderr)
        spinning.exit_within(2)
        return 2
    finally:
        # Tearing down DDS can hang on a loaded host (ptstab_ros.spinning.exit_within).
        spinning.exit_within(0 if sys.exc_info()[0] is None else 1)
        if node is not None:
            summary, logger_name = node.summary(), node.get_logger().name
            node.destroy_node()
            # After destroy_node: the summary goes to the console only, not to /rosout.
            rclpy.logging.get_logger(logger_name).info(summary)
        rclpy.try_shutdown()


if __name__ == '__main__':
    sys.exit(main())
