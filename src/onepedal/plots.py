"""Figures of the paper reproduced with matplotlib (Figs 8-13), FCTS and FC on the same axes."""
from __future__ import annotations

from pathlib import Path
from typing import Mapping

import numpy as np

__all__ = ["fig_maneuver", "fig_tracking", "fig_inputs", "fig_sensitivity", "STYLE"]

STYLE = {"fcts": dict(color="#1f77b4", lw=1.4, label="FCTS"),
         "fc": dict(color="#d62728", lw=1.1, ls="--", label="FC")}
KMH = 3.6


def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    plt.rcParams.update({"font.size": 9, "axes.grid": True, "grid.alpha": 0.3, "figure.dpi": 110,
                         "savefig.dpi": 150, "axes.titlesize": 9, "legend.fontsize": 8})
    return plt


def _save(fig, path: Path) -> Path:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, bbox_inches="tight")
    import matplotlib.pyplot as plt

    plt.close(fig)
    return path


def fig_maneuver(runs: Mapping[str, "object"], path: Path, title: str) -> Path:
    """Maneuver definition (Fig. 8 / Fig. 11): reference acceleration, road slope, aero disturbance."""
    plt = _plt()
    tr = runs["fcts"].trace
    t = tr["t"]
    fig, ax = plt.subplots(3, 1, figsize=(6.4, 6.2), sharex=True)
    ax[0].plot(t, tr["a_ref"], color="k", lw=1.3)
    ax[0].set_ylabel("a_ref [m/s$^2$]")
    ax[0].set_title("(a) reference acceleration")
    ax[1].plot(t, np.degrees(tr["grade"]), color="k", lw=1.3)
    ax[1].set_ylabel("slope [deg]")
    ax[1].set_title("(b) road slope")
    for k, r in runs.items():
        ax[2].plot(r.trace["t"], r.trace["Fa"], **STYLE[k])
    ax2 = ax[2].twinx()
    ax2.plot(t, tr["aero_factor"], color="0.5", lw=0.9, ls=":")
    ax2.set_ylabel("aero factor [-] (dotted)", color="0.4")
    ax2.grid(False)
    ax[2].set_ylabel("aero force F_a [N]")
    ax[2].set_title("(c) aerodynamic force disturbance")
    ax[2].legend(loc="upper left")
    ax[2].set_xlabel("time [s]")
    fig.suptitle(title)
    return _save(fig, path)


def fig_tracking(runs: Mapping[str, "object"], mode: str, path: Path, title: str, band: float | None = None) -> Path:
    """Tracking (Fig. 9 / Fig. 12): reference vs actual, and the tracking error (with the +-``band``
    lines that count the error's sign changes, when given)."""
    plt = _plt()
    fig, ax = plt.subplots(2, 1, figsize=(6.4, 5.0), sharex=True)
    ref = runs["fcts"].trace
    if mode == "speed":
        ax[0].plot(ref["t"], ref["v_ref"] * KMH, color="k", lw=1.0, label="reference")
        for k, r in runs.items():
            ax[0].plot(r.trace["t"], r.trace["v"] * KMH, **STYLE[k])
            ax[1].plot(r.trace["t"], r.trace["error"] * KMH, **STYLE[k])
        ax[0].set_ylabel("speed [km/h]")
        ax[1].set_ylabel("speed error v - v_r [km/h]")
        ax[0].set_title("(a) speed")
        ax[1].set_title("(b) speed tracking error")
    else:
        ax[0].plot(ref["t"], ref["x_ref"], color="k", lw=1.0, label="reference")
        for k, r in runs.items():
            ax[0].plot(r.trace["t"], r.trace["x"], **STYLE[k])
            ax[1].plot(r.trace["t"], r.trace["error"], **STYLE[k])
        ax[0].set_ylabel("position [m]")
        if band is not None:
            for sgn in (1, -1):
                ax[1].axhline(sgn * band, color="0.4", lw=0.7, ls=":",
                              label=f"$\\pm${band:g} m (sign-change threshold)" if sgn > 0 else None)
            ax[1].legend(loc="lower left")
        ax[1].set_ylabel("position error x - x_r [m]")
        ax[0].set_title("(a) position")
        ax[1].set_title("(b) position tracking error")
    ax[0].legend()
    ax[1].set_xlabel("time [s]")
    fig.suptitle(title)
    return _save(fig, path)


def fig_inputs(runs: Mapping[str, "object"], path: Path, title: str, mu_usable: float, mu_max: float,
               torque_limits: tuple[float, float]) -> Path:
    """Control inputs (Fig. 10 / Fig. 13): hub torque, front tire force with F_max, front friction."""
    plt = _plt()
    fig, ax = plt.subplots(3, 1, figsize=(6.4, 7.0), sharex=True)
    for k, r in runs.items():
        tr = r.trace
        ax[0].plot(tr["t"], tr["torque"], **STYLE[k])
        ax[1].plot(tr["t"], tr["Fx_f"], **STYLE[k])
        ax[2].plot(tr["t"], tr["mu_f"], **STYLE[k])
    f = runs["fcts"].trace
    for lim in torque_limits:
        ax[0].axhline(lim, color="0.4", lw=0.8, ls=":")
    ax[1].plot(f["t"], f["Fx_max"], color="g", lw=0.9, ls="-.", label="$\\pm$F_max = $\\mu_u$F_zf")
    ax[1].plot(f["t"], -f["Fx_max"], color="g", lw=0.9, ls="-.")
    for s in (1, -1):
        ax[2].axhline(s * mu_usable, color="g", lw=0.9, ls="-.", label=f"$\\pm${mu_usable:g} (usable)" if s > 0 else None)
        ax[2].axhline(s * mu_max, color="0.3", lw=0.9, ls=":", label=f"$\\pm${mu_max:g} (peak D)" if s > 0 else None)
    ax[0].set_ylabel("torque T_f [N m]")
    ax[1].set_ylabel("front force F_xf [N]")
    ax[2].set_ylabel("front friction $\\mu_f$ [-]")
    ax[0].set_title("(a) torque at the front hub (dotted: actuator limits)")
    ax[1].set_title("(b) front longitudinal tire force")
    ax[2].set_title("(c) front tire-road friction coefficient")
    ax[0].legend(loc="upper right")
    ax[1].legend(loc="upper right")
    ax[2].legend(loc="upper right", ncol=2)
    ax[2].set_xlabel("time [s]")
    fig.suptitle(title)
    return _save(fig, path)


def fig_sensitivity(rows: list[dict], columns: list[str], path: Path, title: str) -> Path:
    """Heat map of the one-at-a-time sensitivity (percent change of each metric)."""
    plt = _plt()
    data = np.array([[r["effects"].get(c, np.nan) for c in columns] for r in rows])
    fig, ax = plt.subplots(figsize=(1.0 + 0.75 * len(columns), 0.9 + 0.42 * len(rows)))
    vmax = np.nanmax(np.abs(data)) if np.isfinite(data).any() else 1.0
    im = ax.imshow(data, cmap="RdBu_r", vmin=-vmax, vmax=vmax, aspect="auto")
    ax.set_xticks(range(len(columns)), columns, rotation=45, ha="right")
    ax.set_yticks(range(len(rows)), [r["label"] for r in rows])
    for i in range(data.shape[0]):
        for j in range(data.shape[1]):
            if np.isfinite(data[i, j]):
                ax.text(j, i, f"{data[i, j]:+.0f}", ha="center", va="center", fontsize=7)
    ax.grid(False)
    fig.colorbar(im, ax=ax, label="change from low to high end of the range [%]")
    ax.set_title(title)
    return _save(fig, path)
