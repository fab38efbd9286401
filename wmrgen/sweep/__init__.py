"""Parameter studies: many hybrid runs over a design, summaries to Parquet, on this
machine or on a Dask cluster.  See wmrgen/sweep/README.md.

>>> from wmrgen.sweep import Sweep, Uniform, run
>>> sw = Sweep("paper", torque={"law": "sinusoid", "amplitude": 4.0}, t_end=10.0,
...            random={"mu": Uniform(0.05, 0.3)}, samples=1000, seed=1)
>>> res = run(sw, "mu_study")                 # local processes, every core
>>> res = run(sw, "mu_study", client=client)  # the same on a dask.distributed cluster
>>> df = res.summary().to_pandas()            # or pandas.read_parquet("mu_study/summary.parquet")

Names are imported on first use: ``import wmrgen.sweep`` loads neither pyarrow nor dask.
"""

from __future__ import annotations

import importlib
from typing import Any

_EXPORTS = {
    "Sweep": "design",
    "Uniform": "distributions", "LogUniform": "distributions", "Normal": "distributions", "Choice": "distributions",
    "LAW_FIELDS": "laws",
    "ChunkInput": "chunk", "ChunkOutput": "chunk", "STATUS": "chunk", "ContractError": "chunk",
    "simulate_chunk": "worker",
    "run": "runner", "chunk_size_for": "runner", "SweepError": "runner",
    "SweepResult": "store", "read": "store", "SweepRepairWarning": "store",
    "slip_map": "slipmap", "critical_mu_curve": "slipmap",
}

__all__ = sorted(_EXPORTS)


def __getattr__(name: str) -> Any:
    module = _EXPORTS.get(name)
    if module is None:
        raise AttributeError(f"module 'wmrgen.sweep' has no attribute {name!r}")  # a module __getattr__'s protocol
    value = getattr(importlib.import_module(f".{module}", __name__), name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted(list(globals()) + __all__)
