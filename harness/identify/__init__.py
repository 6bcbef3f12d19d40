"""Identification of the seal friction on the bench: ``python -m harness.identify`` (``make identify``).

Four commands:

* ``reference --out REF.csv [--duration S]``: the excitation to run on the bench with the default
  controller and F_ext = 0 (:mod:`.excitation`);
* ``friction LOG.csv [--params FILE] [--write] [--plot PNG]``: identify b_v, F_c, F_s, v_s, v_w of
  ``[plant]`` (design.plant.friction_force) and the pressure sensors' force bias from the bench's log
  (:mod:`.fit`), print them as TOML, write them into the parameter file (:mod:`.paramfile`) and draw the
  friction-velocity map (:mod:`.plot`);
* ``simulate-log --out LOG.csv [--F_c N ...] [--sigma0 N/m [--sigma1 N s/m]]``: the log of the simulated
  bench with a known truth friction (static map, or LuGre with ``--sigma0``), for users without a bench and
  for the tests (:mod:`.simlog`);
* ``acceptance [--out DIR] [--workers N] [--seeds N]``: what the identified block buys in closed loop on the
  simulated bench (static and LuGre truths, twice the sensor noise; the retuned controller against the
  unaware one and the exact truth) and the parameters' errors, as ``identify_acceptance.md`` (:mod:`.acceptance`).

Excitation
----------
Velocity plateaus at 8 log-spaced speeds, 2 mm/s to 0.3 m/s (ratio 2.05), each run -v, +v, -v so that
both directions are covered and the level starts and ends at y = 0 at rest; plateaus of 0.5 s per
direction (the 0.3 m/s one is stroke-limited to 0.3 s: abs(y_ref) <= 60 mm, 12 mm inside the 72 mm stroke);
transitions are septic smoothsteps of the velocity (y in C^4, y''' continuous and bounded), at most
10 m/s^2 and 1000 m/s^3 (the guard allows 500 m/s^2 and 1e5 m/s^3), at least 50 ms long. Duration 9.42 s,
with 0.2 s of rest at both ends (``--duration`` stretches the plateaus). The slow
levels do not give steady sliding: below about 20 mm/s the friction's negative (Stribeck) slope makes the
loop (whose model has no Coulomb friction) stick and slip, and the stick phases creep through
abs(v) < 2 mm/s while the pressure force ramps over the whole static map: that is where F_s and v_w show;
the steady plateaus from 35 mm/s on give F_c and b_v, and the Stribeck decay between gives v_s.

Method
------
1. Force balance on the measured signals. Off the end stops M a = S (p_P - p_N) - F_f(v), so the
   measured friction is F = S (p_P,meas - p_N,meas) - M a = F_f(v) + S (o_P - o_N): a constant pressure
   offset difference is a force bias, separable from F_f because F_f is odd in v and the excitation runs
   both directions.
2. v and a from y by a Savitzky-Golay differentiator (non-causal, zero phase: 21 ms cubic window); the
   pressure difference is smoothed by the same window, so that both sides of the balance have the same
   phase and gain. The cubic passes F_f(v(t)) while it bends within the window; the window trades the
   velocity noise of the 1 um quantisation (0.06 mm/s rms at 21 ms, errors-in-variables bias in the steep
   abs(v) < v_w region) against the smoothing of fast events.
3. Samples used: off the log's ends, more than two windows away from end-stop contact, and quasi-steady
   (over one window v changes by at most half of abs(v) + 1 mm/s): a slip of a stick-slip cycle changes v
   by tens of mm/s within a window, where the smoothed force and the force at the smoothed velocity differ.
4. Bounded nonlinear least squares (scipy.optimize.least_squares, trust region reflective) of
   F_f(v) + bias against F, with the bounds of the schema's metadata (design.params_schema.Plant) and
   v_s, v_w on a log scale. The start is the best point of a (v_s, v_w) grid where the model is linear in
   (b_v, F_c, F_s, bias) (bounded linear least squares: variable projection), so the fit does not depend
   on a guess.
5. The Stribeck term is kept only when significant: the model with F_s = F_c (v_s then has no effect and
   is not identified; the file's value is kept) is fitted too, and the likelihood ratio of the two, with the
   residual's variance and correlation time, must exceed chi^2(2) at 0.999 (13.8). Standard errors come
   from the Jacobian, scaled by the same variance and correlation time.

Accuracy on the simulated bench (tests/test_identify.py; proposed controller of design/actuator.toml,
whose model has F_c = F_s = 0; bench sensors; the 9.42 s excitation): F_c, F_s, b_v within 1 %, v_s
within 7 %, v_w within 2 %, the bias of a 0.1 bar offset within 0.1 %; the table is in that module's docstring.
"""

from __future__ import annotations

from harness.identify.excitation import REF_COLUMNS, Excitation, TableReference, design, read_reference, write_reference
from harness.identify.fit import FrictionFit, friction, identify
from harness.identify.logfile import LOG_COLUMNS, Log, log_from_run, read_log, write_log
from harness.identify.paramfile import toml_block, write_params
from harness.identify.simlog import simulate_log

__all__ = ["LOG_COLUMNS", "REF_COLUMNS", "Excitation", "FrictionFit", "Log", "TableReference", "design", "friction",
           "identify", "log_from_run", "read_log", "read_reference", "simulate_log", "toml_block", "write_log",
           "write_params", "write_reference"]
