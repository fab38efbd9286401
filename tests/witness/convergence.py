"""Convergence table of the MuJoCo witness as the contact is made stiff.

    python tests/witness/convergence.py            # ~1.5 min on 2 cores
    python tests/witness/convergence.py --quick    # skips timeconst 0.0005

Case III torques (T_r = 3, T_l = 5 N m) from rest, 10 s, at contact time
constants 0.02, 0.005, 0.002, 0.0005 s (timestep = timeconst / 10), for
  A  mu = 0.7   (the paper's Case III: the wheels roll)
  B  mu = 0.15  (the wheels slide)
and, for comparison with a model whose castor carries no load (the paper's
assumption), the same with the castor moved 1000 m ahead of the axle
(castor_offset = 1000: it then carries 0.03 N, the wheels all the weight):
  C  mu = 0.7,  unloaded castor
  D  mu = 0.15, unloaded castor
  E  as D, but the normal time constant a quarter of the friction one
     (timeconst = tau / 4, friction_timeconst = tau): smaller hops, see README.
  F  as E with a sixteenth.

Columns: final pose of C; max over the run of |delta_dot_r|, |delta_dot_l|,
|zeta_dot| (paper eqs. 19-21, m/s); normal loads at t = 10 s (instantaneous,
from mj_contactForce) and their mean over the last second (impulse / time, from
the per-step contact sensors); hop = max height of C above its settled height
(mm); air = fraction of 10 ms output intervals in which a wheel's mean load was
below 1 N; wall time of the run.
"""

from __future__ import annotations

import itertools
import math
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
import mujoco_robot as mr

TORQUES = (3.0, 5.0)
T_END = 10.0


def row(params, contact):
    t0 = time.perf_counter()
    o = mr.simulate(params, TORQUES, T_END, contact=contact)
    wall = time.perf_counter() - t0
    last = o["t"] >= T_END - 1.0 + 1e-9
    air = np.mean((o["N_r_avg"][1:] < 1.0) | (o["N_l_avg"][1:] < 1.0))
    return {
        "tc": contact["timeconst"], "dt": o["timestep"],
        "x": o["x"][-1], "y": o["y"][-1], "phi": math.degrees(o["phi"][-1]),
        "dr": np.abs(o["delta_dot_r"]).max(), "dl": np.abs(o["delta_dot_l"]).max(),
        "z": max(np.abs(o["zeta_dot_r"]).max(), np.abs(o["zeta_dot_l"]).max()),
        "N": (o["N_r"][-1], o["N_l"][-1], o["N_c"][-1]),
        "Navg": tuple(o[k][last].mean() for k in ("N_r_avg", "N_l_avg", "N_c_avg")),
        "hop": 1e3 * (o["z"].max() - o["z"][0]), "air": air, "wall": wall,
        "W": o["work"][-1], "dK": o["kinetic_energy"][-1] - o["kinetic_energy"][0],
    }


def table(title, params, taus, contact_of):
    print(f"\n### {title}\n")
    print("| timeconst | dt | x [m] | y [m] | phi [deg] | max abs delta_dot_r | max abs delta_dot_l | max abs zeta_dot "
          "| N_r, N_l, N_c at 10 s [N] | mean last 1 s [N] | hop [mm] | air | (W - dKE)/W | wall [s] |")
    print("|---|---|---|---|---|---|---|---|---|---|---|---|---|---|")
    rows = []
    for tau in taus:
        c = contact_of(tau)
        r = row(params, c)
        rows.append(r)
        tc = f"{c['timeconst']:g}" + (f" (fric {c['friction_timeconst']:g})" if c.get("friction_timeconst") else "")
        print(f"| {tc} | {r['dt']:.1e} | {r['x']:.4f} | {r['y']:.4f} | {r['phi']:.3f} | {r['dr']:.2e} | {r['dl']:.2e} "
              f"| {r['z']:.2e} | {r['N'][0]:.2f}, {r['N'][1]:.2f}, {r['N'][2]:.2f} "
              f"| {r['Navg'][0]:.2f}, {r['Navg'][1]:.2f}, {r['Navg'][2]:.2f} | {r['hop']:.3f} | {r['air']:.2f} "
              f"| {(r['W'] - r['dK']) / r['W']:.1e} | {r['wall']:.1f} |", flush=True)
    if len(rows) >= 3:
        d = [math.hypot(a["x"] - b["x"], a["y"] - b["y"]) for a, b in itertools.pairwise(rows)]
        print("\nfinal-position differences between successive stiffnesses [m]: "
              + ", ".join(f"{v:.4f}" for v in d))
    return rows


def main(argv):
    taus = (0.02, 0.005, 0.002) if "--quick" in argv else (0.02, 0.005, 0.002, 0.0005)
    same = lambda tau: {"timeconst": tau}  # noqa: E731
    print(f"MuJoCo {mr.mujoco.__version__}; Case III torques {TORQUES} N m, from rest, {T_END:g} s")
    t0 = time.perf_counter()
    table("A: mu = 0.7 (rolling), castor as specified (0.35 m ahead of the axle)", {"mu": 0.7}, taus, same)
    table("B: mu = 0.15 (sliding), castor as specified", {"mu": 0.15}, taus, same)
    table("C: mu = 0.7, unloaded castor (castor_offset = 1000 m)", {"mu": 0.7, "castor_offset": 1000.0}, taus, same)
    table("D: mu = 0.15, unloaded castor", {"mu": 0.15, "castor_offset": 1000.0}, taus, same)
    table("E: mu = 0.15, unloaded castor, normal timeconst = friction timeconst / 4",
          {"mu": 0.15, "castor_offset": 1000.0}, taus[1:],
          lambda tau: {"timeconst": tau / 4, "friction_timeconst": tau})
    table("F: mu = 0.15, unloaded castor, normal timeconst = friction timeconst / 16",
          {"mu": 0.15, "castor_offset": 1000.0}, taus[1:3],
          lambda tau: {"timeconst": tau / 16, "friction_timeconst": tau})
    print(f"\ntotal wall time {time.perf_counter() - t0:.0f} s")


if __name__ == "__main__":
    main(sys.argv[1:])
