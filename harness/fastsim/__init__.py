"""Fast compiled closed-loop simulator: plant integrator + controller in one generated C function.

One sample of the closed loop (sensors, controller step, fixed-step RK4 integration of the truth plant
over the 1 ms hold, in-loop metric and simulator-failure accumulators) is a CasADi SX Function,
chained over the run and code-generated to C, compiled once and called through ctypes: one call from
Python simulates one run. The package has one concept per module:

=================  =====================================================================================
``layout``         :class:`Config` (what the generated code depends on), the runtime inputs
                   (:data:`PARAM_NAMES`, :func:`default_inputs`, the sensor noise of
                   :func:`harness_noise` / :func:`sensor_inputs`), the state and record names
``model``          the symbolic closed loop (sensors and delay line, RK4 with the contact sub-steps,
                   the metrics of ``harness.metrics``): :func:`build`
``simfail``        the simulator-failure checks (:data:`SIM_FAIL_CRITERIA`, :func:`describe_sim_fail`)
``cache``          C generation and gcc into ``build/fastsim/<hash>/``: :func:`compile_library`
``loader``         the ctypes loader :class:`FastSim` and the results :class:`FastRun`
=================  =====================================================================================

Integrator accuracy (``python -m harness.bench_sim`` measures it, ``accuracy``): classical RK4,
``Config.substeps`` = :data:`DEFAULT_SUBSTEPS` steps per 1 ms sample off the end stops and
``contact_substeps`` = :data:`DEFAULT_CONTACT_SUBSTEPS` near one (see ``model``). The default is the
cheapest count whose max abs(y_fast - y_ref) against the CVODES reference (RTOL 1e-10) is <= 0.5 um (the
1 um spec with a factor 2) on every paper experiment of tests/test_fastsim.py. Measured (tuned design,
ideal sensors, t_F = 2 s, 500 sin(0.5 t) N):

==========================  ==========  ==========  ==========
experiment                  1 step      2 steps     4 steps
==========================  ==========  ==========  ==========
proposed/poly/sine 4 s      5.39e-10 m  5.39e-10 m  5.39e-10 m
proposed/poly/constant 4 s  6.60e-10 m  2.76e-10 m  2.76e-10 m
proposed/iso/sine 4 s       5.08e-10 m  5.08e-10 m  5.08e-10 m
proposed/iso/constant 4 s   6.58e-10 m  3.01e-10 m  3.01e-10 m
ism/poly/sine 1.5 s         3.29e-09 m  1.67e-10 m  1.33e-10 m
ism/poly/constant 1.5 s     1.40e-08 m  7.42e-10 m  1.18e-10 m
==========================  ==========  ==========  ==========

(``ism`` up to its switching divergence, ``accuracy.agreement_window``; 2 and 4 steps sit at the
reference's own floor.) 1 step is 36 times inside the margin, and the 20 s timed experiment agrees to
5.4e-10 m at 1 and at 2 steps; 1 step runs 1.34x faster than 2 in CPU time (wall medians 1.5-1.8x
on a loaded 2-core machine; interleaved runs, ``python -m harness.bench_sim``). At
h = 1 ms the pneumatic spring (~150 rad/s) gives h lambda ~ 0.15, far inside RK4's stability
interval; the end stops keep their 16 sub-steps.

Seal friction in the truth (spread keys F_c, F_s, v_s, v_w besides b_v, as ``design.plant.truth_rhs``):
its slope b_v + F_s / v_w at v = 0 is a fast real mode, so each run takes the smallest level of
``substep_levels`` (1, 2, 4, ... ``Config.max_substeps`` = 64, and 16 near a stop) with h x
``friction_rate`` <= ``FRICTION_H_RATE`` = 2 (``model``; a run needing more than 64 fails
``SIM_FAIL_FRICTION``). Measured against CVODES (tests/test_friction_truth.py; proposed, ideal sensors,
4 s; the same figures to 3 digits with FRICTION_H_RATE 2.5, 1 and 0.5):

===================================================  ==========  ===========
truth friction                                       sub-steps   max abs(dy)
===================================================  ==========  ===========
Coulomb 20 N, poly, sine                             2           5.4e-10 m
Coulomb 50 N, Stribeck 70 N, poly, sine              8           5.6e-09 m
Coulomb 50 N, Stribeck 70 N, poly, constant          8           2.0e-08 m
80 / 130 N, v_s 2 mm/s, v_w 1 mm/s, iso, sine        32          2.8e-09 m
===================================================  ==========  ===========

A 10 s run (iso valve, ideal sensors) costs 14 ms without seal friction, 21 ms at Coulomb 20 N, 53 ms
at 50 / 70 N and 189 ms at the campaign's steepest corner (wall, one core).

The dynamic LuGre truth (``harness.simulate.LuGre``; design.plant.lugre_truth_rhs) is a runtime choice
of the same library: spread keys ``sigma0`` [N/m] > 0 and ``sigma1`` [N s/m] make the run's truth LuGre
(bristle deflection ``z_lugre``, initial 0, in the state and the record; 0 with the static map). Its
sub-steps follow ``simfail.lugre_rate`` at the sample's speed (the bristles relax at sigma0 abs(v) / g).
Measured against CVODES (4 s): 7.1e-9 m at sigma0 = 1e5 (50 / 70 N, poly, sine), 3.1e-8 m at 3e5 (30 /
40 N, iso, constant); 22 to 122 ms per 10 s run. At sigma0 = 1e6 with a steep Stribeck drop the closed
loop's stick-slip is so sensitive that CVODES moves by 1.8e-4 m between RTOL 1e-10 and 1e-12: there no
simulator is a 1 um reference, and a run's figures are reproducible, not integrator-independent.
"""

from __future__ import annotations

from .cache import CACHE_DIR, DEFAULT_FLAGS, ROOT, Meta, compile_library
from .layout import (
    ACC_NAMES,
    DEFAULT_CONTACT_SUBSTEPS,
    DEFAULT_MAX_SUBSTEPS,
    DEFAULT_SUBSTEPS,
    FRICTION_SPREAD_NAMES,
    LUGRE_SPREAD_NAMES,
    MAX_DELAY,
    NOISE_NAMES,
    PARAM_NAMES,
    PHASOR_NAMES,
    PLANT_NAMES,
    SENSOR_KINDS,
    SPREAD_NAMES,
    TRUTH_SPREAD_NAMES,
    Z_NAME,
    Config,
    c_param_names,
    default_inputs,
    delay_names,
    harness_noise,
    input_names,
    n_force,
    rec_names,
    sensor_inputs,
    state_names,
    substep_levels,
)
from .loader import FastRun, FastSim
from .model import CONTACT_MARGIN, Functions, build
from .simfail import (
    FAIL_P_FACTOR,
    FAIL_V_FACTOR,
    FAIL_Y_PENETRATION,
    FRICTION_H_RATE,
    LUGRE_V_MARGIN,
    RK4_STABILITY,
    SIM_FAIL_ACC_NAMES,
    SIM_FAIL_CRITERIA,
    SIM_FAIL_FRICTION,
    SIM_FAIL_NONFINITE,
    SIM_FAIL_PRESSURE,
    SIM_FAIL_STIFF,
    SIM_FAIL_STROKE,
    SIM_FAIL_VELOCITY,
    SIM_FAIL_VOLUME,
    describe_sim_fail,
    friction_rate,
    friction_slope,
    friction_substeps,
    lugre_rate,
    run_friction_rate,
)

__all__ = [
    "ACC_NAMES", "CACHE_DIR", "CONTACT_MARGIN", "DEFAULT_CONTACT_SUBSTEPS", "DEFAULT_FLAGS", "DEFAULT_MAX_SUBSTEPS",
    "DEFAULT_SUBSTEPS", "FAIL_P_FACTOR", "FAIL_V_FACTOR", "FAIL_Y_PENETRATION", "FRICTION_H_RATE",
    "FRICTION_SPREAD_NAMES", "LUGRE_SPREAD_NAMES", "LUGRE_V_MARGIN", "MAX_DELAY", "NOISE_NAMES", "PARAM_NAMES",
    "PHASOR_NAMES", "PLANT_NAMES", "RK4_STABILITY", "ROOT", "SENSOR_KINDS", "SIM_FAIL_ACC_NAMES", "SIM_FAIL_CRITERIA",
    "SIM_FAIL_FRICTION", "SIM_FAIL_NONFINITE", "SIM_FAIL_PRESSURE", "SIM_FAIL_STIFF", "SIM_FAIL_STROKE",
    "SIM_FAIL_VELOCITY", "SIM_FAIL_VOLUME", "SPREAD_NAMES", "TRUTH_SPREAD_NAMES", "Z_NAME", "Config", "FastRun",
    "FastSim", "Functions", "Meta", "build", "c_param_names", "compile_library", "default_inputs", "delay_names",
    "describe_sim_fail", "friction_rate", "friction_slope", "friction_substeps", "harness_noise", "input_names",
    "lugre_rate", "n_force", "rec_names", "run_friction_rate", "sensor_inputs", "state_names", "substep_levels",
]
