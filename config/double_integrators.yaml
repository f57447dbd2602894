# Two decoupled double integrators, two inputs, |u_i| <= 1: a 14-s scenario for trying the
# nodes and tools (the paper example takes 65 s). Omega = ball of radius D = 1, eta = 5,
# automatic T (13 s), T_c = 12.8 s; dt = 2 ms is fine enough for the sampled loop to converge
# at T (Design.max_sample_time).
/**:
  ros__parameters:
    A: [0.0, 1.0, 0.0, 0.0,
        0.0, 0.0, 0.0, 0.0,
        0.0, 0.0, 0.0, 1.0,
        0.0, 0.0, 0.0, 0.0]
    B: [0.0, 0.0,
        1.0, 0.0,
        0.0, 0.0,
        0.0, 1.0]
    u_max: 1.0
    omega: ball
    D: 1.0
    eta: 5.0
    schedule: refined
    law: xie_zhou
    x0: [0.5, 0.3, -0.4, 0.2]
    dt: 0.002
    mode: lockstep
    stop_time: 14.0
