# SPDX-License-Identifier: Apache-2.0
"""
Controller node: u = sat(-(1/2 + eta) B^T P(gamma_bar(t)) x) answering every plant state.

A managed (lifecycle) node. configure builds and validates the design from the parameters (a
failure leaves the node unconfigured, the reason in the log and in /diagnostics) and creates the
topics; activate answers states with the law; deactivate answers them with u = 0 (phase
``inactive``, so a lockstep plant keeps advancing); cleanup drops the design and the topics;
shutdown ends the process (exit 0). With ``autostart`` (default) the node configures and
activates itself at start-up and exits 2 with one line if the design is invalid; with
``autostart:=false`` it waits, unconfigured, for the lifecycle services (``ros2 lifecycle set``).

Topics (relative, so namespaces and remaps apply):
  state        sensor_msgs/JointState in: x in ``position``, ``header.stamp`` = sample time
  input        sensor_msgs/JointState out: u in ``effort`` (u1..um), stamp = the answered state's
  status       sensor_msgs/JointState out, same stamp: position = [t, gamma_bar, V, saturated,
               U1..Um] with V = 2 n gamma_bar x^T P(gamma_bar) x, the proof's Lyapunov function
               (Design.V: n gamma_bar x^T P0 x for law zhou2020)
  design       std_msgs/String out (transient local): the design record
               (ptstab_ros.protocol.DesignRecord) in force from the state stamped
               ``effective_from_ns`` on
  state_readers  std_msgs/UInt32 out (transient local): how many subscriptions of ``state``
               besides this node's the graph shows, which a new lockstep plant waits for
               (plant_sim.start_gate)
  /diagnostics diagnostic_msgs/DiagnosticArray out, 1 Hz of wall time

Services (std_srvs/Trigger, while active): ``~/start`` restarts the maneuver at the next state
and applies an accepted design change; ``~/stop`` answers every state with u = 0 until the next
``~/start``. Plus the lifecycle services (``~/change_state``, ``~/get_state``, ...).

Parameters: the ``controller`` section of the schema (ptstab_ros/parameters.yaml, declared by
ptstab_ros.node_parameters): the design parameters (``core.params.DESIGN_PARAMETERS``; A, B, n
and u_max shared with the plant), ``stale_timeout``, ``maneuver_start``, ``autostart``, the
robot interface and ``allow_multiple_publishers``. Every value set is checked by the schema
first. ``eta``, ``stale_timeout``, ``maneuver_start`` and ``allow_multiple_publishers`` change
live; a change of any other design parameter is checked by building the new Design in the
parameter callback (refused with the DesignError message) and takes effect at the next
``~/start`` or activate. While unconfigured there is no design to compare with: configure
checks the values.

Live changes, ~/start, ~/stop and the lifecycle transitions only queue what changes
(``_Change``); the next state applies it before its input is computed and publishes the new
design record stamped with that state, so the record says exactly which inputs it governs.
"""
from __future__ import annotations

import math
import sys
import time
from typing import Any, Iterable

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
import numpy as np
from ptstab_ros import param_docs, protocol, spinning
from ptstab_ros.controller_core import (
    ControllerCore,
    DESIGN_CHANGE_PARAMETERS,
    DesignBuilder,
    Maneuver,
    WARN_THROTTLE,
)
from ptstab_ros.core.params import DESIGN_PARAMETERS
from ptstab_ros.core.system import DesignError
from ptstab_ros.diagnostics import controller_report, DIAGNOSTIC_NAME, to_status
from ptstab_ros.graph import graph_publishers, matchable_subscriptions
from ptstab_ros.node_parameters import (
    check_changes,
    declare,
    parameter_value,
    read,
    ros_type_name,
)
from ptstab_ros.param_schema import ParameterError, schema
from ptstab_ros.protocol import (
    DESIGN,
    DESIGN_QOS,
    DesignRecord,
    DIAGNOSTICS,
    INPUT,
    input_names,
    JOINT_STATES,
    JointStateReader,
    NS_PER_S,
    PEER_QOS,
    PUB_QOS,
    SerializedJointState,
    STATE,
    state_names,
    STATE_QOS,
    STATE_READERS,
    STATUS,
    status_names,
)
from ptstab_ros.robot_interface import RobotInterface
from rcl_interfaces.msg import SetParametersResult
import rclpy
from rclpy.clock import Clock, ClockType
from rclpy.event_handler import PublisherEventCallbacks, SubscriptionEventCallbacks
from rclpy.exceptions import ParameterException, ParameterUninitializedException
from rclpy.lifecycle import LifecycleNode, LifecycleState, TransitionCallbackReturn
from rclpy.parameter import Parameter
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray, String, UInt32
from std_srvs.srv import Trigger

__all__ = ['ControllerNode', 'main', 'PARAMETERS']

DIAGNOSTICS_PERIOD = 1.0
# How often the count of the other readers of `state` (the lockstep plant's start) is checked.
READERS_PERIOD = 0.2
# A design build longer than this (s) logs its verdict and duration.
SLOW_BUILD = 1.0
PARAMETERS = schema().node('controller')
# Checked when the node starts; the design parameters and the robot interface at configure.
_START_UP = ('eta', 'stale_timeout', 'maneuver_start', 'autostart', 'allow_multiple_publishers')


class ControllerNode(LifecycleNode):
    """Bounded prescribed-time controller of Xie & Zhou (see the module docstring)."""

    def __init__(self, node_name: str = 'controller', **kwargs: Any) -> None:
        # The design worker first: its process forks from a forkserver, not from this one.
        self._builder = DesignBuilder()
        self._builder.start()
        try:
            self._init(node_name, **kwargs)
        except BaseException:
            self._builder.close()   # a refused start-up leaves no worker behind
            raise

    def _init(self, node_name: str, **kwargs: Any) -> None:
        super().__init__(node_name, **kwargs)
        declare(self, PARAMETERS)
        start = read(self, {name: PARAMETERS[name] for name in _START_UP})
        self.autostart = start['autostart']
        self._eta = start['eta']
        self.stale_timeout = start['stale_timeout']
        self._start_param = start['maneuver_start']
        self.core = ControllerCore(log=self._log, on_record=self._publish_record)
        self.core.writer.allow = start['allow_multiple_publishers']
        self.core.writer.silence_s = self.stale_timeout
        self._candidate: tuple[dict[str, Any], Any] | None = None
        self.configure_error = ''
        self._report_configure_errors = True
        self.finalized = False
        self._reported = dict(self.core.counters)
        self.build_info: dict[str, Any] = {}
        self._publishers_io: list[Any] = []   # the configured node's topics
        self._state_sub: Any = None
        self._command_pub: Any = None
        self._readers_pub: Any = None
        self._readers_sent: int | None = None
        self._bound: Any = None
        self._interface = RobotInterface()

        # rclpy's default QoS-event handlers are one waitable each that every executor wake-up
        # walks in Python (12 per wait here): without them the lockstep loop runs 1.5x faster
        # (measured). The state subscription keeps the one that matters, incompatible QoS.
        self._quiet = PublisherEventCallbacks(use_default_callbacks=False)
        self._diag_pub = self.create_publisher(DiagnosticArray, DIAGNOSTICS, 10,
                                               event_callbacks=self._quiet)
        self.create_service(Trigger, '~/start', self._on_start)
        self.create_service(Trigger, '~/stop', self._on_stop)
        spinning.drop_parameter_events_handlers(self)  # fewer entities per executor wake-up
        # Wall-clock timers: the node clock stands still in lockstep when the plant does.
        self._steady = Clock(clock_type=ClockType.STEADY_TIME)
        self.create_timer(DIAGNOSTICS_PERIOD, self._publish_diagnostics, clock=self._steady)
        self._stale_timer = self.create_timer(self.stale_timeout / 4, self._check_stale,
                                              clock=self._steady)
        self.create_timer(READERS_PERIOD, self._report_readers, clock=self._steady)
        self.add_on_set_parameters_callback(self._on_set_parameters)
        self.add_post_set_parameters_callback(self._after_set_parameters)

    @property
    def phase(self) -> str:
        return self.core.phase

    @property
    def counters(self) -> dict[str, int]:
        return self.core.counters

    def destroy_node(self) -> None:
        self._builder.close()
        super().destroy_node()

    def _log(self, level: str, message: str) -> None:
        # One call site per severity: rclpy keys its logging state by call site.
        logger = self.get_logger()
        if level == 'info':
            logger.info(message)
        elif level == 'warning':
            logger.warning(message)
        else:
            logger.error(message)

    # ---------------------------------------------------------------- design builds
    def _build(self, values: dict[str, Any], request: str) -> tuple[Any, Any]:
        """
        Build and certify a design in the worker process; return (Design, Certificate).

        The states keep being answered meanwhile (spinning.serve_until). Raises DesignError
        with the reason (also when the build is interrupted: nothing of it applies). The
        verdict goes to the log and /diagnostics too, for a client that stopped waiting.
        """
        started = time.monotonic()
        self.build_info = {'request': request, 'in_progress': True, 'verdict': '',
                           'seconds': 0.0}
        future = self._builder.submit(values)
        verdict, result, error = 'accepted', None, None
        try:
            if not spinning.serve_until(self, future):
                future.cancel()
                self._builder.close()   # the build is abandoned with its worker
                error = DesignError('interrupted (the node is stopping)')
            else:
                result = future.result()
        except (DesignError, ValueError, TypeError) as exc:
            error = exc
        except Exception as exc:   # noqa: B902  (a worker that died: BrokenProcessPool)
            self._builder.close()
            error = DesignError(f'design build failed: {type(exc).__name__}: {exc}')
        seconds = time.monotonic() - started
        if error is not None:
            verdict = f'refused: {_one_line(error)}'
        self.build_info = {'request': request, 'in_progress': False, 'verdict': verdict,
                           'seconds': round(seconds, 3)}
        if seconds > SLOW_BUILD and self._report_configure_errors:
            self.get_logger().info(f'design build ({request}) took {seconds:.1f} s: {verdict}')
        if error is not None:
            raise error
        assert result is not None
        return result

    # ---------------------------------------------------------------- lifecycle
    def on_configure(self, state: LifecycleState) -> TransitionCallbackReturn:
        """Build and validate the design, create the topics; a bad design stays unconfigured."""
        # rclpy turns an exception out of a transition callback into a silent error.
        try:
            design, certificate = self._build(self._design_values(), 'configure')
        except (DesignError, ValueError, TypeError) as exc:
            return self._configure_failed(f'invalid design: {_one_line(exc)}')
        try:
            interface = RobotInterface.from_parameters(
                self._string_array('state_joints'), self._string_array('state_fields'),
                self.get_parameter('command_topic').value, design.n)
        except ValueError as exc:
            return self._configure_failed(f'invalid parameter: {_one_line(exc)}')
        self.configure_error = ''
        self._interface = interface
        maneuver = Maneuver.build(design, self._eta, certificate)
        quiet = self._quiet
        self._input_pub = self.create_publisher(JointState, INPUT, PUB_QOS,
                                                event_callbacks=quiet)
        self._status_pub = self.create_publisher(JointState, STATUS, PUB_QOS,
                                                 event_callbacks=quiet)
        self._design_pub = self.create_publisher(String, DESIGN, DESIGN_QOS,
                                                 event_callbacks=quiet)
        self._publishers_io = [self._input_pub, self._status_pub, self._design_pub]
        events = SubscriptionEventCallbacks(incompatible_qos=self._on_incompatible_qos,
                                            use_default_callbacks=False)
        n = design.n
        if interface.joints:
            # The x in use goes out on `state` (stamped as the joint state) for the recording.
            self._state_record = SerializedJointState(state_names(n), 'position')
            self._state_record_pub = self.create_publisher(JointState, STATE, PUB_QOS,
                                                           event_callbacks=quiet)
            self._publishers_io.append(self._state_record_pub)
            self._joint_names: list[str] | None = None
            self._joint_x = np.empty(n)
            self._state_sub = self.create_subscription(
                JointState, JOINT_STATES, self._on_joint_state, STATE_QOS,
                event_callbacks=events)
        else:
            self._state_reader = JointStateReader('position')
            # With each state's publisher GID: one writer per topic (ptstab_ros.one_writer).
            self._state_sub = spinning.create_subscription_with_gid(
                self, JointState, STATE, self._on_state, STATE_QOS, event_callbacks=events)
            # The other readers of `state` this node sees, for a lockstep plant's start.
            self._readers_pub = self.create_publisher(UInt32, STATE_READERS, DESIGN_QOS,
                                                      event_callbacks=quiet)
            self._readers_sent = None
            self._publishers_io.append(self._readers_pub)
            self._report_readers()
        if interface.command_topic:
            self._command = Float64MultiArray()
            self._command_pub = self.create_publisher(
                Float64MultiArray, interface.command_topic, PEER_QOS, event_callbacks=quiet)
            self._publishers_io.append(self._command_pub)
        # Announced now (it governs no input yet); the first state puts it in force.
        self._publish_record(self.core.configure(maneuver, self._start_from_parameter()))
        self._bind_design_io()
        self.get_logger().info(f'configured, design: {maneuver.describe()}')
        return TransitionCallbackReturn.SUCCESS

    def _configure_failed(self, reason: str) -> TransitionCallbackReturn:
        self.configure_error = reason
        if self._report_configure_errors:
            self.get_logger().error(f'configure failed: {reason}')
        return TransitionCallbackReturn.FAILURE

    def _string_array(self, name: str) -> list[str]:
        try:
            return list(self.get_parameter(name).value)
        except ParameterUninitializedException:
            return []

    def start_up(self) -> bool:
        """
        autostart: configure and activate.

        False, logging nothing, if the design is invalid (main prints ``configure_error`` as its
        one line).
        """
        self._report_configure_errors = False
        try:
            configured = self.trigger_configure() == TransitionCallbackReturn.SUCCESS
        finally:
            self._report_configure_errors = True
        if configured:
            self.trigger_activate()
        return configured

    def on_activate(self, state: LifecycleState) -> TransitionCallbackReturn:
        """Answer states with the law; a pending design change applies now, as at ~/start."""
        self.core.restart(self._start_from_parameter(), activating=True)
        return TransitionCallbackReturn.SUCCESS

    def on_deactivate(self, state: LifecycleState) -> TransitionCallbackReturn:
        self.core.stop('inactive')
        self.get_logger().info('deactivated: answering states with u = 0 until activate')
        return TransitionCallbackReturn.SUCCESS

    def on_cleanup(self, state: LifecycleState) -> TransitionCallbackReturn:
        self._release()
        self.get_logger().info('cleaned up: unconfigured, no design')
        return TransitionCallbackReturn.SUCCESS

    def on_shutdown(self, state: LifecycleState) -> TransitionCallbackReturn:
        self._release('finalized')
        self.finalized = True
        self.get_logger().info(f'shut down from {state.label}')
        return TransitionCallbackReturn.SUCCESS

    def _release(self, phase: str = 'unconfigured') -> None:
        if self._state_sub is not None:
            self.destroy_subscription(self._state_sub)
            self._state_sub = None
        for publisher in self._publishers_io:
            self.destroy_publisher(publisher)
        self._publishers_io = []
        self._command_pub = None
        self._readers_pub = None
        self._candidate = None
        self.core.release(phase)

    def _start_from_parameter(self) -> int | None:
        """Return the maneuver start the parameter sets, None for -1 (the next state)."""
        return round(self._start_param * NS_PER_S) if self._start_param >= 0 else None

    def configured(self) -> bool:
        return self.core.configured()

    # ---------------------------------------------------------------- parameters
    def _bind_design_io(self) -> None:
        """
        Build the messages of the design in force (serialized once, ptstab_ros.protocol).

        A step writes the stamp and values into their buffers. Called at configure and when a
        state brings in a changed design (B may change m).
        """
        self._bound = self.core.active.design
        m = self.core.m
        self._input = SerializedJointState(input_names(m), 'effort')
        self._effort = self._input.values
        self._status_out = SerializedJointState(status_names(m), 'position')
        self._status = self._status_out.values

    def _design_values(self, changes: dict[str, Any] | None = None) -> dict[str, Any]:
        """Return the design parameters that are set (core.params: defaults, or required)."""
        values = {}
        for name in DESIGN_PARAMETERS:
            try:
                values[name] = parameter_value(self.get_parameter(name))
            except ParameterUninitializedException:
                pass
        values.update(changes or {})
        return values

    def _on_set_parameters(self, params: list[Parameter]) -> SetParametersResult:
        """Validate without changing anything; a design change builds the candidate Design."""
        self._candidate = None
        try:
            checked = check_changes(params, PARAMETERS)
            changes = {name: value for name, value in checked.items()
                       if name in DESIGN_CHANGE_PARAMETERS}
            if 'eta' in checked and self.configured() and not changes:
                self.core.active.check_eta(checked['eta'])
            if changes and self.configured():
                eta = {name: value for name, value in checked.items() if name == 'eta'}
                values = self._design_values({**self.core.pending_changes, **changes, **eta})
                request = ', '.join(f'{k}={v}' for k, v in {**changes, **eta}.items())
                # In the worker process; the states keep being answered meanwhile.
                self._candidate = (changes, self._build(values, request))
        except (DesignError, ParameterError) as exc:
            return SetParametersResult(successful=False, reason=str(exc))
        return SetParametersResult(successful=True)

    def _after_set_parameters(self, params: list[Parameter]) -> None:
        for p in params:
            if p.name == 'eta':
                self._eta = float(p.value)
                self.core.set_eta(self._eta)
            elif p.name == 'stale_timeout':
                self.stale_timeout = float(p.value)
                self.core.writer.silence_s = self.stale_timeout
                self.destroy_timer(self._stale_timer)
                self._stale_timer = self.create_timer(self.stale_timeout / 4, self._check_stale,
                                                      clock=self._steady)
            elif p.name == 'maneuver_start':
                self._start_param = float(p.value)
                if self._start_param >= 0:
                    self.core.set_start(self._start_from_parameter())
            elif p.name == 'allow_multiple_publishers':
                self.core.writer.allow = bool(p.value)
        if self._candidate is not None:
            changes, (design, certificate) = self._candidate
            self._candidate = None
            self.core.set_pending(changes, Maneuver.build(design, self._eta, certificate))

    # ---------------------------------------------------------------- the loop
    def _on_incompatible_qos(self, info) -> None:
        self.get_logger().warning(
            f'state: a publisher with incompatible QoS (policy {info.last_policy_kind}) cannot'
            ' reach this controller; it needs reliable delivery',
            throttle_duration_sec=WARN_THROTTLE,
        )

    def _on_state(self, data: bytes, gid: bytes | None) -> None:
        """
        Answer a state as CDR bytes (no Python message is built) from publisher `gid`.

        Only the publisher of `state` the core follows is answered (ControllerCore.from_writer).
        """
        if not self.core.from_writer(gid):
            return
        try:
            stamp_ns, x = self._state_reader.read(data)
        except ValueError as exc:
            self.core.drop('dropped_length', f'state: {exc}')
            return
        self._answer(x, stamp_ns)

    def _on_joint_state(self, msg: JointState) -> None:
        """Return a robot's JointState: x_i = msg.<state_fields[i]>[index of state_joints[i]]."""
        names = msg.name
        core = self.core
        if names != self._joint_names:
            index = {name: k for k, name in enumerate(names)}
            missing = [j for j in self._interface.joints if j not in index]
            if missing:
                core.drop('dropped_joints',
                          f'joint_states: no joint {", ".join(missing)} in {list(names)}')
                return
            self._joint_names = list(names)
            self._joint_index = [index[j] for j in self._interface.joints]
        x = self._joint_x
        for i, (field, k) in enumerate(zip(self._interface.fields, self._joint_index)):
            values = getattr(msg, field)
            if k >= len(values):
                core.drop('dropped_joints',
                          f'joint_states: {len(values)} {field} values for {len(names)} '
                          f'joints, none for {self._interface.joints[i]}')
                return
            x[i] = values[k]
        stamp = msg.header.stamp
        if self._answer(x.copy(), protocol.stamp_ns(stamp)):
            # The x in use, for the recording: state, input and status pair by this stamp.
            self._state_record.values[:] = x
            self._state_record.set_stamp(stamp.sec, stamp.nanosec)
            self._state_record_pub.publish(self._state_record.data())

    def _send_input(self) -> None:
        """Return the robot's command (if any) first, then the stamped input."""
        if self._command_pub is not None:
            self._command.data = self._effort.tolist()
            self._command_pub.publish(self._command)
        self._input_pub.publish(self._input.data())

    def _answer(self, x: np.ndarray, stamp_ns: int) -> bool:
        """Answer the state x stamped `stamp_ns` (ControllerCore.answer); False if dropped."""
        u, status = self.core.answer(stamp_ns, x)
        if u is None:
            return False
        if status is None:           # the last state again: the same answer again
            self._send_input()
            return False
        if self.core.active.design is not self._bound:
            self._bind_design_io()   # the record of the new design is out already
        self._effort[:] = u
        sec, nanosec = divmod(stamp_ns, NS_PER_S)
        self._input.set_stamp(sec, nanosec)
        self._send_input()
        self._status[:] = status
        self._status_out.set_stamp(sec, nanosec)
        self._status_pub.publish(self._status_out.data())
        return True

    def _report_readers(self) -> None:
        """
        Publish how many subscriptions of `state` besides this node's the graph shows.

        A new lockstep plant waits until it has matched that many (plant_sim.start_gate):
        this node discovered a running recorder long ago, the new plant may not have yet.
        Only those the plant's QoS can reach count; sent when the count changes.
        """
        if self._readers_pub is None:
            return
        count = matchable_subscriptions(self, self._state_sub.topic_name, PUB_QOS,
                                        exclude_node=self.get_fully_qualified_name())
        if count != self._readers_sent:
            self._readers_sent = count
            self._readers_pub.publish(UInt32(data=count))

    def _check_stale(self) -> None:
        if self.core.check_stale(self.stale_timeout):
            self._effort[:] = 0.0
            self._input.set_stamp(*self.get_clock().now().seconds_nanoseconds())
            self._send_input()

    # ---------------------------------------------------------------- services
    def _on_start(self, _request: Trigger.Request, response: Trigger.Response
                  ) -> Trigger.Response:
        refusal = self.core.active_or_refusal()
        response.success = not refusal
        response.message = refusal or self.core.restart(None)
        return response

    def _on_stop(self, _request: Trigger.Request, response: Trigger.Response
                 ) -> Trigger.Response:
        refusal = self.core.active_or_refusal()
        response.success = not refusal
        if refusal:
            response.message = refusal
            return response
        self.core.stop()
        response.message = 'stopped: answering states with u = 0 until ~/start'
        self.get_logger().info(response.message)
        return response

    # ---------------------------------------------------------------- outputs
    def _publish_record(self, record: DesignRecord) -> None:
        self._design_pub.publish(String(data=record.to_json()))

    def diagnostic_status(self) -> DiagnosticStatus:
        """Return the node's DiagnosticStatus (drops and non-finite inputs since the last)."""
        publishers = None
        if self._state_sub is not None and not self._interface.joints:
            self.core.writer.update_graph(graph_publishers(self, self._state_sub.topic_name))
            publishers = self.core.writer.report()
        level, message, values = controller_report(
            self.core, self._reported, self.configure_error, self.build_info, publishers)
        self._reported = dict(self.core.counters)
        return to_status(level, message, values, DIAGNOSTIC_NAME, self.get_name())

    def _publish_diagnostics(self) -> None:
        msg = DiagnosticArray()
        msg.header.stamp = self.get_clock().now().to_msg()
        msg.status = [self.diagnostic_status()]
        self._diag_pub.publish(msg)

    def summary(self) -> str:
        """One line of counters for the exit log."""
        return 'controller summary: phase=' + self.phase + ' ' + ' '.join(
            f'{k}={v}' for k, v in self.counters.items())


def _one_line(exc: BaseException) -> str:
    return ' '.join(str(exc).split())


class CommandLineParameterError(ValueError):
    """A `-p name:=value` whose type does not fit the declared parameter."""


_CLI_TYPES = {'bool': bool, 'int': int, 'double': float, 'string': str}


def _check_command_line_types(args: Iterable[str] | None) -> None:
    """
    Refuse `-p name:=value` of the wrong type the way rclpy refuses it alone.

    rcl drops such an override of a parameter the file also sets without a word (the file's
    value stays).
    """
    import yaml
    argv = list(sys.argv if args is None else args)
    for flag, item in zip(argv, argv[1:]):
        if flag not in ('-p', '--param') or ':=' not in item:
            continue
        name, text = item.split(':=', 1)
        param = PARAMETERS.get(name)
        if param is None:
            continue
        try:
            value = yaml.safe_load(text)
        except yaml.YAMLError:
            value = text
        expected = list if param.is_array else _CLI_TYPES[param.kind]
        if isinstance(value, bool) != (expected is bool) or not isinstance(value, expected):
            found = {bool: 'BOOL', int: 'INTEGER', float: 'DOUBLE', str: 'STRING',
                     list: 'ARRAY'}.get(type(value), type(value).__name__)
            raise CommandLineParameterError(
                f"Trying to set parameter '{name}' to '{text}' of type '{found}', expecting"
                f" type '{ros_type_name(param)}'{_double_hint(param.kind, value, text)}")


def _double_hint(kind: str, value: Any, text: str) -> str:
    """
    Return how to write a number ROS reads as another type (YAML 1.1), or ''.

    ``1e-6`` (no '.' before the exponent) is a string to ROS, ``2`` an integer: a double
    parameter needs ``1.0e-6`` and ``2.0``.
    """
    if kind != 'double' or isinstance(value, bool):
        return ''
    if isinstance(value, int):
        return f': write {value}.0 for a double'
    if isinstance(value, str):
        try:
            number = float(text)
        except ValueError:
            return ''
        mantissa, sep, exponent = text.lower().partition('e')
        if sep and math.isfinite(number) and '.' not in mantissa:
            return (f': write {mantissa}.0e{exponent} (ROS reads a number without a '
                    "'.' before its exponent as a string)")
    return ''


class StartUpRefused(Exception):
    """
    A controller that refuses to start: ``line`` is the one stderr line of its exit 2.

    ``node`` is the unconfigured node of a refused configure (autostart), for the caller to
    destroy; None when the node could not be created.
    """

    def __init__(self, line: str, node: ControllerNode | None = None) -> None:
        super().__init__(line)
        self.line, self.node = line, node


def start_node(args: Iterable[str] | None = None, **node_kwargs: Any) -> ControllerNode:
    """
    Return the controller of the command line `args` (rclpy initialized with them).

    With autostart the node is configured and active. Raises StartUpRefused with the one line
    `main` prints for a bad parameter or design. The start-up path of the executable, in
    process: `node_kwargs` (e.g. an rclpy ``context``) go to the node.
    """
    try:
        _check_command_line_types(args)
        node = ControllerNode(**node_kwargs)
    except DesignError as exc:
        raise StartUpRefused(f'controller: invalid design: {_one_line(exc)}') from None
    except (ParameterException, ParameterError, CommandLineParameterError) as exc:
        raise StartUpRefused(f'controller: invalid parameter: {_one_line(exc)}') from None
    if node.autostart:
        if not node.start_up():
            raise StartUpRefused(f'controller: {node.configure_error}', node)
    else:
        node.get_logger().info('unconfigured (autostart false): waiting for configure')
    return node


def main(args: Iterable[str] | None = None) -> int:
    """Entry point of the `controller` executable; exit 2 (one stderr line) on a bad design."""
    args = None if args is None else list(args)    # read twice: help, then rclpy
    param_docs.exit_on_help('controller', args)
    spinning.init(args)
    node = None
    try:
        try:
            node = start_node(args)
        except StartUpRefused as refusal:
            print(refusal.line, file=sys.stderr)
            if refusal.node is not None:
                spinning.exit_within(2)
                refusal.node.destroy_node()
            spinning.refused_start_up()
        spinning.spin(node, lambda: node.finalized)
    finally:
        # The code of an exit armed above (2) stands; an exception on its way out exits 1.
        spinning.exit_within(0 if sys.exc_info()[0] is None else 1)
        if node is not None:
            summary, logger_name = node.summary(), node.get_logger().name
            node.destroy_node()
            # After destroy_node: the summary goes to the console only, not to /rosout.
            rclpy.logging.get_logger(logger_name).info(summary)
        rclpy.try_shutdown()
    return 0


if __name__ == '__main__':
    sys.exit(main())
