"""The paper's eight charts of one run (Figs. 7-33 layout), drawn with matplotlib's Agg backend.

(a) vehicle path over the floor, (b) altitude deviation y - y_d,
(c) w and w_hat, (d) q and q_hat, (e) theta and theta_hat, (f) k and k_hat
(k is the altitude deviation state of Eq. 11), (g) f and f_hat, (h) beta.
"""

from __future__ import annotations

import os

from auv_cosim.atomic import write_atomically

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
    ("(h) wing angle", "beta [rad]", [("beta", "beta", "-")]),
)


def check_plot_path(path: str) -> str:
    """The file format of ``path`` from its extension, or a :class:`UserError`."""
    ext = os.path.splitext(path)[1].lower().lstrip(".")
    if ext not in FORMATS:
        raise UserError(f"--plot {path}: unknown image format {ext!r}; use one of {', '.join('.' + f for f in FORMATS)}")
    return ext


def plot_run(results: dict, path: str, title: str = "") -> str:
    """Draw the eight charts of ``results`` (columns of :data:`orchestrator.master.COLUMNS`) to ``path``.

    Written atomically (temp file in the same directory, then ``os.replace``).
    """
    import matplotlib

    matplotlib.use("Agg")
    from matplotlib.figure import Figure

    fmt = check_plot_path(path)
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
                ax.plot(t, results[column], style, lw=1.0, label=label)
        ax.set(title=chart_title, xlabel="t [s]", ylabel=ylabel)
        if len(series) > 1:
            ax.legend(loc="best", fontsize=8)
    for ax in axes:
        ax.grid(True, lw=0.3)
    if title:
        fig.suptitle(title)
    try:
        write_atomically(path, lambda tmp: fig.savefig(tmp, format=fmt, dpi=110))
    except OSError as exc:
        raise UserError(f"cannot write the plot {path}: {exc.strerror or exc}") from None
    return path
