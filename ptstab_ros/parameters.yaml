# SPDX-License-Identifier: Apache-2.0
#
# The parameters of the controller, plant and recorder nodes: the one source of their
# declarations and descriptors, of the checks at start-up and at run time, of the checks of
# `ptstab design/simulate --param`, and of the tables in docs/parameters.md. Read by
# ptstab_ros.param_schema (its docstring describes the format and the validators); the tables
# are written by `python -m ptstab_ros.param_docs --write`.
#
# generate_parameter_library's format, one section per node: each parameter has a type, a
# default_value (none: required), a description, read_only (default false) and validation.
# Values of type double and double_array must be finite.
#
# Shared blocks: a top-level key that is not a node names a block of entries that node
# sections merge with YAML's merge key (`<<: *block`), so that every node sharing a
# parameter reads the one entry.
#   plant_model  the plant and the controller: the model the plant integrates and the
#                controller designs for
#   design       the controller's design parameters (with plant_model, what
#                ptstab_ros.core.params reads into a DesignSpec, and what `ptstab design`
#                takes from a parameter file)

plant_model: &plant_model
  A:
    type: double_array
    description: "state matrix A of dx/dt = A x + B u, n*n values row-major"
    validation:
      not_empty<>: []
  B:
    type: double_array
    description: "input matrix B, n*m values row-major (m = len(B) / n)"
    validation:
      not_empty<>: []
  n:
    type: int
    default_value: 0
    read_only: true
    description: "state dimension; 0: from len(A) (n*n values)"
    validation:
      bounds<>: [0, 10000]
  u_max:
    type: double
    default_value: 1.0
    description: "input bound |u_i| <= u_max: the controller designs for it, the plant clips
      each input component to [-u_max, u_max]"
    validation:
      gt<>: [0.0]

design: &design
  omega:
    type: string
    default_value: ball
    description: "initial set Omega the design covers: a ball of radius D, the ellipsoid
      omega_Q or the convex hull of omega_points"
    validation:
      one_of<>: [[ball, ellipsoid, points]]
  D:
    type: double
    default_value: 1.0
    description: "radius of the initial ball (omega = ball)"
    validation:
      gt<>: [0.0]
  omega_Q:
    type: double_array
    default_value: []
    description: "ellipsoid {x^T Q x <= 1}: Q row-major n*n (omega = ellipsoid)"
  omega_points:
    type: double_array
    default_value: []
    description: "points whose convex hull is the initial set, row-major k*n (omega = points)"
  gamma0:
    type: double
    default_value: 0.0
    description: "gamma(0); 0: the largest admissible (Omega inside E(gamma0))"
    validation:
      gt_eq<>: [0.0]
  T:
    type: double
    default_value: 0.0
    description: "prescribed time in s; 0: the smallest integer above the certified bound"
    validation:
      gt_eq<>: [0.0]
  T_c:
    type: double
    default_value: 0.0
    description: "gain truncation time in s (Remark 2); 0: T - margin"
    validation:
      gt_eq<>: [0.0]
  margin:
    type: double
    default_value: 0.2
    description: "T - T_c in s when T_c = 0 (paper: 0.2 s)"
    validation:
      gt_eq<>: [0.0]
  eta:
    type: double
    default_value: 5.0
    description: "feedback factor: u = sat(-(1/2 + eta) B^T P x)"
    validation:
      gt_eq<>: [0.0]
  schedule:
    type: string
    default_value: refined
    description: "gain schedule: refined (Remark 1) or reciprocal (Theorem 2)"
    validation:
      one_of<>: [[refined, reciprocal]]
  law:
    type: string
    default_value: xie_zhou
    description: "control law: Xie & Zhou's, or the comparison laws zhou2020 and song2017"
    validation:
      one_of<>: [[xie_zhou, zhou2020, song2017]]
  sample_time:
    type: double
    default_value: 0.0
    description: "sample time dt in s the loop is certified for (zero-order hold; T_c chosen
      for it when T_c = 0); 0: continuous time"
    validation:
      gt_eq<>: [0.0]
  epsilon:
    type: double
    default_value: 0.0
    description: "target ||x(T)|| <= epsilon ||x(0)||, certified (T_c, and T when automatic,
      chosen for it); 0: none"
    validation:
      gt_eq<>: [0.0]
      lt<>: [1.0]

controller:
  <<: [*plant_model, *design]
  stale_timeout:
    type: double
    default_value: 0.5
    description: "s of wall time without a state after which a running controller publishes
      u = 0 (phase stale) until states resume"
    validation:
      gt<>: [0.0]
  maneuver_start:
    type: double
    default_value: -1.0
    description: "start of the maneuver on the node clock in s (t = stamp - maneuver_start);
      -1: the stamp of the first state after start-up or ~/start. Lets a restarted controller
      resume a maneuver."
    validation:
      ptstab_ros::sentinel_or_gt_eq: [-1.0, 0.0]
  autostart:
    type: bool
    default_value: true
    read_only: true
    description: "configure and activate at start-up (exit 2 if the design is invalid); false:
      wait unconfigured for the lifecycle transitions"
  state_joints:
    type: string_array
    default_value: []
    read_only: true
    description: "robot interface: the joint of each state component x1..xn in the
      'joint_states' topic (sensor_msgs/JointState, joints in any order, others ignored);
      unset: x = position of 'state'"
  state_fields:
    type: string_array
    default_value: []
    read_only: true
    description: "with state_joints: position, velocity or effort for each state component;
      unset: position"
  command_topic:
    type: string
    default_value: ""
    read_only: true
    description: "robot interface: also publish u as std_msgs/Float64MultiArray here (a
      ros2_control forward command controller, e.g. /effort_controller/commands); empty: none"
  allow_multiple_publishers:
    type: bool
    default_value: false
    description: "false: answer only the publisher of 'state' first heard (another one is
      refused, counted and reported in /diagnostics as an ERROR naming its node); true: answer
      every publisher"

plant:
  <<: *plant_model
  x0:
    type: double_array
    default_value: []
    description: "initial state, n values; unset: zero"
  dt:
    type: double
    default_value: 0.001
    read_only: true
    description: "step (lockstep) or timer period (realtime) in s; rounded to whole ns"
    validation:
      bounds<>: [1.0e-9, 3600.0]
  mode:
    type: string
    default_value: lockstep
    read_only: true
    description: "lockstep (simulated time, waits for the input of each sample, publishes
      /clock) or realtime (wall-clock timer, latest input held, late ticks integrate the
      periods they missed)"
    validation:
      one_of<>: [[lockstep, realtime]]
  min_subscribers:
    type: int
    default_value: 1
    read_only: true
    description: "lockstep: subscribers of 'state' to wait for before the first state (2: the
      controller and a recorder, so that a recorder matched late misses nothing)"
    validation:
      bounds<>: [1, 1000]
  start_settle:
    type: double
    default_value: 0.5
    read_only: true
    description: "lockstep: s for which the subscriptions of 'state' must stay matched and
      unchanged before the first state (plant_sim.start_gate)"
    validation:
      bounds<>: [0.0, 60.0]
  allow_multiple_publishers:
    type: bool
    default_value: false
    description: "false: take input only from the publisher of 'input' first heard (the
      controller; another one is refused, counted and reported in /diagnostics as an ERROR
      naming its node); true: from every publisher"
  stop_time:
    type: double
    default_value: 0.0
    description: "simulated (lockstep) or elapsed (realtime) time in s at which the plant
      publishes its last state and exits 0; <= 0 runs forever"
  input_timeout:
    type: double
    default_value: 0.05
    description: "realtime only: an input older than this (s) is replaced by zero"
    validation:
      gt<>: [0.0]

recorder:
  output:
    type: string
    default_value: run.mcap
    read_only: true
    description: "MCAP output file; the parent directory is created"
  topics:
    type: string_array
    default_value: [state, input, status, design, /clock, /diagnostics, /parameter_events]
    read_only: true
    description: "topics to record (relative names resolve in the node namespace); types of
      the run topics are fixed, others come from the graph"
  flush_period:
    type: double
    default_value: 0.5
    read_only: true
    description: "seconds between flushes to the OS; a SIGKILL loses about this much"
    validation:
      bounds<>: [0.01, 10.0]
  stop_on_plant_exit:
    type: bool
    default_value: true
    read_only: true
    description: "finish and exit 0 when 'state' had a publisher and has none for 1 s"
  allow_multiple_publishers:
    type: bool
    default_value: false
    read_only: true
    description: "false: record 'state' and 'input' from one publisher each (the first heard),
      as the nodes obey one; true: from every publisher"
