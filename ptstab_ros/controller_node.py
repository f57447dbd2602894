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
  /diagnostics diagnostic_msgs/DiagnosticArray out, 1 Hz of wall time

Services (std_srvs/Trigger, while active): ``~/start`` restarts the maneuver at the next state
and applies an accepted design change; ``~/stop`` answers every state with u = 0 until the next
``~/start``. Plus the lifecycle services (``~/change_state``, ``~/get_state``, ...).

Parameters: every entry of ``ptstab_ros.core.params.DESIGN_PARAMETERS`` plus ``stale_timeout``
and ``maneuver_start``. ``eta``, ``stale_timeout`` and ``maneuver_start`` change live; a change
of any other design parameter is checked by building the new Design in the parameter callback
(refused with the DesignError message) and takes effect at the next ``~/start`` or activate.
While unconfigured there is no design to compare with: configure checks the values.

Live changes, ~/start, ~/stop and the lifecycle transitions only queue what changes
(``_Change``); the next state applies it before its input is computed and publishes the new
design record stamped with that state, so the record says exactly which inputs it governs.
"""
from __future__ import annotations

import array
import copy
import math
import sys
import time
from typing import Any, Iterable

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
import numpy as np
from ptstab_ros import protocol, spinning
from ptstab_ros.core.design import Design
from ptstab_ros.core.laws import make_law, StatusEvaluator, StepEvaluator
from ptstab_ros.core.params import certified_from_params, DESIGN_PARAMETERS
from ptstab_ros.core.system import DesignError
from ptstab_ros.protocol import (
    DESIGN,
    DESIGN_QOS,
    DesignRecord,
    DIAGNOSTICS,
    INPUT,
    input_names,
    JOINT_STATES,
    JointStateReader,
    maneuver_time,
    NS_PER_S,
    PEER_QOS,
    PUB_QOS,
    SerializedJointState,
    STATE,
    state_names,
    STATE_QOS,
    STATUS,
    status_names,
)
from ptstab_ros.robot_interface import RobotInterface
from rcl_interfaces.msg import (
    FloatingPointRange,
    IntegerRange,
    ParameterDescriptor,
    ParameterType,
    SetParametersResult,
)
import rclpy
from rclpy.clock import Clock, ClockType
from rclpy.event_handler import PublisherEventCallbacks, SubscriptionEventCallbacks
from rclpy.exceptions import ParameterException, ParameterUninitializedException
from rclpy.lifecycle import LifecycleNode, LifecycleState, TransitionCallbackReturn
from rclpy.parameter import Parameter
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray, String
from std_srvs.srv import Trigger

__all__ = ['ControllerNode', 'main', 'LIVE_PARAMETERS', 'DESIGN_CHANGE_PARAMETERS']

WARN_THROTTLE = 1.0
DIAGNOSTICS_PERIOD = 1.0
DIAGNOSTIC_NAME = 'ptstab_ros/controller'
LIVE_PARAMETERS = ('eta', 'stale_timeout', 'maneuver_start')
DESIGN_CHANGE_PARAMETERS = tuple(name for name in DESIGN_PARAMETERS if name not in ('eta', 'n'))
COUNTERS = ('states', 'inputs', 'dropped_length', 'dropped_nonfinite', 'dropped_stamp',
            'dropped_joints', 'reanswered', 'nonfinite_inputs', 'saturated_steps',
            'stale_events', 'maneuvers', 'slow_samples')
# A state stamp interval above the certified sample time by more than this share is outside
# the sampled-data certificate (counted as slow_samples, WARN in /diagnostics); the share
# covers the whole-ns rounding of stamps.
SAMPLE_TIME_TOLERANCE = 1e-3

_TYPES = {'double': ParameterType.PARAMETER_DOUBLE,
          'double_array': ParameterType.PARAMETER_DOUBLE_ARRAY,
          'integer': ParameterType.PARAMETER_INTEGER,
          'string': ParameterType.PARAMETER_STRING}
# Inclusive ranges rclpy enforces; the strict inequalities (u_max > 0, D > 0, T_c < T, ...) are
# the Design's, which names the parameter and the bound.
_NONNEGATIVE = ('u_max', 'D', 'gamma0', 'T', 'T_c', 'margin', 'eta', 'sample_time',
                'epsilon')


class _Maneuver:
    """The frozen snapshot one state callback reads: design, law, status table, eta, record."""

    __slots__ = ('design', 'law', 'status', 'step', 'eta', 'record', 'certificate', 'sample_ns')

    def __init__(self, design: Design, law: Any, eta: float, certificate: Any = None) -> None:
        self.design = design
        self.law = law
        self.status = StatusEvaluator(design)
        self.step = StepEvaluator(law, self.status)   # law and status in one table evaluation
        self.eta = eta
        self.certificate = certificate
        self.record = DesignRecord.of_design(
            design, eta, certificate=None if certificate is None else certificate.to_dict())
        dt = certificate.sample_time if certificate is not None else 0.0
        self.sample_ns = round(dt * NS_PER_S * (1 + SAMPLE_TIME_TOLERANCE)) if dt else 0

    @classmethod
    def build(cls, design: Design, eta: float, certificate: Any = None) -> '_Maneuver':
        return cls(design, make_law(design, eta), eta, certificate)

    def check_eta(self, eta: float) -> None:
        """Refuse eta above eta_max: a sampled-data certificate covers 0 <= eta <= eta_max only."""
        cert = self.certificate
        if cert is not None and cert.eta_max is not None and eta > cert.eta_max:
            raise DesignError(f'eta = {eta:g} is not certified at sample_time = '
                              f'{cert.sample_time:g} s: eta <= {cert.eta_max:g} is')

    def with_eta(self, eta: float) -> '_Maneuver':
        """Return the same design and tables with the law at another eta."""
        new = copy.copy(self)
        new.law, new.eta = make_law(self.design, eta), eta
        new.step = StepEvaluator(new.law, new.status)
        new.record = self.record.replace(eta=eta)
        return new

    def describe(self) -> str:
        d = self.design
        return (f'law={d.law} schedule={d.schedule} gamma0={d.gamma0:.6g} T={d.T:g} '
                f'T_c={d.T_c:g} gamma_c={d.gamma_c:.6g} eta={self.eta:g}')


_KEEP = object()   # _Change.start_ns: the maneuver start stays


class _Change:
    """
    What the next accepted state puts in force before its input is computed.

    Live parameters, ~/start, ~/stop and the lifecycle transitions only fill this in (later
    requests override earlier ones); the state path applies it at a state boundary and
    publishes the design record stamped with that state. So every input is governed by the
    one record stamped at or before it, published before it, and no request can land between
    a record and the inputs it governs.
    """

    __slots__ = ('maneuver', 'start_ns', 'zero')

    def __init__(self) -> None:
        self.maneuver: _Maneuver | None = None   # None: the maneuver in force stays
        self.start_ns: Any = _KEEP               # None: the maneuver starts at that state
        self.zero: bool | None = None            # True: u = 0 (stopped, inactive)


def _parameter_value(param: Parameter) -> Any:
    value = param.value
    if isinstance(value, array.array):
        return value.tolist()
    return value


def _descriptor(name: str, kind: str, description: str, read_only: bool = False
                ) -> ParameterDescriptor:
    desc = ParameterDescriptor(name=name, type=_TYPES[kind], description=description,
                               read_only=read_only)
    if name in _NONNEGATIVE:
        desc.floating_point_range = [FloatingPointRange(from_value=0.0, to_value=math.inf)]
    elif name == 'n':
        desc.integer_range = [IntegerRange(from_value=0, to_value=10000, step=1)]
    return desc


class ControllerNode(LifecycleNode):
    """Bounded prescribed-time controller of Xie & Zhou (see the module docstring)."""

    def __init__(self, node_name: str = 'controller', **kwargs: Any) -> None:
        super().__init__(node_name, **kwargs)
        self._declare_parameters()
        self.autostart = bool(self.get_parameter('autostart').value)
        self._eta = self._check_eta(self.get_parameter('eta').value)
        self.stale_timeout = self._check_stale_timeout(self.get_parameter('stale_timeout').value)
        self._start_param = self._check_maneuver_start(self.get_parameter('maneuver_start').value)
        self._active: _Maneuver | None = None
        self._pending: _Maneuver | None = None
        self._pending_changes: dict[str, Any] = {}
        self._candidate: tuple[dict[str, Any], Design] | None = None
        self.configure_error = ''
        self._report_configure_errors = True
        self.finalized = False

        self.counters = dict.fromkeys(COUNTERS, 0)
        self._reported = dict(self.counters)
        self.phase = 'unconfigured'
        self._stale_episode = False
        self._change: _Change | None = None
        self._zero = True
        self._start_ns: int | None = None
        self._last_stamp_ns: int | None = None
        self._max_interval_ns = 0
        self._last_state_wall = time.monotonic()
        self._last_x = np.empty(0)
        self._publishers_io: list[Any] = []   # the configured node's topics
        self._state_sub: Any = None
        self._command_pub: Any = None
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
        self.add_on_set_parameters_callback(self._on_set_parameters)
        self.add_post_set_parameters_callback(self._after_set_parameters)

    # ---------------------------------------------------------------- lifecycle
    def on_configure(self, state: LifecycleState) -> TransitionCallbackReturn:
        """Build and validate the design, create the topics; a bad design stays unconfigured."""
        # rclpy turns an exception out of a transition callback into a silent error.
        try:
            design, certificate = certified_from_params(self._design_values())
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
        self._active = _Maneuver.build(design, self._eta, certificate)
        self._bind_design_io()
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
        if interface.joints:
            # The x in use goes out on `state` (stamped as the joint state) for the recording.
            self._state_record = SerializedJointState(state_names(self._n), 'position')
            self._state_record_pub = self.create_publisher(JointState, STATE, PUB_QOS,
                                                           event_callbacks=quiet)
            self._publishers_io.append(self._state_record_pub)
            self._joint_names: list[str] | None = None
            self._joint_x = np.empty(self._n)
            self._state_sub = self.create_subscription(
                JointState, JOINT_STATES, self._on_joint_state, STATE_QOS,
                event_callbacks=events)
        else:
            self._state_sub = self.create_subscription(
                JointState, STATE, self._on_state, STATE_QOS, event_callbacks=events,
                raw=True)
        if interface.command_topic:
            self._command = Float64MultiArray()
            self._command_pub = self.create_publisher(
                Float64MultiArray, interface.command_topic, PEER_QOS, event_callbacks=quiet)
            self._publishers_io.append(self._command_pub)
        self._zero = True
        self._start_ns = None
        self._last_stamp_ns = None
        self.phase = 'inactive'
        # Announced now (it governs no input yet); the first state puts it in force.
        self._queue().start_ns = self._start_from_parameter()
        self._publish_design(-1, self._start_from_parameter())
        self.get_logger().info(f'configured, design: {self._active.describe()}')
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
        self._restart(activating=True)
        return TransitionCallbackReturn.SUCCESS

    def on_deactivate(self, state: LifecycleState) -> TransitionCallbackReturn:
        self._queue().zero = True
        self.phase = 'inactive'
        self._stale_episode = False
        self.get_logger().info('deactivated: answering states with u = 0 until activate')
        return TransitionCallbackReturn.SUCCESS

    def on_cleanup(self, state: LifecycleState) -> TransitionCallbackReturn:
        self._release()
        self.get_logger().info('cleaned up: unconfigured, no design')
        return TransitionCallbackReturn.SUCCESS

    def on_shutdown(self, state: LifecycleState) -> TransitionCallbackReturn:
        self._release()
        self.phase = 'finalized'
        self.finalized = True
        self.get_logger().info(f'shut down from {state.label}')
        return TransitionCallbackReturn.SUCCESS

    def _release(self) -> None:
        if self._state_sub is not None:
            self.destroy_subscription(self._state_sub)
            self._state_sub = None
        for publisher in self._publishers_io:
            self.destroy_publisher(publisher)
        self._publishers_io = []
        self._command_pub = None
        self._active = self._pending = self._candidate = self._change = None
        self._pending_changes = {}
        self.phase = 'unconfigured'

    def _start_from_parameter(self) -> int | None:
        """Return the maneuver start the parameter sets, None for -1 (the next state)."""
        return round(self._start_param * NS_PER_S) if self._start_param >= 0 else None

    def _queue(self) -> _Change:
        """Return the change the next state applies (created on first use)."""
        if self._change is None:
            self._change = _Change()
        return self._change

    def configured(self) -> bool:
        return self._active is not None

    # ---------------------------------------------------------------- parameters
    def _declare_parameters(self) -> None:
        for name, (kind, default, description) in DESIGN_PARAMETERS.items():
            desc = _descriptor(name, kind, description, read_only=name == 'n')
            if kind == 'double_array':
                # An empty default cannot carry a type; undeclared arrays read as [].
                self.declare_parameter(name, Parameter.Type.DOUBLE_ARRAY, desc)
            else:
                self.declare_parameter(name, default, desc)
        self.declare_parameter('stale_timeout', 0.5, ParameterDescriptor(
            name='stale_timeout', type=ParameterType.PARAMETER_DOUBLE,
            description='s of wall time without a state after which a running controller '
                        'publishes u = 0 (phase stale) until states resume; > 0',
            floating_point_range=[FloatingPointRange(from_value=0.0, to_value=math.inf)]))
        self.declare_parameter('autostart', True, ParameterDescriptor(
            name='autostart', type=ParameterType.PARAMETER_BOOL, read_only=True,
            description='configure and activate at start-up (exit 2 if the design is invalid); '
                        'false: wait unconfigured for the lifecycle transitions'))
        self.declare_parameter('state_joints', Parameter.Type.STRING_ARRAY, ParameterDescriptor(
            name='state_joints', type=ParameterType.PARAMETER_STRING_ARRAY, read_only=True,
            description='robot interface: the joint of each state component x1..xn in the '
                        "'joint_states' topic (sensor_msgs/JointState, joints in any order, "
                        "others ignored); unset: x = position of 'state'"))
        self.declare_parameter('state_fields', Parameter.Type.STRING_ARRAY, ParameterDescriptor(
            name='state_fields', type=ParameterType.PARAMETER_STRING_ARRAY, read_only=True,
            description='with state_joints: position, velocity or effort for each state '
                        'component; unset: position'))
        self.declare_parameter('command_topic', '', ParameterDescriptor(
            name='command_topic', type=ParameterType.PARAMETER_STRING, read_only=True,
            description='robot interface: also publish u as std_msgs/Float64MultiArray here '
                        '(a ros2_control forward command controller, e.g. '
                        '/effort_controller/commands); empty: none'))
        self.declare_parameter('maneuver_start', -1.0, ParameterDescriptor(
            name='maneuver_start', type=ParameterType.PARAMETER_DOUBLE,
            description='start of the maneuver on the node clock in s (t = stamp - '
                        'maneuver_start); -1: the stamp of the first state after start-up '
                        'or ~/start. Lets a restarted controller resume a maneuver.'))

    def _bind_design_io(self) -> None:
        """
        Sizes and input bound of the active design, and the prebuilt messages that carry them.

        The input and status messages are serialized once (ptstab_ros.protocol); a step writes
        the stamp and values into their buffers. ``_effort`` and ``_status`` are views on those
        values. Called at configure and when a state brings in a changed design (B may change m).
        """
        design = self._active.design
        self._n, self._m = design.n, design.m
        self._u_max = design.system.u_max
        self._state_reader = JointStateReader('position')
        self._input = SerializedJointState(input_names(self._m), 'effort')
        self._effort = self._input.values
        self._status_out = SerializedJointState(status_names(self._m), 'position')
        self._status = self._status_out.values

    def _design_values(self, changes: dict[str, Any] | None = None) -> dict[str, Any]:
        values = {}
        for name in DESIGN_PARAMETERS:
            try:
                values[name] = _parameter_value(self.get_parameter(name))
            except ParameterUninitializedException:
                values[name] = DESIGN_PARAMETERS[name][1]
        values.update(changes or {})
        return values

    @staticmethod
    def _check_eta(value: float) -> float:
        value = float(value)
        if not (math.isfinite(value) and value >= 0):
            raise DesignError(f'eta must be a finite number >= 0, got {value}')
        return value

    @staticmethod
    def _check_stale_timeout(value: float) -> float:
        value = float(value)
        if not (math.isfinite(value) and value > 0):
            raise DesignError(f'stale_timeout must be a finite number > 0 s, got {value}')
        return value

    @staticmethod
    def _check_maneuver_start(value: float) -> float:
        value = float(value)
        if not (math.isfinite(value) and (value >= 0 or value == -1.0)):
            raise DesignError(f'maneuver_start must be -1 (first state) or a time >= 0 s, '
                              f'got {value}')
        return value

    def _on_set_parameters(self, params: list[Parameter]) -> SetParametersResult:
        """Validate without changing anything; a design change builds the candidate Design."""
        self._candidate = None
        changes = {}
        try:
            for p in params:
                if p.name == 'eta':
                    self._check_eta(p.value)
                    if self.configured() and not any(q.name in DESIGN_CHANGE_PARAMETERS
                                                     for q in params):
                        self._active.check_eta(float(p.value))
                elif p.name == 'stale_timeout':
                    self._check_stale_timeout(p.value)
                elif p.name == 'maneuver_start':
                    self._check_maneuver_start(p.value)
                if p.name in DESIGN_CHANGE_PARAMETERS:
                    changes[p.name] = _parameter_value(p)
            if changes and self.configured():
                eta = {p.name: _parameter_value(p) for p in params if p.name == 'eta'}
                values = self._design_values({**self._pending_changes, **changes, **eta})
                started = time.monotonic()
                candidate = certified_from_params(values)
                # Building takes a second or two on this executor: not the plant's fault.
                self._last_state_wall += time.monotonic() - started
                self._candidate = (changes, candidate)
        except DesignError as exc:
            return SetParametersResult(successful=False, reason=str(exc))
        return SetParametersResult(successful=True)

    def _after_set_parameters(self, params: list[Parameter]) -> None:
        for p in params:
            if p.name == 'eta':
                self._eta = float(p.value)
                if not self.configured():
                    continue
                change = self._queue()
                change.maneuver = (change.maneuver or self._active).with_eta(self._eta)
                if self._pending is not None:
                    self._pending = self._pending.with_eta(self._eta)
                self.get_logger().info(f'eta = {self._eta:g} in force from the next state')
            elif p.name == 'stale_timeout':
                self.stale_timeout = float(p.value)
                self.destroy_timer(self._stale_timer)
                self._stale_timer = self.create_timer(self.stale_timeout / 4, self._check_stale,
                                                      clock=self._steady)
            elif p.name == 'maneuver_start':
                self._start_param = float(p.value)
                if self._start_param >= 0 and self.configured():
                    self._queue().start_ns = self._start_from_parameter()
        if self._candidate is not None:
            changes, candidate = self._candidate
            self._candidate = None
            self._pending_changes.update(changes)
            self._pending = _Maneuver.build(candidate[0], self._eta, candidate[1])
            text = ', '.join(f'{k}={v}' for k, v in self._pending_changes.items())
            self.get_logger().info(f'design change accepted ({text}): '
                                   f'{self._pending.describe()}; applies at the next ~/start')

    # ---------------------------------------------------------------- the loop
    def _on_incompatible_qos(self, info) -> None:
        self.get_logger().warning(
            f'state: a publisher with incompatible QoS (policy {info.last_policy_kind}) cannot'
            ' reach this controller; it needs reliable delivery',
            throttle_duration_sec=WARN_THROTTLE,
        )

    def _on_state(self, data: bytes) -> None:
        """Return a state as CDR bytes (a raw subscription: no Python message is built)."""
        try:
            stamp_ns, x = self._state_reader.read(data)
        except ValueError as exc:
            x, reason = (), str(exc)
        else:
            reason = f'expected {self._n} positions, got {len(x)}'
        if len(x) != self._n:
            self.counters['dropped_length'] += 1
            self.get_logger().warning(f'state: {reason}; dropped',
                                      throttle_duration_sec=WARN_THROTTLE)
            return
        self._answer(x, stamp_ns)

    def _on_joint_state(self, msg: JointState) -> None:
        """Return a robot's JointState: x_i = msg.<state_fields[i]>[index of state_joints[i]]."""
        names = msg.name
        if names != self._joint_names:
            index = {name: k for k, name in enumerate(names)}
            missing = [j for j in self._interface.joints if j not in index]
            if missing:
                self.counters['dropped_joints'] += 1
                self.get_logger().warning(
                    f'joint_states: no joint {", ".join(missing)} in {list(names)}; dropped',
                    throttle_duration_sec=WARN_THROTTLE)
                return
            self._joint_names = list(names)
            self._joint_index = [index[j] for j in self._interface.joints]
        x = self._joint_x
        for i, (field, k) in enumerate(zip(self._interface.fields, self._joint_index)):
            values = getattr(msg, field)
            if k >= len(values):
                self.counters['dropped_joints'] += 1
                self.get_logger().warning(
                    f'joint_states: {len(values)} {field} values for {len(names)} joints, '
                    f'none for {self._interface.joints[i]}; dropped',
                    throttle_duration_sec=WARN_THROTTLE)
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
        """Answer the state x stamped `stamp_ns`; False if it is dropped (counted)."""
        c = self.counters
        # A finite sum implies finite entries; only a non-finite sum needs the full check.
        if not math.isfinite(x.sum()) and not np.isfinite(x).all():
            c['dropped_nonfinite'] += 1
            self.get_logger().warning(f'state: non-finite position {x.tolist()}; dropped',
                                      throttle_duration_sec=WARN_THROTTLE)
            return False
        last = self._last_stamp_ns
        if last is not None and stamp_ns <= last:
            c['dropped_stamp'] += 1
            if stamp_ns == last and np.array_equal(x, self._last_x):
                # A lockstep plant re-sends a state whose answer it has not seen: answer again.
                c['reanswered'] += 1
                self._send_input()
                return False
            self.get_logger().warning(
                f'state: stamp {stamp_ns * 1e-9:.9f} s not after the last accepted '
                f'{last * 1e-9:.9f} s; dropped', throttle_duration_sec=WARN_THROTTLE)
            return False
        sample_ns = self._active.sample_ns
        if last is not None and sample_ns and stamp_ns - last > sample_ns:
            c['slow_samples'] += 1
            self._max_interval_ns = max(self._max_interval_ns, stamp_ns - last)
        self._last_stamp_ns = stamp_ns
        if self._change is not None:
            self._apply_change(stamp_ns)
        snap = self._active
        t = maneuver_time(stamp_ns, self._start_ns)
        # The critical path of the loop: the input goes out first; the plant integrates while
        # this node does the bookkeeping and the status below (measured in bench_pingpong).
        stopped = self._zero
        if stopped:
            self._effort[:] = 0.0
        else:
            u, U = snap.step(t, x)
            if not math.isfinite(u.sum()):
                c['nonfinite_inputs'] += 1
                self.get_logger().error(f'law gave non-finite u = {u.tolist()} at t = {t:g}; '
                                        'publishing u = 0', throttle_duration_sec=WARN_THROTTLE)
                u = U = np.zeros(self._m)
            self._effort[:] = u
        sec, nanosec = divmod(stamp_ns, NS_PER_S)
        self._input.set_stamp(sec, nanosec)
        self._send_input()
        self._last_x = x   # not written to after this call (a message's own buffer, a copy)
        self._last_state_wall = time.monotonic()
        c['states'] += 1
        c['inputs'] += 1
        status = self._status
        if stopped:
            status[3:] = 0.0
            gamma, V = snap.status(t, x)
        else:
            gamma, V = snap.step.status(x)   # the row of the law's t: no second table look-up
            saturated = bool((np.abs(U) > self._u_max).any())
            c['saturated_steps'] += saturated
            status[3] = saturated
            status[4:] = U
            self.phase = 'running' if t < snap.design.T_c else 'frozen'
        status[0] = t
        status[1], status[2] = gamma, V
        self._status_out.set_stamp(sec, nanosec)
        self._status_pub.publish(self._status_out.data())
        if self._stale_episode:
            self._stale_episode = False
            self.get_logger().info('states resumed')
        return True

    def _apply_change(self, stamp_ns: int) -> None:
        """Put the queued change in force from the state stamped `stamp_ns`, and say so."""
        change, self._change = self._change, None
        if change.maneuver is not None:
            resized = change.maneuver.design is not self._active.design
            self._active = change.maneuver
            if resized:
                self._bind_design_io()
        if change.zero is not None:
            self._zero = change.zero
        if change.start_ns is not _KEEP:
            self._start_ns = change.start_ns
        if self._start_ns is None:
            self._start_ns = stamp_ns
            self.counters['maneuvers'] += 1
            self.get_logger().info(f'maneuver {self.counters["maneuvers"]} starts at '
                                   f'{stamp_ns * 1e-9:.9f} s: {self._active.describe()}')
        self._publish_design(stamp_ns, self._start_ns)

    def _check_stale(self) -> None:
        if self.phase not in ('running', 'frozen', 'stale'):
            return
        if time.monotonic() - self._last_state_wall <= self.stale_timeout:
            return
        if not self._stale_episode:
            self._stale_episode = True
            self.counters['stale_events'] += 1
            self.get_logger().warning(f'no state for {self.stale_timeout:g} s: publishing u = 0')
        self.phase = 'stale'
        self._effort[:] = 0.0
        self._input.set_stamp(*self.get_clock().now().seconds_nanoseconds())
        self._send_input()

    # ---------------------------------------------------------------- services
    def _restart(self, activating: bool) -> str:
        """
        Restart the maneuver at the next state, with a pending design change if any.

        ~/start restarts the maneuver clock at the next state; activate keeps a maneuver_start
        parameter >= 0 (a resumed maneuver).
        """
        assert self._active is not None
        change = self._queue()
        changed = self._pending is not None
        if changed:
            change.maneuver = self._pending
            self._n = self._pending.design.n   # the size of the states to come
            self._pending = None
            applied = ', '.join(f'{k}={v}' for k, v in self._pending_changes.items())
            self._pending_changes = {}
        change.start_ns = self._start_from_parameter() if activating else None
        change.zero = False
        self._last_stamp_ns = None   # a reset plant starts its stamps again
        self.phase = 'waiting'
        self._stale_episode = False
        what = f'new design ({applied})' if changed else 'unchanged design'
        message = (f'maneuver restarts at the next state with the {what}: '
                   f'{(change.maneuver or self._active).describe()}')
        self.get_logger().info(f'activated: {message}' if activating else message)
        return message

    def _refused_unless_active(self, response: Trigger.Response) -> bool:
        if self.phase in ('unconfigured', 'inactive', 'finalized'):
            response.success = False
            response.message = f'not active ({self.phase}): activate the node first'
            return True
        return False

    def _on_start(self, _request: Trigger.Request, response: Trigger.Response
                  ) -> Trigger.Response:
        if self._refused_unless_active(response):
            return response
        response.success = True
        response.message = self._restart(activating=False)
        return response

    def _on_stop(self, _request: Trigger.Request, response: Trigger.Response
                 ) -> Trigger.Response:
        if self._refused_unless_active(response):
            return response
        self._queue().zero = True
        self.phase = 'stopped'
        response.success = True
        response.message = 'stopped: answering states with u = 0 until ~/start'
        self.get_logger().info(response.message)
        return response

    # ---------------------------------------------------------------- outputs
    def _publish_design(self, effective_from_ns: int, start_ns: int | None) -> None:
        """
        Return the record of the maneuver in force from a given state on.

        That is, from the state stamped `effective_from_ns`.
        """
        record = self._active.record.replace(
            maneuver_start_ns=-1 if start_ns is None else start_ns,
            effective_from_ns=effective_from_ns, zero_input=self._zero)
        self._design_pub.publish(String(data=record.to_json()))

    def diagnostic_status(self) -> DiagnosticStatus:
        """
        Return the node's DiagnosticStatus.

        Drops and non-finite inputs are since the last call.
        """
        c = self.counters
        since = {k: c[k] - self._reported[k] for k in COUNTERS}
        self._reported = dict(c)
        level = DiagnosticStatus.OK
        if self.phase == 'stale' or any(since[k] for k in ('dropped_length', 'dropped_nonfinite',
                                                           'dropped_stamp', 'dropped_joints')):
            level = DiagnosticStatus.WARN
        message = self.phase
        if since['slow_samples'] and level == DiagnosticStatus.OK:
            level = DiagnosticStatus.WARN
            message = (f'{self.phase}: {since["slow_samples"]} state intervals above the '
                       'certified sample time')
        if since['nonfinite_inputs']:
            level = DiagnosticStatus.ERROR
        values: list[tuple[str, Any]] = [('phase', self.phase)]
        if self._active is not None:
            d = self._active.design
            values += [('gamma0', d.gamma0), ('T', d.T), ('T_c', d.T_c),
                       ('gamma_c', d.gamma_c), ('delta_c', d.delta_c), ('T_f', d.T_f),
                       ('eta', self._active.eta), ('law', d.law), ('schedule', d.schedule),
                       ('design_pending', self._pending is not None)]
            cert = self._active.certificate
            if cert is not None:
                values += [('sample_time', cert.sample_time),
                           ('epsilon_certified', cert.epsilon_certified),
                           ('eta_max', cert.eta_max),
                           ('max_state_interval', self._max_interval_ns / NS_PER_S)]
        elif self.configure_error:
            level = DiagnosticStatus.ERROR
            message = f'{self.phase}: configure failed: {self.configure_error}'
            values.append(('configure_error', self.configure_error))
        values += list(c.items())
        return DiagnosticStatus(level=level, name=DIAGNOSTIC_NAME,
                                hardware_id=self.get_name(), message=message,
                                values=[KeyValue(key=k, value=str(v)) for k, v in values])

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


_CLI_TYPES = {'double': (float,), 'integer': (int,), 'string': (str,), 'double_array': (list,)}


def _check_command_line_types(args: Iterable[str] | None) -> None:
    """
    Refuse `-p name:=value` of the wrong type the way rclpy refuses it alone.

    rcl drops such an override of a parameter the file also sets without a word (the file's
    value stays).
    """
    import yaml
    argv = list(sys.argv if args is None else args)
    kinds = {name: kind for name, (kind, _, _) in DESIGN_PARAMETERS.items()}
    kinds.update(stale_timeout='double', maneuver_start='double')
    for flag, item in zip(argv, argv[1:]):
        if flag not in ('-p', '--param') or ':=' not in item:
            continue
        name, text = item.split(':=', 1)
        if name not in kinds:
            continue
        try:
            value = yaml.safe_load(text)
        except yaml.YAMLError:
            value = text
        expected = _CLI_TYPES[kinds[name]]
        if isinstance(value, bool) or not isinstance(value, expected):
            found = {bool: 'BOOL', int: 'INTEGER', float: 'DOUBLE', str: 'STRING',
                     list: 'ARRAY'}.get(type(value), type(value).__name__)
            raise CommandLineParameterError(
                f"Trying to set parameter '{name}' to '{text}' of type '{found}', expecting"
                f" type '{kinds[name].upper()}'")


def main(args: Iterable[str] | None = None) -> int:
    """Entry point of the `controller` executable; exit 2 (one stderr line) on a bad design."""
    spinning.init(args)
    node = None
    try:
        try:
            _check_command_line_types(args)
            node = ControllerNode()
        except DesignError as exc:
            print(f'controller: invalid design: {_one_line(exc)}', file=sys.stderr)
            return 2
        except (ParameterException, CommandLineParameterError) as exc:
            print(f'controller: invalid parameter: {_one_line(exc)}', file=sys.stderr)
            return 2
        if node.autostart:
            if not node.start_up():
                print(f'controller: {node.configure_error}', file=sys.stderr)
                node.destroy_node()
                node = None
                return 2
        else:
            node.get_logger().info('unconfigured (autostart false): waiting for configure')
        spinning.spin(node, lambda: node.finalized)
    finally:
        if node is not None:
            summary, logger_name = node.summary(), node.get_logger().name
            node.destroy_node()
            # After destroy_node: the summary goes to the console only, not to /rosout.
            rclpy.logging.get_logger(logger_name).info(summary)
        rclpy.try_shutdown()
    return 0


if __name__ == '__main__':
    sys.exit(main())
