"""The paper's eight charts of one run (Figs. 7-33 layout), drawn with matplotlib's Agg backend.

(a) vehicle path over the floor, (b) altitude deviation y - y_d,
(c) w and w_hat, (d) q and q_hat, (e) theta and theta_hat, (f) k and k_hat
(k is the altitude deviation state of Eq. 11), (g) f and f_hat, (h) beta.

Units are SI as in the CSV, except the wing angle beta, drawn in degrees (as
the report's tables give it), with its limit +-beta_max; chart (b) draws the
convergence band +-band of :func:`auv_cosim.metrics.convergence_time`.
"""

from __future__ import annotations

import os

from auv_cosim.atomic import write_atomically
from auv_cosim.metrics import DEFAULT_BAND

from .errors import UserError

FORMATS = ("png", "pdf", "svg")

#: (title, y label, [(column, label, style)]) of charts (b)-(h); (a) is the path.
TIME_CHARTS = (
    ("(b) altitude deviation", "y - y_d [m]", [("altitude_error", "true", "-"), ("altitude_deviation", "measured", ":")]),
    ("(c) heave speed", "w [m/s]", [("w", "w", "-"), ("w_hat", "w_hat", "--")]),
    ("(d) pitch rate", "q [rad/s]", [("q", "q", "-"), ("q_hat", "q_hat", "--")]),
    ("(e) relative pitch", "theta [rad]", [("theta", "theta", "-"), ("theta_hat", "theta_hat", "--")]),
    ("(f) altitude deviation state", "k [m]", [("altitude_error", "k", "-"), ("k_hat", "k_hat", "--")]),
    ("(g) disturbance", "f [rad/s]", [("f", "f", "-"), ("f_hat", "f_hat", "--")]),
    ("(h) wing angle", "beta [deg]", [("beta", "beta", "-")]),
)
#: Columns drawn in degrees (the CSV and the results hold radians).
DEGREE_COLUMNS = frozenset({"beta"})



def check_plot_path(path: str) -> str:
    """The file format of ``path`` from its extension, or a :class:`UserError`."""
    ext = os.path.splitext(path)[1].lower().lstrip(".")
    if ext not in FORMATS:
        raise UserError(f"--plot {path}: unknown image format {ext!r}; use one of {', '.join('.' + f for f in FORMATS)}")
    return ext


def plot_run(results: dict, path: str, title: str = "", beta_max: float | None = None,
             band: float | None = DEFAULT_BAND) -> str:
    """Draw the eight charts of ``results`` (columns of :data:`orchestrator.master.COLUMNS`) to ``path``.

    The charts of :func:`run_figure` (the same parameters), written atomically (temp file in the same
    directory, then ``os.replace``); returns ``path``.
    """
    fmt = check_plot_path(path)
    fig = run_figure(results, title, beta_max, band)
    try:
        write_atomically(path, lambda tmp: fig.savefig(tmp, format=fmt, dpi=110))
    except OSError as exc:
        raise UserError(f"cannot write the plot {path}: {exc.strerror or exc}") from None
    return path


def run_figure(results: dict, title: str = "", beta_max: float | None = None, band: float | None = DEFAULT_BAND):
    """The eight charts of ``results`` as a matplotlib ``Figure`` (no pyplot: a notebook shows it inline).

    Parameters
    ----------
    results : dict
        ``{"time": array, column: array}`` (:data:`orchestrator.master.COLUMNS`).
    title : str
        The figure's title (the scenario's name and caption).
    beta_max : float, optional
        rad: dashed lines at +-beta_max on chart (h) (the controller's saturation).
    band : float, optional
        m: dotted lines at +-band on chart (b), the convergence band of the metrics (None: none).
    """
    import math

    import numpy as np
    from matplotlib.figure import Figure

    t = results["time"]
    fig = Figure(figsize=(12, 13), layout="constrained")
    axes = fig.subplots(4, 2).ravel()
    ax = axes[0]
    ax.plot(results["x_c"], results["floor_z"], "k-", lw=1.5, label="floor")
    ax.plot(results["x_c"], results["z_c"], "b-", lw=1.0, label="vehicle")
    ax.invert_yaxis()  # z is depth, positive down
    ax.set(title="(a) vehicle path over the floor", xlabel="x [m]", ylabel="z [m] (down)")
    ax.legend(loc="best", fontsize=8)
    for ax, (chart_title, ylabel, series) in zip(axes[1:], TIME_CHARTS):
        for column, label, style in series:
            if column in results:
                values = np.degrees(results[column]) if column in DEGREE_COLUMNS else results[column]
                ax.plot(t, values, style, lw=1.0, label=label)
        if chart_title.startswith("(b)") and band:
            for sign in (1.0, -1.0):
                ax.axhline(sign * band, color="0.4", ls=":", lw=0.8,
                           label=f"convergence band ±{band:g} m" if sign > 0 else None)
        if chart_title.startswith("(h)") and beta_max is not None and math.isfinite(beta_max):
            for sign in (1.0, -1.0):
                ax.axhline(sign * math.degrees(beta_max), color="r", ls="--", lw=0.8,
                           label=f"limit ±{math.degrees(beta_max):.3g} deg" if sign > 0 else None)
        ax.set(title=chart_title, xlabel="t [s]", ylabel=ylabel)
        if len(ax.get_legend_handles_labels()[0]) > 1:
            ax.legend(loc="best", fontsize=8)
    for ax in axes:
        ax.grid(True, lw=0.3)
    if title:
        fig.suptitle(title)
    return fig
