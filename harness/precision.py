"""Float against double: the single-precision controller in closed loop next to the double one.

``python -m harness.precision`` (Makefile target ``float``) builds the float library
(``codegen.single``) and runs the paper experiment (0.04 sin t, F_ext 500 sin 0.5 t, t_F = 2 s)
with both compiled controllers, printing the differences in u, y and the controller state.
"""

from __future__ import annotations

import math
import sys
from dataclasses import dataclass

import numpy as np

from codegen import single
from codegen.cli import Parser, float_in
from design import params as params_mod
from design.params import Params
from harness import sil, simulate


@dataclass(frozen=True)
class Accuracy:
    """Float vs double on one closed-loop run."""

    duration: float
    max_du: float  # V: max |u_float - u_double| over the run
    max_dy: float  # m: max |y_float - y_double|
    max_sigma_float: float  # m: max |y - y_ref| after t_F + 0.1 s, float controller
    max_sigma_double: float  # m: the same, double controller
    max_dstate_rel: float  # largest relative controller-state difference at the end of the run
    max_u: float = math.nan  # V: max |u_double|, the scale of max_du

    @property
    def sigma_ok(self) -> bool:
        """Both controllers keep max abs(sigma) below 1 mm after t_F + 0.1 s."""
        return self.max_sigma_float < 1e-3 and self.max_sigma_double < 1e-3

    def lines(self) -> list[str]:
        return [f"paper experiment (0.04 sin t, F_ext 500 sin 0.5t, t_F = 2 s), {self.duration:g} s closed loop:",
                f"  max |u_float - u_double|          = {self.max_du:.3e} V (max |u| = {self.max_u:.3g} V)",
                f"  max |y_float - y_double|          = {self.max_dy:.3e} m",
                f"  max |sigma| after t_F+0.1, float  = {self.max_sigma_float:.3e} m",
                f"  max |sigma| after t_F+0.1, double = {self.max_sigma_double:.3e} m",
                f"  below 1 mm: {'yes' if self.sigma_ok else 'NO'}"]


def compare(duration: float = 6.0, params: Params | None = None, kind: str = "proposed") -> Accuracy:
    """Closed loop of the float controller against the double one (harness.sil.CController).

    Parameters
    ----------
    duration : float
        Length of the run [s].
    params : Params, optional
        Parameters (default design/actuator.toml).
    kind : str
        "proposed" or "ism".

    Returns
    -------
    Accuracy
        Differences in u [V], y [m] and the controller state (relative).
    """
    params = params if params is not None else params_mod.load()
    t_F = 2.0
    kw = dict(t_F=t_F, duration=duration, reference=simulate.SINE, force=simulate.PAPER_FORCE)
    f_ctrl = single.controller(kind, params=params)
    d_ctrl = sil.CController(kind)
    rf = simulate.simulate(params, f_ctrl, label="float", **kw)
    rd = simulate.simulate(params, d_ctrl, label="double", **kw)
    after = rd.t > t_F + 0.1
    sig_f = np.abs(rf.x[:, 3] - rf.ref[:, 0])[after]
    sig_d = np.abs(rd.x[:, 3] - rd.ref[:, 0])[after]
    xd, xf = d_ctrl.x, f_ctrl.x
    rel = float(np.max(np.abs(xf - xd) / np.maximum(np.abs(xd), 1e-12)))
    return Accuracy(duration=duration, max_du=float(np.max(np.abs(rf.u - rd.u))),
                    max_dy=float(np.max(np.abs(rf.x[:, 3] - rd.x[:, 3]))),
                    max_sigma_float=float(sig_f.max()) if sig_f.size else math.nan,
                    max_sigma_double=float(sig_d.max()) if sig_d.size else math.nan, max_dstate_rel=rel,
                    max_u=float(np.max(np.abs(rd.u))))




def main(argv: list[str] | None = None) -> int:
    ap = Parser(prog="python -m harness.precision", description=__doc__.splitlines()[0])
    ap.add_argument("--duration", type=float_in(0.0, 60.0, "s", lo_open=True), default=6.0,
                    help="closed-loop duration [s]")
    a = ap.parse_args(argv)
    fb = single.emit()
    print(f"float build: {fb.src}/ and {fb.shared.name} ({' '.join(single.FLOAT_FLAGS)})")
    print("\n".join(compare(a.duration).lines()))
    return 0


if __name__ == "__main__":
    sys.exit(main())
