"""Every tolerance the tests use, in one place, each with the reason for its size.

Import from here; never write a tolerance inline in a test.
"""

# Central finite differences with step FD_STEP have truncation error O(h^2 * |x'''|) and
# rounding error O(eps / h); for unit-scale figures both are below 1e-8.
FD_STEP = 1e-6
FD_ATOL = 1e-8
FD_RTOL = 1e-7

# Two closed forms of the same quantity (e.g. eq. 7 built from augmented bodies and the
# subtree-sum form) agree to a few ulps of the coordinates.
EXACT_ATOL = 1e-12

# Converged solves: the stationarity target of the issues (length^2 / rad).
STATIONARITY = 1e-9
# Border points, analytic answers: positions after a converged solve.
POSITION_ATOL = 1e-8
# Joint limits must hold exactly after every step (the driver clips and snaps).
LIMIT_SLACK = 0.0
# A first-order quantity (CoM motion of a null-space step) scales as |dq|^2.
FIRST_ORDER_FACTOR = 10.0

# Interactive session (issue 5). A drag far outside ends on the border: the issue's
# stationarity target for that check (length^2 / rad).
INTERACTIVE_STATIONARITY = 1e-8
# A synthetic mouse event at the display pixel of a data point maps back to that point up
# to the round-off of the axes' affine transform and its inverse (~1e-15 of the span).
PIXEL_ATOL = 1e-9
# The trail CSV is written with 12 significant digits (%.12g): relative error <= 5e-13.
CSV_RTOL = 1e-11

# QP formulation (issue 3). ProxSuite's answer, polished on its active set, equals the
# closed-form cascade to round-off amplified by cond(JᵀJ + λ²I) ~ 1e6: 1e-9 is the bound.
QP_PROXSUITE_ATOL = 1e-9
# OSQP at the "high" preset (eps 1e-10), polished: the same bound as ProxSuite; unpolished
# ("raw" preset) the error is eps / λ² along nearly singular directions: 1e-10 / 1e-6.
QP_OSQP_ATOL = 1e-9
QP_OSQP_RAW_ATOL = 1e-4
# A frozen QP step recomputed on another machine (tests/test_qp_warm.py): its forward error
# is rounding times its level's condition (~1e6 at damping 1e-3), so the machine's
# arithmetic (BLAS, numpy) moves it, by up to 3.8e-11 measured; the polished-answer bound.
FROZEN_STEP_ATOL = 1e-9
# Two backward-stable solves of one equality-constrained level (range space, KKT system):
# rounding times the condition (~1e4 for the damped levels of the test), relative.
KKT_SOLVE_RTOL = 1e-9
# Projected steps are inside the box to the bound.
QP_BOX_ATOL = 1e-12
# First-level residual of the QP never worse than cic-active's beyond this (both exact).
QP_RESIDUAL_SLACK = 1e-12
# qp and cic-active settle at the same border point (issue 3).
QP_BORDER_ATOL = 1e-6

# Speed paths (issue 6). The batched mode runs the goal-by-goal algorithm; its points differ
# only by the rounding of vectorised sums: the bound.
BATCH_ATOL = 1e-9
# A few raw (unfinished) steps, batched vs goal by goal, before the wandering raw path
# amplifies rounding (it roughly doubles a difference per step there).
RAW_STEPS_ATOL = 1e-11
# Closed-form 2x2 damped pseudo-inverse vs the SVD: both backward stable, so they differ by
# at most this many machine epsilons times the condition number sigma_1 / sigma_2.
CLOSED_FORM_EPS_FACTOR = 1e3
# One CIC step on random unit-scale trees, closed form vs SVD (same clamped sets): the steps
# agree to ~1e-13 rad measured; 1e-11 leaves room for conditioning up to ~1e5.
CIC_KERNEL_ATOL = 1e-11

# Comparison harness (issue 4, compare). Fig. 5: naive's raw end point is visibly worse than
# the best reachable one (measured 0.031 with the default driver): 1e-2 is "visibly".
FIG5_NAIVE_GAP = 1e-2
# A tiny reference region for end-to-end runs: coarse raster, small posture cloud, no
# self-check (its accuracy is tested in the reference's own tests, not here).
REFERENCE_TEST_RESOLUTION = 24
REFERENCE_TEST_OPTIONS = {"samples": 500, "check_goals": 0}

# Reference region (issue 4, reference/border/metrics). Two optimum distances found by
# different starts or optimisers agree to rounding of |G - g| (d* is second order in θ).
DISTANCE_ATOL = 1e-10
# A reference region rebuilt on another machine (tests/test_shipped_references.py): its
# postures sit on the border to the optimiser's stationarity (~1e-9), but arm3 has one
# self-motion there, along which a posture moves without moving the CoM (2.8e-8 measured);
# its accuracy record (a stationarity, an agreement) to five digits (2.4e-7 measured).
REFERENCE_POSTURE_ATOL = 1e-6
REFERENCE_ACCURACY_RTOL = 1e-5
# A reference built from a coarse raster: grid/outline agreement is judged in pixels; a
# boundary crossing placed on the tangent line lies within this many pixels of the border.
OUTLINE_PIXELS = 1.0
# Polished or solved points vs an analytic optimum (two-link): measured within 1e-11; the
# polish stops at scaled stationarity 1e-11, which allows ~1e-9 on a flatter optimum.
POLISH_ATOL = 1e-9
# A reachable point on a singular border is found again by the reference's zero-residual
# polish only to ~1e-10 (Gauss-Newton converges linearly at a rank-deficient solution).
SINGULAR_BORDER_ATOL = 1e-9
# DAQP's native hierarchy (one call) vs the prioritized route, each level polished on the
# active set DAQP found: measured <= 1.6e-12 over 145 certified random trees (limits
# active or not), <= 1e-16 undamped without limits; 1e-9 is the ProxSuite bound.
QP_DAQP_HIERARCHY_ATOL = 1e-9
# The same, DAQP's own numbers ("raw" preset, no polish): measured <= 1.2e-12 on the test
# problems, worst 5.6e-7 over those 145 random trees (the raw preset accepts 1e-6 dual).
QP_DAQP_HIERARCHY_RAW_ATOL = 1e-6
# The driver's fast path (one CoM task, a CIC method) runs the general loop's operations on
# the same numbers (bitwise equal, measured); the bound for "the same iterates".
FAST_PATH_ATOL = 1e-12
# SQP finish for stacks (issue 10). A held level ends at most this fraction of the reach
# above its start (the 1e-12 x reach; each step keeps it below 1e-13 x reach).
HELD_RTOL = 1e-12
# One SQP step from a perturbed solution: |q1 - q*| <= C |q0 - q*|² (rad⁻¹); C is about
# the reduced Hessian's conditioning: measured <= 8.2 (48 perturbations of 16 border
# points of arm20-fixed-end, both starts, sizes 1e-4..1e-3 rad).
SQP_QUADRATIC_RATIO = 100.0
# Steps of a finished solve on a far goal of a standing figure whose SQP converges
# quadratically (iCub, both soles held, 1 m out: measured 24; 242 when the search's slope
# was taken after the restoration, tests/test_sqp.py).
SQP_FAR_GOAL_STEPS = 60
# A goal kilometres away converges at its stationarity's rounding floor in as many steps
# as a goal 10 m away in the same direction (measured: arm20 at 1e10 m 5 steps; its end
# held at 1e7 m 18); the budget only says it does not run on.
FAR_GOAL_STEPS = 100
# The finished and the raw solve of one goal settle on one posture: the raw one stops at
# stationarity 1e-10, a posture that far from the solution (measured 5.2e-11 rad, two-link).
FINISH_RAW_ANGLE_ATOL = 1e-7

# The interactive page in headless Chromium (issue 12 item 9), screenshot vs the PNG the
# session saves from Agg. At device scale 1 the browser copies the canvas's pixels: 0 of
# 520,000 differ (measured with Chromium 156, after the fix); 2 levels of 255 leave room
# for a colour conversion's rounding, while a stale pixel of a dropped frame or an offset
# background differs by 100 levels or more. The bottom-right corner is left out: the
# browser draws the resize handle of mpl.js's canvas box there (10 pixels, 12 x 12 box).
BROWSER_CHANNEL_ATOL = 2
BROWSER_CORNER_PX = 12
# Spatial models (issue 13). Second derivatives from values alone (four-point central
# differences, step 1e-4): rounding eps|f|/h² ~ 2e-8 and truncation h²|f''''| ~ 1e-8 for
# metre-scale figures; the same step for central differences of a Jacobian (rounding
# eps|J|/h ~ 2e-12, truncation h²|J'''| ~ 1e-8).
HESSIAN_FD_STEP = 1e-4
HESSIAN_FD_ATOL = 1e-6
# The analytic curvatures of the spatial tasks (tests/test_robot_hessians.py) against a
# sixth-order Richardson extrapolation of central differences of the exact Jacobians
# (steps 1e-2, 2e-2, 4e-2: truncation ~h⁶|J⁽⁷⁾|, rounding ~δ/h with δ the Jacobians' own
# rounding; wide enough to step over the rotation angles, 1e-4 to 3e-3 rad, where
# Pinocchio's Jexp6 and Jlog6 lose up to 2e-8 and 1e-5), relative to max(1, |H|): measured <= 2e-13 on Talos and the
# human (start, turned bases, far targets).
HESSIAN_RICHARDSON_STEP = 1e-2
HESSIAN_RICHARDSON_ATOL = 2e-12
# The same with the free-flyer base turned 2e-4 to 3e-3 rad from the anchor and moved 0.4 m
# (tests/test_robot_hessians.py, Pinocchio's rough angles): the chart's differences read
# Pinocchio's Jexp6 a step away, where it is still ~1e-11 off with that translation;
# measured <= 1.7e-11 relative.
HESSIAN_ROUGH_ATOL = 1e-10
# ... and against the library's former curvature, central differences with steps
# 1e-4 max(1, |x_i|): measured <= 1.7e-9 relative, that stencil's own error (the
# Jacobians' rounding over h, and the start's base rotations stepping into Pinocchio's
# inaccurate angles); the issue asked for the same results to ~1e-9.
HESSIAN_STENCIL_STEP = 1e-4
HESSIAN_STENCIL_ATOL = 5e-9
# Pink beside qpcom (comparisons/peers_spatial.py, issue 13 item 8). On an inside goal of
# talos-standing Pink + DAQP stops (|v dt| <= 1e-8) with its CoM within 7.1e-7 m of the
# goal (soft soles; 7e-17 hard): DAQP's own tolerances end the run, not the geometry.
PEERS_INSIDE_ATOL = 1e-5
# The soles' drift at that point (cost 1e4 soft: 3e-15 measured; hard: 1e-16).
PEERS_SOFT_DRIFT_ATOL = 1e-9
# Pink's configuration limit keeps the box only to the QP back end's primal tolerance:
# 9e-7 rad measured with DAQP holding the soles as constraints, 1e-5 with ProxQP.
PEERS_BOX_ATOL = 1e-5
# BORDER-3D (issue 13): SPEC 8's LP stationarity at a converged standing ground point
# (measured <= 2.8e-10 m^2/rad on 16 goals 1 m out, <= 4.2e-14 on goals 5 cm from the start
# CoM, Talos and human: comparisons/bench_spatial.py); the target is 1e-7.
SPATIAL_LP_CONVERGED_ATOL = 1e-9
# The independent reference (Pinocchio + SLSQP) and qpcom agree on a border point to this
# [m] (the brief's 1e-6; measured 2.5e-10 on the goal where both settle on one point).
SPATIAL_REFERENCE_ATOL = 1e-6
# Standing figures (issue 13 targets): feet held to 1e-9 m and rad (each entry of the
# log6 pose error), chart coordinates within the joint box to 1e-12, first-order
# stationarity (the driver's measure and the independent LP's optimum) to 1e-7.
STANDING_HELD_ATOL = 1e-9
STANDING_LIMIT_ATOL = 1e-12
STANDING_STATIONARITY = 1e-7
# Sole footprints of the spatial figures (issue 13 item 6): the projection of a 2 cm thick
# collision box whose sole is tilted by a few mrad adds about 0.02·sin(tilt)/0.21 of its
# area (2.6e-4 measured on Talos's half_sitting); a flat FootSize rectangle is exact.
SOLE_AREA_RTOL = 1e-3
