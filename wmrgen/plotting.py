"""Figures of a run (matplotlib, optional).

``plot_results`` draws the x-y path with the heading and the slip velocities like
the paper's Figs. 3-8, plus the heading, the body speeds, the wheel rates, the
torques, the friction used per wheel, the normal loads and the contact mode over
time.  The title names the model, the case and every override (the run's
description)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from .base.errors import InputError, WmrgenError
from .results import Results

MODE_COLORS = {"noslip": "tab:green", "slip_r": "tab:orange", "slip_l": "tab:purple", "slip": "tab:red"}


def _pyplot():
    try:
        # (no matplotlib.use(): the default picks Agg on a headless machine and keeps a
        # notebook's inline backend)
        import matplotlib.pyplot as plt
    except ImportError:
        raise WmrgenError("plots need matplotlib: pip install 'wmrgen[plot]'") from None
    return plt


def check_figure_path(path: str | Path, option: str = "--plot") -> Path:
    """Refuse, before any work, a figure path matplotlib cannot write: a missing folder,
    a folder in its place, or a file type it does not know."""
    plt = _pyplot()
    path = Path(path)
    kinds = plt.figure().canvas.get_supported_filetypes()
    plt.close("all")
    ext = path.suffix.lower().lstrip(".")
    if ext not in kinds:
        raise InputError(f"{option} {path}: matplotlib cannot write .{ext or '(no extension)'} files; use one of "
                         f"{', '.join('.' + k for k in sorted(kinds))}")
    return check_output_path(path, option)


def check_output_path(path: str | Path, option: str) -> Path:
    path = Path(path)
    if path.is_dir():
        raise InputError(f"{option} {path}: is a folder, not a file")
    parent = path.parent if str(path.parent) else Path(".")
    if not parent.is_dir():
        raise InputError(f"{option} {path}: the folder {parent} does not exist")
    import os
    if not os.access(parent, os.W_OK):
        raise InputError(f"{option} {path}: the folder {parent} is not writable")
    return path


def _slip_tex(label: str) -> str:
    """delta_r_dot -> $\\dot\\delta_{r}$, zeta_front_dot -> $\\dot\\zeta_{front}$, zeta_dot -> $\\dot\\zeta$."""
    base = label[:-len("_dot")] if label.endswith("_dot") else label
    name, _, sub = base.partition("_")
    if name not in ("delta", "zeta"):
        return label
    return rf"$\dot\{name}_{{{sub}}}$" if sub else rf"$\dot\{name}$"


def _modes(res: Results) -> list[str]:
    known = [m for m in MODE_COLORS if m in set(res.mode)]
    return known + sorted(set(res.mode) - set(known))


def plot_results(res: Results, path: str | Path | None = None, title: str | None = None):
    """A 3x3 figure of a run; saved to `path` when given (the figure is returned)."""
    plt = _pyplot()
    fig, ax = plt.subplots(3, 3, figsize=(15, 10.5), constrained_layout=True)
    t, x = res.t, res.x
    modes = _modes(res)
    colors = {m: MODE_COLORS.get(m, f"C{k}") for k, m in enumerate(modes)}

    a = ax[0, 0]
    a.plot(x[:, 0], x[:, 1], "-", lw=0.6, color="k", alpha=0.4)
    for m in modes:
        sel = res.mode == m
        a.plot(np.where(sel, x[:, 0], np.nan), np.where(sel, x[:, 1], np.nan), ".", ms=2, color=colors[m], label=m)
    k = np.linspace(0, len(t) - 1, 12).astype(int)
    span = max(np.ptp(x[:, 0]), np.ptp(x[:, 1]), 1e-3)
    a.quiver(x[k, 0], x[k, 1], np.cos(x[k, 2]), np.sin(x[k, 2]), angles="xy", scale_units="xy",
             scale=12 / span, width=0.004, color="tab:blue", label="heading")
    a.set(xlabel="x_c [m]", ylabel="y_c [m]", title="path of C with heading")
    a.axis("equal")
    a.legend(loc="best", fontsize=7)

    a = ax[0, 1]
    a.plot(t, np.degrees(x[:, 2]), color="k")
    a.set(xlabel="t [s]", ylabel="heading phi [deg]", title="heading")

    # every column by its label (any wheel list: the model's manifest names them)
    col = {name: k for k, name in enumerate(res.state_labels)}
    wheels = [n[len("thetadot_"):] for n in res.state_labels if n.startswith("thetadot_")]
    labels = res.labels

    a = ax[0, 2]
    c, s = np.cos(x[:, 2]), np.sin(x[:, 2])
    xd, yd = x[:, col["xdot_c"]], x[:, col["ydot_c"]]
    a.plot(t, c * xd + s * yd, label="v_lon [m/s]")
    a.plot(t, -s * xd + c * yd, label="v_lat [m/s]")
    a.plot(t, x[:, col["phidot"]], label="phidot [rad/s]")
    a.set(xlabel="t [s]", title="body speeds")
    a.legend(loc="best", fontsize=7)

    a = ax[1, 0]
    for w in wheels:
        a.plot(t, x[:, col[f"thetadot_{w}"]], label=f"thetadot_{w}")
    a.set(xlabel="t [s]", ylabel="[rad/s]", title="wheel rates")
    a.legend(loc="best", fontsize=7)

    a = ax[1, 1]
    u = res.data["u"]
    inputs = list(labels.get("u", ()))
    for j in range(u.shape[1]):
        a.plot(t, u[:, j], label=inputs[j] if j < len(inputs) else f"u[{j}]")
    volts = bool(inputs) and all(n.startswith("V_") for n in inputs)
    a.set(xlabel="t [s]", ylabel="[V]" if volts else "[N m]", title="motor voltages" if volts else "wheel torques")
    a.legend(loc="best", fontsize=7)

    a = ax[1, 2]
    dem, lim = res.friction_demand, res.friction_limit
    with np.errstate(divide="ignore", invalid="ignore"):
        for j, w in enumerate(wheels):
            a.plot(t, np.where(lim[:, j] > 0, dem[:, j] / lim[:, j], np.nan), label=w)
    a.axhline(1.0, color="k", lw=0.8, ls="--")
    a.set(xlabel="t [s]", ylabel="|F| / (mu N)", title="friction used per wheel (1: the limit)")
    a.legend(loc="best", fontsize=7)

    a = ax[2, 0]
    for j, lab in enumerate(labels["slip_velocity"]):
        a.plot(t, res.slip_velocities[:, j], label=_slip_tex(lab))
    a.set(xlabel="t [s]", ylabel="[m/s]", title="slip velocities (eqs. 19-21)")
    a.legend(loc="best", fontsize=7)

    a = ax[2, 1]
    N = res.data["normal_load"]
    for j, lab in enumerate(labels["normal_load"]):
        a.plot(t, N[:, j], label=lab)
    a.set(xlabel="t [s]", ylabel="[N]", title="normal loads")
    a.legend(loc="best", fontsize=7)

    a = ax[2, 2]
    idx = np.array([modes.index(m) for m in res.mode])
    a.step(t, idx, where="post", color="k")
    a.set_yticks(range(len(modes)), modes)
    a.set(xlabel="t [s]", title=f"contact mode ({len(res.switches)} switches)")
    for sw in res.switches:
        a.axvline(sw.time, color="tab:red", lw=0.5, alpha=0.5)

    fig.suptitle(title or res.description, fontsize=10)
    if path is not None:
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        fig.savefig(path, dpi=100, metadata={"Software": None} if path.suffix.lower() == ".png" else None)
        plt.close(fig)
    return fig
