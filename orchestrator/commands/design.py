"""``auv-cosim design``: LQG/LTR or frequency-weighted LQG design on the linearised AUV.

Examples::

    auv-cosim design --u0 2 --Rc 30 --Ro 0.1 --Ad -0.1 --Gd 5 --json
    auv-cosim design --fw --fw-a1 1 --fw-b1 0.01 --fw-a2 0.01 --fw-b2 1
    auv-cosim design --family R_c=1,10,30,100 --plot build/fig02_rc.png
    auv-cosim design --fw --family ratio=1,3,10,30,100 --plot build/fig06_ratio.png
    auv-cosim design --fw --true-linearisation --family ratio=1,3,10 --plot build/fig06_true.png
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path

from auv_cosim.atomic import write_atomically
from ..errors import UserError

EPILOG = """\
Conventions (docs/design.md): beta = K x_hat (Eq. 20), K = -R_c^-1 B^T P (Eq. 22),
M = S C^T R_o^-1 (Eq. 24); for --fw, K and M are the gains of the augmented model
(x3, x, x1) and "controller" is C_FW = F3 C_bar (Eq. 38).  Margins are at the
plant input with L(s) = -C(s) P(s); gain margins are factors, null when there is
no crossing.  Complex numbers are [re, im] pairs.  --true-linearisation also
closes the loop on the numerical Jacobian of the nonlinear vehicle and altimeter
at the trim (auv_cosim/linearisation.py), which has the wing's incidence lift and
the propeller's heave force that Eq. (10) leaves out."""


def register(subparsers) -> None:
    p = subparsers.add_parser("design", help="LQG/LTR or FW-LQG design: gains, closed-loop poles, margins",
                              description=__doc__.split("\n")[0], epilog=EPILOG,
                              formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--u0", type=float, default=2.0, help="nominal surge speed u0 (m/s, default 2)")
    p.add_argument("--Rc", type=float, default=30.0, help="control weight R_c = sigma (default 30)")
    p.add_argument("--Ro", type=float, default=0.1, help="measurement-noise weight R_o = kappa (default 0.1)")
    p.add_argument("--Ad", type=float, default=-0.1, help="disturbance-model pole A_d (1/s, < 0, default -0.1)")
    p.add_argument("--Gd", type=float, default=5.0, help="disturbance-model gain G_d (> 0, default 5)")
    p.add_argument("--hydro-scale", type=float, default=1.0,
                   help="factor on the controller model's D_h coefficients (default 1; Figs. 32-33: 0.5)")
    p.add_argument("--fw", action="store_true", help="frequency-weighted LQG (Section 5.3, Appendix B)")
    for name, default, meaning in (("k1", 1.0, "F1 gain k"), ("a1", 1.0, "F1 zero a (rad/s)"),
                                   ("b1", 0.01, "F1 pole b (rad/s)"), ("k2", 1.0, "F2 gain k"),
                                   ("a2", 0.01, "F2 zero a (rad/s)"), ("b2", 1.0, "F2 pole b (rad/s)")):
        p.add_argument(f"--fw-{name}", type=float, default=default, help=f"{meaning} (default {default:g})")
    p.add_argument("--true-linearisation", action="store_true",
                   help="also the poles and margins of the same controller on the numerical Jacobian of the "
                        "nonlinear vehicle and altimeter at the trim, next to those on Eq. (10); with --plot the "
                        "loop's frequency response on both")
    p.add_argument("--json", action="store_true", help="print the design as JSON")
    p.add_argument("-o", "--output", type=Path, default=None, metavar="FILE", help="also write the JSON to FILE")
    p.add_argument("--family", default=None, metavar="NAME=V1,V2,...",
                   help="controller magnitude family for --plot: NAME is R_c, R_o, G_d, A_d, u0, hydro_scale "
                        "(LQG/LTR, Figure 2) or with --fw corner_rad_s, ratio (Figure 6)")
    p.add_argument("--plot", type=Path, default=None, metavar="FILE",
                   help="plot the controller magnitude (or the --family) to FILE (.png, .pdf, .svg)")
    p.set_defaults(func=run)


def run(args) -> int:
    from auv_cosim.fwlqg import FrequencyWeights, fw_lqg_design
    from auv_cosim.lqg import DesignParams, lqg_ltr_design
    from auv_cosim.vehicle import VehicleParams

    params = DesignParams(u0=args.u0, R_c=args.Rc, R_o=args.Ro, A_d=args.Ad, G_d=args.Gd, hydro_scale=args.hydro_scale)
    weights = FrequencyWeights(fw_k1=args.fw_k1, fw_a1=args.fw_a1, fw_b1=args.fw_b1,
                               fw_k2=args.fw_k2, fw_a2=args.fw_a2, fw_b2=args.fw_b2)
    vehicle = VehicleParams()
    try:
        design = fw_lqg_design(vehicle, params, weights) if args.fw else lqg_ltr_design(vehicle, params)
        result = design_summary(design, vehicle, fw=args.fw, true_linearisation=args.true_linearisation)
        if args.plot is not None:
            _plot(args, design, params, weights, vehicle)
        elif args.family is not None:
            raise UserError("--family needs --plot FILE")
    except ValueError as exc:
        raise UserError(str(exc)) from None
    text = json.dumps(result, indent=2)
    if args.output is not None:
        _write_atomic(args.output, text + "\n")
    if args.json:
        sys.stdout.write(text + "\n")
    else:
        sys.stdout.write(readable_summary(result))
    return 0


def design_summary(design, vehicle, fw: bool, true_linearisation: bool = False) -> dict:
    """JSON-ready dictionary of a design: model, gains, controller, poles, margins.

    ``true_linearisation``: also ``true_linearisation`` (A, B, open- and
    closed-loop poles, stability, margins and the plant's phase at 0.1 rad/s
    on the vehicle's numerical Jacobian) and ``plant_phase_deg`` of Eq. (10).
    """
    import numpy as np

    from auv_cosim.linear_model import linear_model

    model = design.model
    ctrl = design.controller()
    out = {
        "kind": "fw_lqg" if fw else "lqg_ltr",
        "params": {name: getattr(design.params, name) for name in design.params.__dataclass_fields__},
        "state": ["w", "q", "theta", "k", "x_f"],
        "A": model.A.tolist(),
        "B": model.B.tolist(),
        "G": model.G.tolist(),
        "C": model.C.tolist(),
        "open_loop_poles": _pairs(np.linalg.eigvals(model.A)),
    }
    if fw:
        out["weights"] = {name: getattr(design.weights, name) for name in design.weights.__dataclass_fields__}
        out["augmented"] = {"n3": design.n3, "n1": design.n1, "A_bar": design.A_bar.tolist(),
                            "B_bar": design.B_bar.tolist(), "G_bar": design.G_bar.tolist(),
                            "C_bar": design.C_bar.tolist()}
        out["K"], out["M"] = design.K_bar.tolist(), design.M_bar.tolist()
    else:
        out["K"], out["M"] = design.K.tolist(), design.M.tolist()
    out["controller"] = {"A": np.asarray(ctrl.A).tolist(), "B": np.asarray(ctrl.B).tolist(),
                         "C": np.asarray(ctrl.C).tolist(), "D": np.asarray(ctrl.D).tolist()}
    poles = design.closed_loop_poles()
    out["closed_loop_poles"] = _pairs(poles)
    out["closed_loop_stable"] = bool(np.all(poles.real < 0.0))
    out["margins"] = _finite_or_none(design.margins().as_dict())
    if design.params.hydro_scale != 1.0:
        # The controller's model differs from the vehicle: how the loop fares on the nominal linear plant.
        params = design.params
        nominal = linear_model(vehicle, params.u0, params.disturbance).as_statespace()
        nominal_poles = design.closed_loop_poles(nominal)
        out["nominal_plant"] = {"closed_loop_poles": _pairs(nominal_poles),
                                "closed_loop_stable": bool(np.all(nominal_poles.real < 0.0)),
                                "margins": _finite_or_none(design.margins(nominal).as_dict())}
    if true_linearisation:
        from auv_cosim.linearisation import PHASE_CHECK_RAD_S, design_on_both_models

        both = design_on_both_models(design, vehicle)
        true = both["true"]
        out["plant_phase_deg"] = {"omega_rad_s": PHASE_CHECK_RAD_S, "eq10": both["eq10"]["plant_phase_deg"],
                                  "true": true["plant_phase_deg"]}
        out["true_linearisation"] = {"A": true["model"].A.tolist(), "B": true["model"].B.tolist(),
                                     "open_loop_poles": _pairs(np.linalg.eigvals(true["model"].A)),
                                     "closed_loop_poles": _pairs(true["poles"]),
                                     "closed_loop_stable": true["stable"],
                                     "margins": _finite_or_none(true["margins"].as_dict())}
    return out


def readable_summary(result: dict) -> str:
    p = result["params"]
    m = result["margins"]
    lines = [
        f"{'FW-LQG' if result['kind'] == 'fw_lqg' else 'LQG/LTR'} design at u0 = {p['u0']:g} m/s: "
        f"R_c = {p['R_c']:g}, R_o = {p['R_o']:g}, A_d = {p['A_d']:g}, G_d = {p['G_d']:g}, "
        f"hydro_scale = {p['hydro_scale']:g}",
    ]
    if "weights" in result:
        w = result["weights"]
        lines.append(f"  F1 = {w['fw_k1']:g} (1 + s/{w['fw_a1']:g}) / (1 + s/{w['fw_b1']:g}), "
                     f"F2 = {w['fw_k2']:g} (1 + s/{w['fw_a2']:g}) / (1 + s/{w['fw_b2']:g})")
    lines.append("  K = [" + ", ".join(f"{v:.5g}" for v in result["K"][0]) + "]  (beta = K x_hat)")
    lines.append("  M = [" + ", ".join(f"{row[0]:.5g}" for row in result["M"]) + "]")
    lines.append(f"  closed-loop poles ({'stable' if result['closed_loop_stable'] else 'UNSTABLE'}):")
    for re, im in result["closed_loop_poles"]:
        lines.append(f"    {re:+.5g} {im:+.5g}j")
    if result["closed_loop_stable"]:
        lines.append(_margin_line("  margins at the plant input", m))
    if "nominal_plant" in result:
        n = result["nominal_plant"]
        lines.append(f"  on the nominal plant (hydro_scale 1): {'stable' if n['closed_loop_stable'] else 'UNSTABLE'}")
        if n["closed_loop_stable"]:
            lines.append(_margin_line("  margins on the nominal plant", n["margins"]))
    if "true_linearisation" in result:
        lines += _side_by_side(result)
    return "\n".join(lines) + "\n"


def _side_by_side(result: dict) -> list[str]:
    """The loop on Eq. (10) and on the true linearisation, one column each."""
    true = result["true_linearisation"]
    phase = result["plant_phase_deg"]
    columns = [("Eq. (10)", result["closed_loop_stable"], result["closed_loop_poles"], result["margins"],
                phase["eq10"]),
               ("true linearisation", true["closed_loop_stable"], true["closed_loop_poles"], true["margins"],
                phase["true"])]

    def f(value, fmt=".4g"):
        return "none" if value is None else format(value, fmt)

    def cells(stable, poles, m):
        worst = max(re for re, _im in poles)
        if not stable:
            return [f"UNSTABLE (max Re {worst:+.4g} 1/s)"] + ["-"] * 4
        up = "none" if m["gain_margin"] is None else f"x{f(m['gain_margin'])} at {f(m['phase_crossover_rad_s'])}"
        down = ("none" if not m["gain_margin_lower"]
                else f"x{f(m['gain_margin_lower'])} at {f(m['phase_crossover_lower_rad_s'])}")
        return [f"stable (max Re {worst:+.4g} 1/s)", up, down,
                f"{f(m['phase_margin_deg'], '.3g')} deg at {f(m['gain_crossover_rad_s'])}",
                f"{f(m['disk_margin'])} (x{f(m['disk_gain_margin'])}, {f(m['disk_phase_margin_deg'], '.3g')} deg)"]

    rows = [f"plant phase at {phase['omega_rad_s']:g} rad/s", "closed loop", "gain margin up (rad/s)",
            "gain margin down (rad/s)", "phase margin (rad/s)", "disk margin alpha"]
    values = [[f"{ph:.1f} deg"] + cells(stable, poles, m) for _n, stable, poles, m, ph in columns]
    width = max(len(r) for r in rows) + 2
    col = max(len(v) for column in values for v in column) + 2
    lines = ["  the same controller on Eq. (10) and on the true linearisation (numerical Jacobian of the vehicle "
             "and altimeter at the trim):",
             "    " + " " * width + "".join(f"{name:<{col}}" for name, *_ in columns)]
    for i, row in enumerate(rows):
        lines.append("    " + f"{row:<{width}}" + "".join(f"{column[i]:<{col}}" for column in values))
    lines.append("  closed-loop poles on the true linearisation:")
    for re, im in true["closed_loop_poles"]:
        lines.append(f"    {re:+.5g} {im:+.5g}j")
    return lines


def _margin_line(prefix: str, m: dict) -> str:
    def f(value, fmt=".4g"):
        return "none" if value is None else format(value, fmt)

    up = ("no upper limit" if m["gain_margin"] is None
          else f"x{f(m['gain_margin'])} (at {f(m['phase_crossover_rad_s'])} rad/s)")
    down = ("no lower limit" if not m["gain_margin_lower"]
            else f"x{f(m['gain_margin_lower'])} (at {f(m['phase_crossover_lower_rad_s'])} rad/s)")
    return (f"{prefix}: gain up to {up}, down to {down}, "
            f"phase {f(m['phase_margin_deg'], '.3g')} deg (at {f(m['gain_crossover_rad_s'])} rad/s), "
            f"disk alpha {f(m['disk_margin'])} (x{f(m['disk_gain_margin'])}, {f(m['disk_phase_margin_deg'], '.3g')} deg)")


def _pairs(values) -> list[list[float]]:
    return [[float(v.real), float(v.imag)] for v in values]


def _finite_or_none(d: dict) -> dict:
    return {k: (None if isinstance(v, float) and not math.isfinite(v) else v) for k, v in d.items()}


def _plot(args, design, params, weights, vehicle) -> None:
    from auv_cosim import design_curves

    if args.family is None:
        omega = design_curves.DEFAULT_OMEGA
        loops, stable = (design_curves.loop_responses([design], vehicle, omega) if args.true_linearisation
                         else (None, None))
        curves = design_curves.DesignCurves("fw_lqg" if args.fw else "lqg_ltr", "R_c", (params.R_c,), omega,
                                            design_curves.magnitude_response(design.controller(), omega)[None, :],
                                            loops, stable)
    else:
        name, _, text = args.family.partition("=")
        try:
            values = [float(v) for v in text.split(",") if v.strip()]
        except ValueError:
            raise UserError(f"--family {args.family!r}: values must be numbers, NAME=V1,V2,...") from None
        if not values:
            raise UserError(f"--family {args.family!r}: give NAME=V1,V2,...")
        if args.fw:
            if name not in design_curves.FW_PARAMETERS:
                raise UserError(f"--family {name!r}: with --fw NAME is one of {', '.join(design_curves.FW_PARAMETERS)}")
            # The family varies corner/ratio of symmetric weights; the other one is taken from F1.
            corner, ratio = weights.fw_b1, weights.fw_a1 / weights.fw_b1
            curves = design_curves.fw_lqg_curves(name, values, corner, ratio, params, vehicle,
                                                 true_linearisation=args.true_linearisation)
        else:
            if name not in design_curves.LQG_PARAMETERS:
                raise UserError(f"--family {name!r}: NAME is one of {', '.join(design_curves.LQG_PARAMETERS)}")
            curves = design_curves.lqg_ltr_curves(name, values, params, vehicle,
                                                  true_linearisation=args.true_linearisation)
    if args.plot.parent and not args.plot.parent.exists():
        raise UserError(f"--plot {args.plot}: directory {args.plot.parent} does not exist")
    design_curves.plot_curves(curves, args.plot)


def _write_atomic(path: Path, text: str) -> None:
    directory = path.parent if str(path.parent) else Path(".")
    if not directory.exists():
        raise UserError(f"--output {path}: directory {directory} does not exist")
    if path.is_dir():
        raise UserError(f"--output {path}: is a directory; give a file name")
    if path.exists() and not path.is_file():
        raise UserError(f"--output {path}: exists and is not a regular file")

    def write(tmp):
        with open(tmp, "w") as fh:
            fh.write(text)

    try:
        write_atomically(path, write)
    except OSError as exc:
        raise UserError(f"--output {path}: cannot write it: {exc.strerror or exc}") from None
