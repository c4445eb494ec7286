"""Controller magnitude responses over families of design values (paper Figures 2 and 6).

Figure 2: LQG/LTR controllers (Eqs. 19-20) with R_c, R_o or G_d varied.
Figure 6: frequency-weighted controllers (Eq. 38) with the filter corner or the
pass/stop-band gain ratio (1 to 100) varied; the weights are
:meth:`~auv_cosim.fwlqg.FrequencyWeights.from_corner`.  Each curve is
|C(j w)| of the controller from y (m) to beta (rad), in rad/m.

With ``true_linearisation`` a family also carries each controller's loop
L(j w) = -C(j w) P(j w) on the model it was designed on (Eq. 10) and on the
true linearisation of the vehicle and altimeter
(:func:`~auv_cosim.linearisation.true_linear_model`), with the closed loop's
stability on each, and :func:`plot_curves` draws both.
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
    #: model name ("Eq. (10)", "true linearisation") -> L(j omega), len(values) x len(omega) complex; None: not computed
    loops: dict | None = None
    #: model name -> closed-loop stability of each curve's controller on that model (tuple of bools)
    stable: dict | None = None


#: The two plant models of a family's loops (keys of :attr:`DesignCurves.loops`).
LOOP_MODELS = ("Eq. (10)", "true linearisation")


def frequency_response(A: np.ndarray, B: np.ndarray, C: np.ndarray, D: np.ndarray, omega: np.ndarray) -> np.ndarray:
    """C (j omega I - A)^{-1} B + D of a SISO state space, complex, one linear solve per frequency."""
    A, B, C, D = (np.asarray(m, dtype=float) for m in (A, B, C, D))
    n = A.shape[0]
    eye = np.eye(n)
    out = np.empty(len(omega), dtype=complex)
    for i, w in enumerate(omega):
        out[i] = D[0, 0] + (C @ np.linalg.solve(1j * w * eye - A, B))[0, 0] if n else D[0, 0]
    return out


def loop_responses(designs: list, vehicle: VehicleParams | None, omega: np.ndarray) -> tuple[dict, dict]:
    """L(j omega) = -C P of each design on Eq. (10) and on the true linearisation, and the loops' stability."""
    from .linearisation import design_on_both_models

    vehicle = vehicle or VehicleParams()
    loops = {name: [] for name in LOOP_MODELS}
    stable = {name: [] for name in LOOP_MODELS}
    for design in designs:
        ctrl = design.controller()
        c = frequency_response(ctrl.A, ctrl.B, ctrl.C, ctrl.D, omega)
        both = design_on_both_models(design, vehicle)
        for name, key in zip(LOOP_MODELS, ("eq10", "true")):
            m = both[key]["model"]
            loops[name].append(-c * frequency_response(m.A, m.B, m.C, np.zeros((1, 1)), omega))
            stable[name].append(both[key]["stable"])
    return ({k: np.array(v) for k, v in loops.items()}, {k: tuple(v) for k, v in stable.items()})


def magnitude_response(controller, omega: np.ndarray) -> np.ndarray:
    """|C(j omega)| of a SISO ``control.StateSpace`` by a linear solve per frequency."""
    return np.abs(frequency_response(controller.A, controller.B, controller.C, controller.D, omega))


def lqg_ltr_curves(
    parameter: str,
    values,
    base: DesignParams | None = None,
    vehicle: VehicleParams | None = None,
    omega: np.ndarray | None = None,
    true_linearisation: bool = False,
) -> DesignCurves:
    """Figure 2: LQG/LTR controller magnitudes with ``parameter`` (one of :data:`LQG_PARAMETERS`) varied.

    ``true_linearisation``: also the loops on Eq. (10) and on the true linearisation (module docstring).
    """
    if parameter not in LQG_PARAMETERS:
        raise ValueError(f"LQG/LTR family parameter {parameter!r} is not one of {', '.join(LQG_PARAMETERS)}")
    base = base or DesignParams()
    omega = DEFAULT_OMEGA if omega is None else np.asarray(omega, dtype=float)
    designs = [lqg_ltr_design(vehicle, dataclasses.replace(base, **{parameter: float(value)})) for value in values]
    rows = [magnitude_response(design.controller(), omega) for design in designs]
    loops, stable = loop_responses(designs, vehicle, omega) if true_linearisation else (None, None)
    return DesignCurves("lqg_ltr", parameter, tuple(float(v) for v in values), omega, np.array(rows), loops, stable)


def fw_lqg_curves(
    parameter: str,
    values,
    corner_rad_s: float = 0.01,
    ratio: float = 100.0,
    base: DesignParams | None = None,
    vehicle: VehicleParams | None = None,
    omega: np.ndarray | None = None,
    true_linearisation: bool = False,
) -> DesignCurves:
    """Figure 6: FW-LQG controller magnitudes with the corner or the gain ratio varied.

    ``parameter`` is "corner_rad_s" (the other held at ``ratio``) or "ratio"
    (corner held at ``corner_rad_s``); ratio 1 is the LQG/LTR controller.
    ``true_linearisation``: also the loops on Eq. (10) and on the true linearisation (module docstring).
    """
    if parameter not in FW_PARAMETERS:
        raise ValueError(f"FW-LQG family parameter {parameter!r} is not one of {', '.join(FW_PARAMETERS)}")
    omega = DEFAULT_OMEGA if omega is None else np.asarray(omega, dtype=float)
    designs = []
    for value in values:
        args = {"corner_rad_s": corner_rad_s, "ratio": ratio, parameter: float(value)}
        designs.append(fw_lqg_design(vehicle, base, FrequencyWeights.from_corner(**args)))
    rows = [magnitude_response(design.controller(), omega) for design in designs]
    loops, stable = loop_responses(designs, vehicle, omega) if true_linearisation else (None, None)
    return DesignCurves("fw_lqg", parameter, tuple(float(v) for v in values), omega, np.array(rows), loops, stable)


def plot_curves(curves: DesignCurves, path: str | os.PathLike, title: str | None = None) -> None:
    """Plot a family (magnitude in dB against log frequency) to ``path`` (format from the suffix), atomically."""
    import matplotlib

    matplotlib.use("Agg")
    from matplotlib.figure import Figure

    loops = curves.loops
    fig = Figure(figsize=(7.0, 4.5 if loops is None else 10.0))
    ax = fig.add_subplot(1 if loops is None else 3, 1, 1)
    colours = [f"C{i % 10}" for i in range(len(curves.values))]
    for value, row, colour in zip(curves.values, curves.magnitude, colours):
        ax.semilogx(curves.omega, 20.0 * np.log10(row), color=colour, label=f"{curves.parameter} = {value:g}")
    ax.set_xlabel("frequency (rad/s)")
    ax.set_ylabel("|C(jw)| (dB re 1 rad/m)")
    name = "LQG/LTR" if curves.kind == "lqg_ltr" else "FW-LQG"
    ax.set_title(title or f"{name} controller magnitude, {curves.parameter} varied", fontsize="medium", wrap=True)
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize="small")
    if loops is not None:
        # the loop L = -C P on the design model (solid) and on the true linearisation (dashed)
        mag, phase = fig.add_subplot(3, 1, 2, sharex=ax), fig.add_subplot(3, 1, 3, sharex=ax)
        for style, model in zip(("-", "--"), LOOP_MODELS):
            for i, (value, colour) in enumerate(zip(curves.values, colours)):
                response = loops[model][i]
                stable = "stable" if curves.stable[model][i] else "UNSTABLE"
                label = f"{model}, {curves.parameter} = {value:g}: {stable}"
                mag.semilogx(curves.omega, 20.0 * np.log10(np.abs(response)), style, color=colour, label=label)
                phase.semilogx(curves.omega, np.degrees(np.unwrap(np.angle(response))), style, color=colour)
        mag.axhline(0.0, color="k", lw=0.6)
        mag.set_ylabel("|L(jw)| (dB)")
        mag.set_title("loop L = -C P: solid on Eq. (10), dashed on the true linearisation", fontsize="medium")
        mag.grid(True, which="both", alpha=0.3)
        mag.legend(fontsize="x-small", ncol=2)
        phase.set_ylabel("arg L(jw) (deg)")
        phase.set_xlabel("frequency (rad/s)")
        phase.grid(True, which="both", alpha=0.3)
    fig.tight_layout()
    fmt = (os.path.splitext(os.fspath(path))[1] or ".png").lstrip(".")
    write_atomically(path, lambda tmp: fig.savefig(tmp, format=fmt))
