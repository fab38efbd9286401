"""Figures of a run (matplotlib, optional): the x-y path and the slip velocities like
the paper's Figs. 3-8, plus the mode timeline and the friction demand against its limit."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from .errors import WmrgenError
from .results import Results

MODE_ORDER = ("noslip", "slip_r", "slip_l", "slip")
MODE_COLORS = {"noslip": "tab:green", "slip_r": "tab:orange", "slip_l": "tab:purple", "slip": "tab:red"}


def _pyplot():
    try:
        # (no matplotlib.use(): the default picks Agg on a headless machine and keeps a
        # notebook's inline backend)
        import matplotlib.pyplot as plt
    except ImportError:
        raise WmrgenError("plots need matplotlib: pip install 'wmrgen[plot]'") from None
    return plt


def plot_results(res: Results, path: str | Path | None = None, title: str | None = None):
    """A 2x2 figure: path, slip velocities, mode timeline, friction demand / limit."""
    plt = _pyplot()
    fig, ax = plt.subplots(2, 2, figsize=(11, 7.5), constrained_layout=True)
    a = ax[0, 0]
    for m in MODE_ORDER:
        sel = res.mode == m
        if sel.any():
            a.plot(np.where(sel, res.x[:, 0], np.nan), np.where(sel, res.x[:, 1], np.nan), ".", ms=2,
                   color=MODE_COLORS[m], label=m)
    a.plot(res.x[:, 0], res.x[:, 1], "-", lw=0.6, color="k", alpha=0.4)
    a.set_xlabel("x_c [m]")
    a.set_ylabel("y_c [m]")
    a.set_title("path of C (x-y)")
    a.axis("equal")
    a.legend(loc="best", fontsize=8)
    a = ax[0, 1]
    for k, lab in enumerate((r"$\dot\delta_r$", r"$\dot\delta_l$", r"$\dot\zeta$")):
        a.plot(res.t, res.slip_velocities[:, k], label=lab)
    a.set_xlabel("t [s]")
    a.set_ylabel("slip velocity [m/s]")
    a.set_title("slip velocities (eqs. 19-21)")
    a.legend(loc="best", fontsize=8)
    a = ax[1, 0]
    idx = np.array([MODE_ORDER.index(m) for m in res.mode])
    a.step(res.t, idx, where="post", color="k")
    a.set_yticks(range(len(MODE_ORDER)), MODE_ORDER)
    a.set_xlabel("t [s]")
    a.set_title(f"contact mode ({len(res.switches)} switches)")
    for s in res.switches:
        a.axvline(s.time, color="tab:red", lw=0.5, alpha=0.5)
    a = ax[1, 1]
    dem, lim = res.friction_demand, res.friction_limit
    for k, (lab, c) in enumerate((("right", "tab:blue"), ("left", "tab:orange"))):
        a.plot(res.t, dem[:, k], color=c, label=f"demand {lab}")
        a.plot(res.t, lim[:, k], "--", color=c, label=f"limit mu N {lab}")
    a.set_xlabel("t [s]")
    a.set_ylabel("friction force [N]")
    a.set_title("friction demand against its limit (per wheel)")
    a.legend(loc="best", fontsize=7)
    fig.suptitle(title or res.description, fontsize=10)
    if path is not None:
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        fig.savefig(path, dpi=110, metadata={"Software": None})
        plt.close(fig)
    return fig
