"""The slip map: where a sweep slips, over two of its axes, and the critical-mu curve.

Each run is a cell (a grid sweep) or a dot (random axes) at (x, y), coloured by the time
its first wheel starts to slide; runs that never slide are grey, failed or crashed runs
are red crosses.  With friction (``mu``) on the x axis the critical-mu curve is drawn:
for every y value, the smallest friction coefficient at which the motion still rolls,
from the runs that rolled (their ``critical_mu``: rolling motion and its forces do not
depend on mu, so one rolling run gives the threshold exactly).
"""

from __future__ import annotations

import io
import json
from pathlib import Path

import numpy as np

from ..base.errors import InputError
from .chunk import column_name


def _table(source):
    from .store import SweepResult
    if isinstance(source, (str, Path)):
        source = SweepResult(source)
    if isinstance(source, SweepResult):
        return source.summary(), source.identity.get("spec", {})
    if hasattr(source, "column_names"):  # a pyarrow Table
        meta = (source.schema.metadata or {}).get(b"wmrgen.sweep")
        return source, json.loads(meta) if meta else {}
    raise InputError(f"slip_map takes a sweep folder, a SweepResult or its summary table, got {type(source).__name__}")


def _axes(spec: dict, table) -> list[str]:
    names = [n for n, _ in spec.get("grid", [])] + [n for n, _ in spec.get("random", [])]
    return [column_name(n) for n in names if column_name(n) in table.column_names]


def critical_mu_curve(source, y: str | None = None, x: str = "mu") -> dict[str, np.ndarray]:
    """Per value of y: the critical friction coefficient (median of the rolling runs'
    critical_mu; their spread is max - min), and the bracket the runs themselves give:
    the largest x that slipped and the smallest x that rolled."""
    table, spec = _table(source)
    y = column_name(y) if y else next((a for a in _axes(spec, table) if a != column_name(x)), None)
    if y is None or y not in table.column_names:
        raise InputError(f"critical_mu_curve: no axis {y!r} in the summary; axes: {', '.join(_axes(spec, table))}")
    xs = table.column(column_name(x)).to_numpy(zero_copy_only=False).astype(float) \
        if column_name(x) in table.column_names else None
    ys = table.column(y).to_numpy(zero_copy_only=False).astype(float)
    crit = table.column("critical_mu").to_numpy(zero_copy_only=False).astype(float)
    slipped = np.asarray(table.column("slipped").to_pylist(), bool)
    ok = np.isin(np.asarray(table.column("status").to_pylist(), object), ["completed"])
    values = np.unique(ys)
    if len(values) > 200:  # a random y: one point per rolling run
        sel = np.isfinite(crit) & ok
        order = np.argsort(ys[sel])
        return {"y": ys[sel][order], "critical_mu": crit[sel][order], "spread": np.zeros(sel.sum()),
                "max_slipped": np.full(sel.sum(), np.nan), "min_rolled": np.full(sel.sum(), np.nan)}
    out = {k: np.full(len(values), np.nan) for k in ("critical_mu", "spread", "max_slipped", "min_rolled")}
    for k, v in enumerate(values):
        at = (ys == v) & ok
        c = crit[at & np.isfinite(crit)]
        if len(c):
            out["critical_mu"][k] = float(np.median(c))
            out["spread"][k] = float(c.max() - c.min())
        if xs is not None:
            if np.any(at & slipped):
                out["max_slipped"][k] = float(xs[at & slipped].max())
            if np.any(at & ~slipped):
                out["min_rolled"][k] = float(xs[at & ~slipped].min())
    return {"y": values, **out}


def slip_map(source, x: str | None = None, y: str | None = None, path: str | Path | None = None, ax=None,
             title: str | None = None):
    """Draw the slip map of a sweep (folder, SweepResult or summary table) over axes x and
    y (default: mu, if swept, and the first other axis).  Writes ``path`` if given (the
    file type from its suffix); returns the matplotlib Figure."""
    plt = _pyplot()
    from matplotlib.colors import ListedColormap
    from matplotlib.patches import Patch
    if path is not None:
        check_figure(path)
    table, spec = _table(source)
    axes = _axes(spec, table)
    if len(axes) < 2 and (x is None or y is None):
        raise InputError(f"a slip map needs two swept axes; this sweep has {', '.join(axes) or 'none'}")
    x = column_name(x) if x else ("mu" if "mu" in axes else axes[0])
    y = column_name(y) if y else next(a for a in axes if a != x)
    for name in (x, y):
        if name not in table.column_names:
            raise InputError(f"slip map: no axis {name!r} in the summary; axes: {', '.join(axes)}")
    xs = table.column(x).to_numpy(zero_copy_only=False).astype(float)
    ys = table.column(y).to_numpy(zero_copy_only=False).astype(float)
    onset = table.column("slip_onset").to_numpy(zero_copy_only=False).astype(float)
    status = np.asarray(table.column("status").to_pylist(), object)
    bad = np.isin(status, ["failed", "crashed"])
    slid = np.isfinite(onset) & ~bad
    rolled = ~np.isfinite(onset) & ~bad
    t_max = float(onset[slid].max()) if slid.any() else 1.0

    fig = ax.figure if ax is not None else plt.figure(figsize=(7.5, 5.2))
    ax = ax or fig.add_subplot(1, 1, 1)
    cmap = plt.get_cmap("viridis")
    norm = plt.Normalize(0.0, t_max if np.isfinite(t_max) and t_max > 0 else 1.0)
    ux, uy = np.unique(xs), np.unique(ys)
    on_grid = len(ux) * len(uy) == len(xs) and len(set(zip(xs.tolist(), ys.tolist()))) == len(xs) and len(xs) > 1
    grey_c = "0.85" if on_grid and len(ux) > 1 and len(uy) > 1 else "0.72"
    if on_grid and len(ux) > 1 and len(uy) > 1:
        ix, iy = np.searchsorted(ux, xs), np.searchsorted(uy, ys)
        img = np.full((len(uy), len(ux)), np.nan)
        img[iy, ix] = np.where(slid, onset, np.nan)
        grey = np.full((len(uy), len(ux)), np.nan)
        grey[iy, ix] = np.where(rolled, 1.0, np.nan)
        ex, ey = _edges(ux), _edges(uy)
        ax.pcolormesh(ex, ey, grey, cmap=ListedColormap(["0.85"]), shading="flat")
        mesh = ax.pcolormesh(ex, ey, img, cmap=cmap, norm=norm, shading="flat")
    else:
        ax.scatter(xs[rolled], ys[rolled], s=14, c=grey_c, label="no slip", linewidths=0)
        mesh = ax.scatter(xs[slid], ys[slid], s=14, c=onset[slid], cmap=cmap, norm=norm, linewidths=0)
    if bad.any():
        ax.scatter(xs[bad], ys[bad], marker="x", c="tab:red", s=30, label=f"failed / crashed ({int(bad.sum())})")
    fig.colorbar(mesh, ax=ax, label="slip onset [s]")
    if x == "mu":
        curve = critical_mu_curve(table, y=y, x=x)
        sel = np.isfinite(curve["critical_mu"])
        if sel.any():
            ax.plot(curve["critical_mu"][sel], curve["y"][sel], "-", color="tab:red", lw=1.8,
                    label="critical $\\mu$ (from rolling runs)")
        else:  # no exact threshold in the record: the boundary between the runs
            mid = 0.5 * (curve["max_slipped"] + curve["min_rolled"])
            sel = np.isfinite(mid)
            if sel.any():
                ax.plot(mid[sel], curve["y"][sel], "--", color="tab:red", lw=1.5,
                        label="slip boundary (between runs)")
    handles = [Patch(color=grey_c, label="no slip")]
    handles += [h for h in ax.get_legend_handles_labels()[0] if h.get_label() != "no slip"]
    ax.legend(handles=handles, loc="lower right", fontsize=8, framealpha=0.9)
    ax.set_xlabel(_label(x, spec))
    ax.set_ylabel(_label(y, spec))
    n_slip = int(slid.sum())
    ax.set_title(title or f"slip map: {n_slip} of {table.num_rows} runs slip", fontsize=10)
    fig.tight_layout()
    if path is not None:
        from ..base.owned import write_atomic
        buf = io.BytesIO()
        fmt = Path(path).suffix.lstrip(".").lower()
        fig.savefig(buf, format=fmt, dpi=120, metadata={"Software": None} if fmt == "png" else None)
        write_atomic(Path(path), buf.getvalue())
    return fig


def _pyplot():
    try:
        import matplotlib.pyplot as plt
    except ImportError:
        raise InputError("the slip map needs matplotlib: pip install 'wmrgen[plot]'") from None
    return plt


def check_figure(path, option: str = "--slip-map") -> Path:
    """Refuse, before any work, a figure path matplotlib cannot write (type, folder)."""
    from ..plotting import check_figure_path
    return check_figure_path(path, option)


def _edges(v: np.ndarray) -> np.ndarray:
    if len(v) == 1:
        return np.array([v[0] - 0.5, v[0] + 0.5])
    mid = 0.5 * (v[1:] + v[:-1])
    return np.concatenate([[v[0] - (mid[0] - v[0])], mid, [v[-1] + (v[-1] - mid[-1])]])


LABELS = {"mu": "friction coefficient $\\mu$", "torque_amplitude": "torque amplitude [N m]",
          "t_end": "simulated time [s]", "x0_speed": "initial speed [m/s]", "m_p": "platform mass $m_p$ [kg]"}


def _label(col: str, spec: dict) -> str:
    return LABELS.get(col, col)
