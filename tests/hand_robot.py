"""Hand data of the castor-structure robots (models/castor.toml and the models built on it),
read from a model file's text with tomllib, for the tests that check the derivation by
hand: nothing here comes from derive/ or wmrgen/."""

from __future__ import annotations

import tomllib


def castor_robot(text: str, **over) -> dict:
    """Total mass M, weight W, mass-centre x_G and first height moment mz of platform and two
    wheels (axle d behind C, wheel centres at r), castor x_c0 ahead of C, the model file's
    numbers with `over` replacing some; f is the parsed file."""
    f = tomllib.loads(text)
    v = {k: float(e["value"]) for k, e in f["parameters"].items()}
    v.update(over)
    r, d, L = v["r"], v["d"], v["x_c0"]
    bodies = [(v["m_p"], v["Delta"], v["h_p"]), (v["m_w"], -d, r), (v["m_w"], -d, r)]
    M = sum(b[0] for b in bodies)
    xG = sum(b[0] * b[1] for b in bodies) / M
    return dict(f=f, v=v, M=M, W=M * v["g"], xG=xG, mz=sum(b[0] * b[2] for b in bodies), r=r, d=d, L=L,
                I_w=v["I_w"], c=v["c_rr"], eps=float(f["castors"][0].get("resistance_speed", 0.001)))
