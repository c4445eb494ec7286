"""Controller magnitude responses over families of design values (paper Figures 2 and 6).

Figure 2: LQG/LTR controllers (Eqs. 19-20) with R_c, R_o or G_d varied.
Figure 6: frequency-weighted controllers (Eq. 38) with the filter corner or the
pass/stop-band gain ratio (1 to 100) varied; the weights are
:meth:`~auv_cosim.fwlqg.FrequencyWeights.from_corner`.  Each curve is
|C(j w)| of the controller from y (m) to beta (rad), in rad/m.
"""

from __future__ import annotations

import dataclasses
import os
from dataclasses import dataclass

import numpy as np

from .atomic import write_atomically

from .fwlqg import FrequencyWeights, fw_lqg_design
from .lqg import DesignParams, lqg_ltr_design
from .vehicle import VehicleParams

#: Design parameters an LQG/LTR family may vary (fields of DesignParams).
LQG_PARAMETERS = ("R_c", "R_o", "G_d", "A_d", "u0", "hydro_scale")
#: Filter parameters an FW-LQG family may vary (arguments of FrequencyWeights.from_corner).
FW_PARAMETERS = ("corner_rad_s", "ratio")
#: Default frequency grid (rad/s) of the curves.
DEFAULT_OMEGA = np.logspace(-4.0, 3.0, 400)


@dataclass(frozen=True)
class DesignCurves:
    """A family of controller magnitude responses: ``magnitude[i]`` is |C_i(j omega)| for ``values[i]``."""

    kind: str  #: "lqg_ltr" or "fw_lqg"
    parameter: str  #: the varied parameter
    values: tuple  #: its values, one per curve
    omega: np.ndarray  #: frequencies (rad/s)
    magnitude: np.ndarray  #: len(values) x len(omega), rad/m


def magnitude_response(controller, omega: np.ndarray) -> np.ndarray:
    """|C(j omega)| of a SISO ``control.StateSpace`` by a linear solve per frequency."""
    A, B, C, D = (np.asarray(m, dtype=float) for m in (controller.A, controller.B, controller.C, controller.D))
    n = A.shape[0]
    eye = np.eye(n)
    out = np.empty(len(omega))
    for i, w in enumerate(omega):
        value = D[0, 0] + (C @ np.linalg.solve(1j * w * eye - A, B))[0, 0] if n else D[0, 0]
        out[i] = abs(value)
    return out


def lqg_ltr_curves(
    parameter: str,
    values,
    base: DesignParams | None = None,
    vehicle: VehicleParams | None = None,
    omega: np.ndarray | None = None,
) -> DesignCurves:
    """Figure 2: LQG/LTR controller magnitudes with ``parameter`` (one of :data:`LQG_PARAMETERS`) varied."""
    if parameter not in LQG_PARAMETERS:
        raise ValueError(f"LQG/LTR family parameter {parameter!r} is not one of {', '.join(LQG_PARAMETERS)}")
    base = base or DesignParams()
    omega = DEFAULT_OMEGA if omega is None else np.asarray(omega, dtype=float)
    rows = []
    for value in values:
        design = lqg_ltr_design(vehicle, dataclasses.replace(base, **{parameter: float(value)}))
        rows.append(magnitude_response(design.controller(), omega))
    return DesignCurves("lqg_ltr", parameter, tuple(float(v) for v in values), omega, np.array(rows))


def fw_lqg_curves(
    parameter: str,
    values,
    corner_rad_s: float = 0.01,
    ratio: float = 100.0,
    base: DesignParams | None = None,
    vehicle: VehicleParams | None = None,
    omega: np.ndarray | None = None,
) -> DesignCurves:
    """Figure 6: FW-LQG controller magnitudes with the corner or the gain ratio varied.

    ``parameter`` is "corner_rad_s" (the other held at ``ratio``) or "ratio"
    (corner held at ``corner_rad_s``); ratio 1 is the LQG/LTR controller.
    """
    if parameter not in FW_PARAMETERS:
        raise ValueError(f"FW-LQG family parameter {parameter!r} is not one of {', '.join(FW_PARAMETERS)}")
    omega = DEFAULT_OMEGA if omega is None else np.asarray(omega, dtype=float)
    rows = []
    for value in values:
        args = {"corner_rad_s": corner_rad_s, "ratio": ratio, parameter: float(value)}
        design = fw_lqg_design(vehicle, base, FrequencyWeights.from_corner(**args))
        rows.append(magnitude_response(design.controller(), omega))
    return DesignCurves("fw_lqg", parameter, tuple(float(v) for v in values), omega, np.array(rows))


def plot_curves(curves: DesignCurves, path: str | os.PathLike, title: str | None = None) -> None:
    """Plot a family (magnitude in dB against log frequency) to ``path`` (format from the suffix), atomically."""
    import matplotlib

    matplotlib.use("Agg")
    from matplotlib.figure import Figure

    fig = Figure(figsize=(7.0, 4.5))
    ax = fig.add_subplot()
    for value, row in zip(curves.values, curves.magnitude):
        ax.semilogx(curves.omega, 20.0 * np.log10(row), label=f"{curves.parameter} = {value:g}")
    ax.set_xlabel("frequency (rad/s)")
    ax.set_ylabel("|C(jw)| (dB re 1 rad/m)")
    name = "LQG/LTR" if curves.kind == "lqg_ltr" else "FW-LQG"
    ax.set_title(title or f"{name} controller magnitude, {curves.parameter} varied", fontsize="medium", wrap=True)
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize="small")
    fig.tight_layout()
    fmt = (os.path.splitext(os.fspath(path))[1] or ".png").lstrip(".")
    write_atomically(path, lambda tmp: fig.savefig(tmp, format=fmt))
