# SPDX-License-Identifier: Apache-2.0
"""
The numerical tuning constants of ptstab_ros.core, each with what it tunes and why its value.

The paper's own numbers (the level 4 of E(gamma), Appendix C's p and k) stay with the code
that states them; what is here sets only accuracy, cost and the guards of the algorithms. The
group comments say why the values are what they are; the test suite pins the results.
"""
from __future__ import annotations

__all__ = [
    'TABLE_DEGREE', 'GAMMA0_BRACKET_START', 'GAMMA0_BRACKET_STEP', 'GAMMA0_BRACKET_LIMIT',
    'GAMMA0_LEVEL_MARGIN', 'SUP_XTOL', 'GAIN_TOL', 'BOUND_SHARE', 'STATS_TOL',
    'STATS_PIECE_WIDTH', 'LOW_PIECE_WIDTH', 'LOW_GAMMA_FLOOR', 'LOW_GAMMA_SHARE',
    'FLOOR_RETREAT_SHARE', 'FLOOR_RETREAT_STEP', 'TABLE_MIN_WIDTH', 'TABLE_MAX_SEGMENTS',
    'TABLE_NOISE_FLOOR', 'NOISE_FLOOR_C', 'SUP_CANDIDATES', 'KINK_GRID', 'KINK_TOL', 'PSI_TOL',
    'PSI_MIN_WIDTH', 'ZHOU_TOP', 'ZHOU_GRID', 'RUN_PIECE_WIDTH', 'RUN_TABLE_DEGREE',
    'RUN_MIN_WIDTH', 'DT_START', 'DT_LIMIT', 'DT_BISECTIONS',
    'HOMOGENEOUS_TOL', 'CLUSTER_C', 'PERTURB', 'PERTURB_TRIALS', 'PERTURB_SEED', 'SPLIT_SHIFT',
    'AXIS_C', 'RANK_NOISE', 'RANK_TOL', 'ZERO_LIMIT_POINTS', 'SWITCH_DECADES',
    'SWITCH_BISECTIONS', 'FRAME_AGREEMENT', 'COND_LIMIT', 'FRAME_NOISE', 'FRAME_AGREEMENT_MAX',
    'REFINE_DIGITS', 'UNIT_REFINE_STEPS', 'NEWTON_STEPS', 'NEWTON_FLOOR', 'NEWTON_RESIDUAL',
    'VERIFY_DIGITS', 'MAX_SOLUTION_ERROR', 'ROUNDING_C', 'VERIFY_REFINE_STEPS', 'REFINED',
    'PI_PIECE_WIDTH', 'PI_TABLE_DEGREE', 'PI_TABLE_TOL', 'PI_TABLE_MAX_SEGMENTS',
    'PI_TABLE_NOISE_FLOOR', 'EXACT_STAIRCASE_MIN_GROWTH', 'EXACT_STAIRCASE_GUARD_DIGITS',
    'EXACT_STAIRCASE_DIGITS_STEP', 'EXTENDED_CONDITION', 'EXTENDED_COND_LIMIT',
    'EXTENDED_RETRY_CONDITION', 'EXTENDED_ROUNDING', 'EXTENDED_STEPS', 'EXTENDED_STEP_FLOOR',
    'EXTENDED_STALL', 'INVERSE_START',
    'MAX_SEQUENCE_BYTES', 'GAMMA_C_MAX', 'ETA_SEARCH_MAX', 'MAX_VERTICES', 'ETA_RTOL',
    'PROFILE_STEPS', 'PROFILE_SAFETY',
    'PIECES_TO_TC', 'PIECES_AFTER_TC', 'NORM_ATOL', 'INPUT_NOISE_C', 'SAMPLE_BLOCK',
    'CLUSTER_FLOOR', 'CLUSTER_SLACK', 'UNCONTROLLABLE_DISTANCE',
    'QUANTILE_CLIP', 'PLOT_ATOL', 'RATIO_FLOOR',
]

# --- the design's tables and searches (law_designs.py, design.py) ---------------------------
# Degree of every piece of the adaptive Chebyshev tables: the tabulated functions are analytic
# on each piece, where degree 16 reaches 1e-14 on pieces of a useful width (a higher degree
# buys fewer pieces, not accuracy).
TABLE_DEGREE = 16
# gamma0 is searched in v = ln(gamma): a bracket [-START, START] widened by STEP until it holds
# the boundary; beyond |v| = LIMIT (gamma outside 1e-26 .. 1e26, far outside any plant whose
# entries a double holds with precision) there is no admissible gamma0.
# Half-width of the first bracket of ln(gamma0): gamma in e^-2 .. e^2 holds most plants' gamma0.
GAMMA0_BRACKET_START = 2.0
# Widening of that bracket per step, in ln(gamma): a few steps span the whole range.
GAMMA0_BRACKET_STEP = 4.0
# Largest |ln(gamma0)| searched: gamma outside 1e-26 .. 1e26 has no meaning in double precision.
GAMMA0_BRACKET_LIMIT = 60.0
# gamma0 is the largest gamma whose E(gamma) holds Omega at this relative margin inside the
# level (the certificate's verified level carries an allowance of about 1e-11).
GAMMA0_LEVEL_MARGIN = 1e-9
# The same for a pair whose nested PLEs are solved in double-double (NestedPLE.extended):
# P(gamma0) in system coordinates is rounded from a frame of condition up to 1e19 (measured:
# the double level 1.7e-9 below the verified one on an 18-state single-input plant).
GAMMA0_LEVEL_MARGIN_EXTENDED = 1e-7
# When the certificate's verified level exceeds the limit by at most this (relative): P(gamma0)
# in system coordinates carries more rounding than that margin (single-input plants of 18-20
# states, whose nested PLEs are solved in double-double), and gamma0 is lowered by four times
# the excess, at most GAMMA0_RETRIES times (an automatic gamma0 only).
GAMMA0_RETRY_MAX_EXCESS = 1e-6
GAMMA0_RETRIES = 2
# Local refinement of a supremum in v = ln(gamma): the maximum is flat, so 1e-10 in v leaves
# an error of order 1e-20 in the value.
SUP_XTOL = 1e-10
# Accuracy of the run table's entries, each relative to its own size (BOUND_SHARE below).
GAIN_TOL = 1e-12
# Rounding of an entry of P in system coordinates is about eps * its bound; the run table
# asks for GAIN_TOL * max(own size, BOUND_SHARE * bound), i.e. to about 1e-14 of the bound.
BOUND_SHARE = 1e-2
# Relative accuracy of the delta/trace tables (coefficient tail of each piece).
STATS_TOL = 1e-12
# Initial pieces of the trace tables, whose widths degree 16 resolves to STATS_TOL for most
# plants (the adaptive fit halves the others; starting from one piece would spend a fit on
# each coarser level first): in s = ln(u + 1/rho_ref) above gamma0 (StatsTable), in ln gamma
# below.
# Initial piece width of the trace table above gamma0, in s = ln(u + 1/rho_ref).
STATS_PIECE_WIDTH = 1.0
# Initial piece width of the table below gamma0 (the delta_c search), in ln gamma.
LOW_PIECE_WIDTH = 2.5
# Below LOW_GAMMA_FLOOR * rho_ref (and at most LOW_GAMMA_SHARE * gamma0) the supremum search
# for delta_c uses the limit gamma -> 0 (extrapolated from that range when A has stable or
# oscillatory modes, whose frame loses about eps/gamma there).
# Lower end of the delta_c search relative to the plant's rate rho_ref.
LOW_GAMMA_FLOOR = 1e-4
# ... and at most this share of gamma0.
LOW_GAMMA_SHARE = 0.1
# Where the small-gamma frame cannot be solved, the floor of the delta_c search moves up by this
# share of the remaining range plus one e-fold per attempt (a few attempts reach gamma0).
# Share of the remaining ln-gamma range the floor moves up per failed attempt.
FLOOR_RETREAT_SHARE = 0.25
# ... plus this many e-folds per attempt.
FLOOR_RETREAT_STEP = 1.0
# Guards of the adaptive tables: a piece narrower than this fraction of the interval, or
# more pieces than this, is accepted as it is (the tail then reports the accuracy reached).
# Narrowest piece of an adaptive table, as a fraction of its interval.
TABLE_MIN_WIDTH = 1e-6
# Most pieces of an adaptive table.
TABLE_MAX_SEGMENTS = 256
# The tables' noise floor: a coefficient tail below it that does not fall when a piece is
# halved is the rounding of the values, not a feature, and the piece is accepted (the tail
# reports the accuracy reached). TABLE_NOISE_FLOOR (PiecewiseChebyshev's default), or
# NOISE_FLOOR_C eps cond(P~) where the frames' unit problems are ill conditioned
# (NestedPLE.unit_condition): a 20-state 2-input plant has cond(P~) = 4e8, its traces jitter
# by 1e-8 from one gamma to the next, and without this the tables halved their pieces down
# to the minimum width (a design of over 900 s). The tables of Pi (framed.py) use the same
# NOISE_FLOOR_C.
# Noise floor of the trace and run tables for well-conditioned frames.
TABLE_NOISE_FLOOR = 1e-9
# Multiple of eps cond(P~) that is the noise floor of ill-conditioned frames' tables.
NOISE_FLOOR_C = 10.0
# Peaks (local maxima of delta over the trace tables' nodes) around which the supremum of
# delta is refined, the highest first.
SUP_CANDIDATES = 3
# Kinks of f = min(delta_c, delta-bar_c): located on KINK_GRID points per stats-table piece
# (delta-bar_c is smooth there, so a sign change between neighbours brackets each crossing);
# a gap below KINK_TOL * delta_c is rounding of a homogeneous pair, not a crossing.
# Points per stats-table piece on which the kinks of f are bracketed.
KINK_GRID = 40
# Relative gap delta-bar_c - delta_c below which there is no crossing.
KINK_TOL = 1e-9
# psi_f is tabulated to PSI_TOL: psi_integral and T_f are its integral, which the schedule
# inverts to about 1e-14; pieces may shrink to PSI_MIN_WIDTH of [0, 1/gamma0] around a kink.
# Accuracy of the table of psi_f (Remark 1).
PSI_TOL = 1e-14
# Narrowest piece of that table, as a fraction of [0, 1/gamma0].
PSI_MIN_WIDTH = 1e-12
# Zhou 2020's delta_0 = sup over [gamma0, ZHOU_TOP * max(rho_ref, gamma0)] of the single PLE's
# delta, on ZHOU_GRID log-spaced points then refined: its delta settles within a few decades
# above the plant's own rate rho_ref.
# Upper end of the delta_0 search, relative to max(rho_ref, gamma0).
ZHOU_TOP = 1e4
# Log-spaced points of that search before the refinement.
ZHOU_GRID = 61
# Initial pieces of the run table: width RUN_PIECE_WIDTH in s = ln(T - t) (the entries change
# by a bounded factor per piece, see Design._build_run_table), laid from s = ln T down, so
# designs that differ only in T_c share all but their last pieces (Design.retimed reuses them);
# a piece is never refined below RUN_MIN_WIDTH in s. Its pieces have degree RUN_TABLE_DEGREE:
# on pieces of width 1 degree 24 reaches the accuracy of degree 16 on width 0.5 (the entries
# are exponentials of bounded rate in s) with 23 rows per unit of s instead of 34; wider pieces
# would span more decades of each graded entry than the rounding of its largest values leaves
# accurate at its smallest.
# Initial piece width of the run table in s = ln(T - t).
RUN_PIECE_WIDTH = 1.0
# Degree of the run table's pieces.
RUN_TABLE_DEGREE = 24
# Narrowest piece of the run table in s.
RUN_MIN_WIDTH = 1e-9
# max_sample_time: doubling from DT_START up to DT_LIMIT, then DT_BISECTIONS halvings, which
# take the bracket below the rounding of a double.
# First sample time tried (s): below any sample time a controller runs at.
DT_START = 1e-6
# Largest sample time tried (s): far above any plant's time scale the package handles.
DT_LIMIT = 1e3
# Bisections of the bracket: 60 halvings reach the rounding of a double.
DT_BISECTIONS = 60

# --- the nested PLEs' frames (ple.py) -------------------------------------------------------
# Entries of the staircase form outside the block subdiagonal below this (relative to
# max(||A||, ||B||)) are rounding noise of a homogeneous pair (integrator chains in any
# orthonormal basis): they are set to zero, since the scaled frame multiplies them by
# gamma^-(k+1) at small gamma.
HOMOGENEOUS_TOL = 1e-11
# Eigenvalue clusters. Rounding splits a Jordan block of size k by at most about
# eps^(1/k) ||A||, so only groups closer than CLUSTER_C eps^(1/n) ||A|| are candidates (k = n,
# the largest block A can have: a radius that sits near the actual split lets rounding decide);
# whether
# they are one multiple eigenvalue is decided by what PERTURB_TRIALS random perturbations of
# norm PERTURB eps ||A|| do to them (fixed seed: a design is reproducible). Parts of one split
# eigenvalue regroup (the difference of their means moves by SPLIT_SHIFT of itself or more);
# a cluster is critical when the real part of its mean is within AXIS_C times what the
# perturbations move the mean (a simple imaginary eigenvalue moves by eps ||A|| times its
# condition number, large in a badly scaled basis). A rank test on (A^2 + w^2 I)^j then
# decides the Jordan structure.
# Radius of a candidate cluster, in eps^(1/n) ||A||.
CLUSTER_C = 10.0
# Norm of the test perturbations, in eps ||A||.
PERTURB = 100.0
# Number of test perturbations.
PERTURB_TRIALS = 3
# Seed of the test perturbations (fixed: a design is reproducible).
PERTURB_SEED = 20260101
# Relative move of the means' difference at which parts of a split eigenvalue regroup.
SPLIT_SHIFT = 0.1
# A cluster is critical within this multiple of its mean's move under perturbation.
AXIS_C = 10.0
# Rank decisions that build the critical frame: a singular value of (A^2 + w^2 I)^j counts as
# zero below RANK_NOISE times the rounding it carries (see CriticalFrame.build); after an
# orthogonal projection, below RANK_TOL.
# Multiple of its rounding below which a singular value of (A^2 + w^2 I)^j is zero.
RANK_NOISE = 1e3
# Relative singular value below which a projected direction is zero.
RANK_TOL = 1e-9
# The small-gamma limit of delta(gamma) is extrapolated from these multiples of the
# frequency scale (quadratic in gamma: H is rational in gamma, analytic at 0).
ZERO_LIMIT_POINTS = (4e-4, 2e-4, 1e-4)
# The frame switch is searched this many decades either side of the frequency scale, to
# about 7e-3 in ln gamma (near the switch both frames are accurate; it need not be exact).
# Decades either side of the frequency scale where the frame switch is searched.
SWITCH_DECADES = 6.0
# Bisections of that search.
SWITCH_BISECTIONS = 12
# delta from the two frames at the switch point must agree to this (relative), or to
# FRAME_NOISE eps cond(P~) where the unit problems at the switch are ill conditioned, but never
# more loosely than FRAME_AGREEMENT_MAX. Right frames agree to their rounding there (1e-12 for
# well scaled plants; 1.6e-2 = 4 eps cond(P~) for the 20-state 3-input plant after cond(S) =
# 1e4, where cond(P~) = 1.9e13 at the switch in both frames, and 6e-4 or 1.6e-2 with the BLAS
# kernel, 0.14 with Nehalem's at cond(P~) = 2e13); a frame built on the wrong Jordan
# structure is off by a factor (22.8 vs 64.9).
# Relative agreement of delta from the two frames at the switch.
FRAME_AGREEMENT = 1e-3
# Beyond this cond(P~) at the switch in both frames a double solve keeps no digit of the
# smallest eigenvalues of P~ (single-input 20-state plants: 1e17 .. 1e19): the frames then
# disagree by rounding. Such pairs are solved in double-double (EXTENDED_CONDITION below), so
# the design's refusal by this limit is the double path's last guard only.
COND_LIMIT = 1e15
# Multiple of eps cond(P~) the frames may disagree by where the unit problems are ill conditioned.
FRAME_NOISE = 100.0
# Loosest agreement of the two frames accepted.
FRAME_AGREEMENT_MAX = 0.5
# Unit problems in double-double (ple._solve_unit_dd, about 32 digits, NestedPLE.extended): a
# pair whose unit solution has cond(P~) above EXTENDED_CONDITION at the frame switch or in the
# limit gamma -> infinity (the block shift: 6.2e16 for the single-input chain of 20 states), or
# whose frames disagree in double where cond(P~) exceeds EXTENDED_RETRY_CONDITION, is solved
# there at every gamma: a double solve keeps only eps cond(P~) of P~'s smallest eigenvalues.
# Multi-input plants stay below (a 20-state 3-input plant after cond(S) = 1e4: 1.9e13 at the
# switch) and keep the double solves; single-input ones of about 19 states and more exceed
# it. In double-double the frames' accuracy is set by cond(P~) after diagonal equilibration
# (S^-1 P~ S^-1, S^2 = diag P~: the corrections are scaled so); above
# EXTENDED_COND_LIMIT in the better frame at the switch double-double keeps fewer than 8
# digits (2^-106 cond) and the design is refused.
# cond(P~) above which the unit problems are solved in double-double.
EXTENDED_CONDITION = 1e15
# cond(P~) above which even double-double does not resolve P~ (the design is refused).
EXTENDED_COND_LIMIT = 1e24
# Frames that disagree in double where cond(P~) at the switch exceeds this are tried again in
# double-double before the design is refused (a 16-state single-input plant in random
# coordinates: cond 4e13, delta 3400 vs 716 in double, agreeing to 1e-12 in double-double).
EXTENDED_RETRY_CONDITION = 1e10
# The rounding of a double-double solution relative to a double one (2^-53): the noise floor
# of the tables is NOISE_FLOOR_C eps times max(cond of the critical frame, this times cond of
# the staircase frame) at the switch (NestedPLE.rounding_condition).
EXTENDED_ROUNDING = 2.0 ** -53
# Most Newton (refinement) steps per equation in double-double: from the double start each
# step gains about 10 digits or doubles them, 2 to 3 steps reach 1e-31.
EXTENDED_STEPS = 4
# A step below this (relative to the solution, Frobenius), or one whose successor predicted
# from the last two is, ends the refinement.
EXTENDED_STEP_FLOOR = 1e-31
# ... and so does a step larger than this share of the previous one (rounding reached).
EXTENDED_STALL = 0.5
# Newton-Schulz steps invert the whitened W = X~^-1 in double-double while ||I - G Z||
# (Frobenius) is below this (each step squares it; from a double inverse of G near I two steps
# reach 1e-31); else the double-double Cholesky factor does.
INVERSE_START = 1e-3
# Newton refinement of a homogeneous pair's unit solution: residual precision and steps
# (quadratic convergence from a double solve: 3 steps reach the rounding of the exact one).
# Digits of the residuals of that refinement.
REFINE_DIGITS = 40
# Steps of that refinement.
UNIT_REFINE_STEPS = 3
# Newton steps that turn Y - X into the Riccati solution, and the relative residual they must
# reach, else the Riccati solver is used. Quadratic convergence: over the designs of the paper's
# example and a 16-state relative (924 solves each) one step took the relative residual from
# 1e-14 (median; worst 2.5e-10) to 1e-16 (worst 8e-14), and a second step changed the median
# by 0.1 decade; so a second step is taken only above NEWTON_FLOOR.
# Most Newton steps on Y - X.
NEWTON_STEPS = 2
# Relative residual below which no second step is taken.
NEWTON_FLOOR = 1e-14
# Relative residual the steps must reach, else the Riccati solver is used.
NEWTON_RESIDUAL = 1e-12

# --- the verified extremes of P (framed.py) -------------------------------------------------
# Digits of the residuals and products that bound the rounding (a double has 16).
VERIFY_DIGITS = 40
# Largest relative error (in the metric of Pi) of the frame's solution that is accepted; above
# it the first-order estimate is not trusted and the certificate is refused.
MAX_SOLUTION_ERROR = 1e-6
# Multiplier of the first-order rounding bounds (n + 2) eps ||.|| of the double-precision
# products and factorizations (gamma_k = k eps/(1 - k eps) for a chain of k operations; the
# products here are chains of at most 6 such terms).
ROUNDING_C = 8.0
# Newton steps of the verification, and the step size (metric of Pi) where it stops.
# Most Newton steps of the verification.
VERIFY_REFINE_STEPS = 5
# Step size (metric of Pi) at which the verification's Newton steps stop.
REFINED = 1e-22
# The tables of Pi in u = ln gamma: pieces of this width, this degree, this tail tolerance
# relative to the largest entry of Pi.
# Initial piece width of the tables of Pi, in ln gamma.
PI_PIECE_WIDTH = 1.0
# Degree of their pieces.
PI_TABLE_DEGREE = 24
# Their tail tolerance relative to the largest entry of Pi.
PI_TABLE_TOL = 1e-13
# At most this many pieces per frame, and a tail that stops falling below the noise floor
# NOISE_FLOOR_C eps cond(P~) (NestedPLE.unit_condition) is the rounding of the frame's
# solves, not a feature (without these a 19-state 2-input plant spent minutes halving pieces
# down to the minimum width). Any positive definite Pi defines the sampled Lyapunov
# functions; the table's accuracy only decides how tight they are.
# Most pieces of a table of Pi per frame.
PI_TABLE_MAX_SEGMENTS = 256
# Noise floor of the tables of Pi for well-conditioned frames.
PI_TABLE_NOISE_FLOOR = 1e-9
# The staircase (or homogeneous) frame is redone at higher precision (framed._exact_staircase)
# where gamma multiplies the rounding in its zero blocks by more than this many decimal digits,
# (blocks - 1) log10(gamma); below it the double frame's unit problem is exact enough.
EXACT_STAIRCASE_MIN_GROWTH = 1.0
# Guard digits of that reduction on top of VERIFY_DIGITS, the growth and log10 cond(M).
EXACT_STAIRCASE_GUARD_DIGITS = 10
# Its working digits are rounded up to a multiple of this, so that the gammas of one
# certificate share a cached reduction instead of one per gamma.
EXACT_STAIRCASE_DIGITS_STEP = 20

# --- the certificate (certificate.py) -------------------------------------------------------
# Memory the per-sample matrices of a sampled certificate may take (at most half of RAM).
MAX_SEQUENCE_BYTES = 8e9
# Largest gamma_c a continuous-time certificate may ask for: P(gamma) is tested to 1e6
# (docs/classes.md).
GAMMA_C_MAX = 1e6
# Upper end of the eta search when eta is chosen by the design (the paper's illustrative value
# is 5; a larger eta only adds actuator demand, Section 4).
ETA_SEARCH_MAX = 5.0
# 2^m sector vertices per sample: beyond this many inputs the vertex enumeration is refused.
MAX_VERTICES = 256
# The eta search resolves eta_max to this relative width (then rounds down to 3 digits).
ETA_RTOL = 1e-2
# Steps evaluated per schedule when T_c and T are searched (the result is certified exactly).
PROFILE_STEPS = 4000
# ... and the epsilon it aims at, a little below the target so that the exact one meets it.
PROFILE_SAFETY = 0.98

# --- the offline simulation (simulate.py) ---------------------------------------------------
# Continuous-time integration pieces (see simulate) and the absolute tolerance of each, as a
# fraction of rtol * ||x|| at the start of the piece.
# Integration pieces from 0 to T_c (the schedule's gain changes along them).
PIECES_TO_TC = 200
# Integration pieces after T_c (the gain is frozen).
PIECES_AFTER_TC = 20
# Absolute tolerance of a piece, as a fraction of rtol * ||x|| at its start.
NORM_ATOL = 1e-3
# The absolute tolerance is at least this multiple of what the rounding of the input adds to
# dx/dt over a piece.
INPUT_NOISE_C = 10.0
# The inputs at the output samples are evaluated this many samples at a time.
SAMPLE_BLOCK = 2048

# --- the plant (system.py) ------------------------------------------------------------------
# Eigenvalue clusters (LinearSystem._cluster_radius).
# Smallest cluster radius, in ||A||: the split of a defective eigenvalue of any size.
CLUSTER_FLOOR = 1e-6
# Multiple of the split eps^(1/n) ||A|| that is the cluster radius (and of the axis tolerance).
CLUSTER_SLACK = 10.0
# A pair is refused as numerically uncontrollable when its distance to uncontrollability,
# min over z of sigma_min([A - z I, B]) / (||A|| + ||B||) evaluated at the eigenvalues of A
# (LinearSystem.uncontrollability_distance), is below this: a perturbation of that relative
# size, some hundred times the rounding of the staircase (ctrb_tol = 1e-9), makes the pair
# uncontrollable. The 20-state plants of the bench are 0.03 .. 0.1 from uncontrollable.
UNCONTROLLABLE_DISTANCE = 1e-7

# --- the conservatism report (conservatism.py) ----------------------------------------------
# Halton points are kept this far from 0 and 1, where the normal quantile is infinite.
QUANTILE_CLIP = 1e-12
# stretched_run's absolute tolerance relative to ||x(0)||: far below the decades the state
# falls by T', so rtol alone sets the accuracy of the plotted run.
PLOT_ATOL = 1e-30
# Ratios are searched in log; an exact 0 (underflow) counts as this, near the smallest double.
RATIO_FLOOR = 1e-300
