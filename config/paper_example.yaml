# The paper's example (Xie & Zhou, Section 4): 4th-order single-input plant, |u| <= 1,
# Omega = ball of radius D = 1, eta = 5, refined schedule (Remark 1), automatic T
# (smallest integer > T_f(gamma0)), T_c = T - 0.2 s, x0 = (D/2)(1, -1, 1, -1).
# One file for every node: the /** wildcard gives the same parameters to plant,
# controller and recorder (each declares only the ones it uses).
/**:
  ros__parameters:
    A: [0.0, 1.0, 0.0, 0.0,
        0.0, 0.0, 1.0, 0.0,
        0.0, 0.0, 0.0, 1.0,
        0.0, 0.0, -2.0, -2.0]
    B: [0.0, 0.0, 0.0, 1.0]
    n: 4
    u_max: 1.0
    omega: ball
    D: 1.0
    gamma0: 0.0
    T: 0.0
    T_c: 0.0
    margin: 0.2
    eta: 5.0
    schedule: refined
    law: xie_zhou
    x0: [0.5, -0.5, 0.5, -0.5]
    dt: 0.001
    mode: lockstep
    stop_time: 65.0
