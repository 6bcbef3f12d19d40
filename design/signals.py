"""The embedded step's named signals: measurements, reference, state, diagnostics, units, status bits.

One place for the names and units the C API, the harness and the tests share (the generated
header's struct fields and ``P_STATUS_*`` macros are rendered from these).
"""

from __future__ import annotations

MEAS_NAMES = ("p_N", "p_P", "v", "y", "a")
MEAS_UNITS = ("Pa", "Pa", "m/s", "m", "m/s^2")
REF_NAMES = ("y_ref", "dy_ref", "ddy_ref", "dddy_ref")
REF_UNITS = ("m", "m/s", "m/s^2", "m/s^3")
STATE_NAMES = ("k", "delta_1", "delta_2", "delta_3", "s_mem", "v1", "u_prev", "N_F", "z_prev", "y_ref_prev",
               "mode", "y_hat", "v_hat", "a_hat", "w_hat", "dw_hat")
STATE_UNITS = ("samples", "m/s^5", "m/s^4", "m/s^3", "m/s^2", "m/s^3", "V", "samples", "m/s^3", "m", "1",
               "m", "m/s", "m/s^2", "m/s^3", "m/s^4")
# delta: B^T delta = delta_3 enters the jerk (m/s^3); delta' = -A_c^T delta makes delta_2 = -delta_3' + ...
# (m/s^4) and delta_1 (m/s^5).
# s_mem: observer prior of the acceleration a (proposed) or sigma''(0) (reference [18]);
# v1: observer integrator (proposed) or integral of u_n (reference [18], m/s^2);
# z_prev: the observer's estimate at the previous sample (unused by reference [18]);
# k, N_F: samples since the plan started and its horizon N_F = round(t_F / Ts) (a recovery restarts
# the plan); integer-valued, so exact in double and in float (below 2^24);
# mode: 0 = predefined-time plan, 1 = recovery law (design.recovery), 2 = recovery after a fallback,
# whose first good sample also restarts the observer (0 always for reference [18]);
# y_hat .. dw_hat: the estimator's prior for the next sample (design.estimator; w_hat, dw_hat only for the ESO,
# the block is unused when v and a are measured).
MODE_PLAN, MODE_RECOVERY, MODE_RESTART = 0.0, 1.0, 2.0  # values of the state's mode
STATE_INTEGERS = ("k", "N_F", "mode")  # uint32_t in the C API's state; reals inside the kernels
DIAG_NAMES = ("sigma", "dsigma", "ddsigma", "e", "z", "u_n", "u_d", "Phi", "Psi", "u_tilde", "u_raw", "status")
DIAG_UNITS = ("m", "m/s", "m/s^2", "m/s^2", "m/s^3", "m/s^3", "m/s^3", "(m/s^3)/V", "m/s^3", "m/s^3", "V", "1")

# Status bits of the step (the C wrapper adds input-validation bits above these).
STATUS_SATURATED = 1 << 0   # |u_raw| > u_max: output clipped
STATUS_PHI_FLOOR = 1 << 1   # Phi below controller.phi_floor: divided by the floor
STATUS_NOMINAL_OFF = 1 << 2  # delta term not applied: t > t_F, or the recovery law has u_n (information)
STATUS_TIME_CLAMP = 1 << 3  # sample counter reached K_CLAMP and stopped
STATUS_TF_CLAMP = 1 << 4    # init: t_F outside [t_F_min, t_F_max], clamped
STATUS_MEAS_NONFINITE = 1 << 5  # a measurement is NaN or +/-Inf
STATUS_PRESSURE_BAND = 1 << 6   # p_N or p_P outside [guard.p_lo, guard.p_hi] (includes <= 0)
STATUS_STROKE = 1 << 7          # |y| > guard.y_abs: beyond the end stops (a chamber volume near or below 0)
STATUS_MEAS_RANGE = 1 << 8      # |v| or |a| beyond guard.v_abs / guard.a_abs (measured v and a only)
STATUS_REF_INVALID = 1 << 9     # a reference field is NaN/Inf or beyond guard's reference limits
STATUS_REF_JUMP = 1 << 10       # y_ref moved more than guard.ref_jump from its prediction (law continues)
STATUS_FALLBACK = 1 << 11       # output is the fallback 0 V; observer held (proposed: delta too), time advances
STATUS_RECOVERY = 1 << 12       # recovery law has u_n: after saturation, end-stop contact or a fallback
STATUS_REPLAN = 1 << 13         # recovery left: plan restarted from this sample, horizon recovery.t_replan
STATUS_CONTACT = 1 << 14        # |y| > recovery.y_contact (on an end stop): observer held, recovery entered
FAULT_MASK = (STATUS_MEAS_NONFINITE | STATUS_PRESSURE_BAND | STATUS_STROKE | STATUS_MEAS_RANGE
              | STATUS_REF_INVALID)  # an input was bad: the output is the fallback
INFO_MASK = (STATUS_SATURATED | STATUS_PHI_FLOOR | STATUS_NOMINAL_OFF | STATUS_TIME_CLAMP | STATUS_TF_CLAMP
             | STATUS_REF_JUMP | STATUS_FALLBACK | STATUS_RECOVERY | STATUS_REPLAN | STATUS_CONTACT)  # the law ran

K_CLAMP = float(2**23)  # samples: the counter stops here, far beyond any N_F, below float's 2^24 exact integers
