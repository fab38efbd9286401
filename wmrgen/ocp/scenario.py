"""The closed-loop MPC's scenario: a timed reference path and a floor of friction patches."""

from __future__ import annotations

import math
from dataclasses import dataclass


@dataclass(frozen=True)
class Reference:
    """A straight line, a circular arc (left for angle > 0), a straight line, from the
    origin heading along x, traversed with a trapezoidal speed profile (rest to rest).
    ``__call__(t)`` -> (x, y, phi) of the reference point at time t [m, m, rad]."""
    straight1: float = 1.0
    radius: float = 0.8
    angle: float = math.pi / 2
    straight2: float = 1.2
    speed: float = 0.6
    accel: float = 0.5

    @property
    def length(self) -> float:
        return self.straight1 + self.radius * abs(self.angle) + self.straight2

    @property
    def duration(self) -> float:
        v, a, L = self.speed, self.accel, self.length
        return L / v + v / a if L > v * v / a else 2 * math.sqrt(L / a)

    def distance(self, t: float) -> float:
        v, a, L, T = self.speed, self.accel, self.length, self.duration
        t = min(max(t, 0.0), T)
        vp = min(v, math.sqrt(a * L))
        t1 = vp / a
        if t < t1:
            return 0.5 * a * t * t
        if t < T - t1:
            return 0.5 * a * t1 * t1 + vp * (t - t1)
        return L - 0.5 * a * (T - t) ** 2

    def pose(self, s: float) -> tuple[float, float, float]:
        """The pose at arc length s along the path."""
        s = min(max(s, 0.0), self.length)
        R, th = self.radius, self.angle
        sign = 1.0 if th >= 0 else -1.0
        if s <= self.straight1:
            return s, 0.0, 0.0
        arc = R * abs(th)
        if s <= self.straight1 + arc:
            a = (s - self.straight1) / R
            return self.straight1 + R * math.sin(a), sign * R * (1 - math.cos(a)), sign * a
        x1, y1 = self.straight1 + R * math.sin(abs(th)), sign * R * (1 - math.cos(abs(th)))
        d = s - self.straight1 - arc
        return x1 + d * math.cos(th), y1 + d * math.sin(th), th

    def __call__(self, t: float) -> tuple[float, float, float]:
        return self.pose(self.distance(t))


@dataclass(frozen=True)
class Patch:
    """A rectangle [x0, x1] x [y0, y1] of the floor with friction coefficient mu."""
    x0: float
    x1: float
    y0: float
    y1: float
    mu: float

    def contains(self, x: float, y: float) -> bool:
        return self.x0 <= x <= self.x1 and self.y0 <= y <= self.y1


@dataclass(frozen=True)
class Floor:
    """The friction coefficient under the robot's reference point: `mu` except on the patches."""
    mu: float
    patches: tuple[Patch, ...] = ()

    def __call__(self, x: float, y: float) -> float:
        for patch in self.patches:
            if patch.contains(x, y):
                return patch.mu
        return self.mu
