"""First-principles mechanics of a model structure: kinematics (bodies.py), energies and
the Euler-Lagrange equations (lagrangian.py), the normal-load balance (loads.py) and the
body-frame structure the contact modes exploit (body_frame.py)."""

from __future__ import annotations

from dataclasses import dataclass

import sympy as sp

from ..model.symbols import Symbols
from .bodies import Body, Geometry, geometry, rot_z, simplify_trig, velocity
from .body_frame import BodyFrame, Row, body_frame
from .lagrangian import Dynamics, dynamics
from .loads import Loads, normal_loads

__all__ = ["Body", "BodyFrame", "Dynamics", "Geometry", "Loads", "Mechanics", "Row", "derive_mechanics", "rot_z",
           "simplify_trig", "velocity"]


@dataclass
class Mechanics:
    """Everything derived from first principles for one model structure."""

    S: Symbols
    geometry: Geometry
    dyn: Dynamics
    loads: Loads
    bf: BodyFrame

    # --- names the paper check and the equation report use ---------------------------
    @property
    def bodies(self) -> list[Body]:
        return self.geometry.bodies

    @property
    def T(self) -> sp.Expr:
        return self.dyn.T

    @property
    def V(self) -> sp.Expr:
        return self.dyn.V

    @property
    def L(self) -> sp.Expr:
        return self.dyn.T - self.dyn.V

    @property
    def kinetic(self) -> dict[str, sp.Expr]:
        return self.dyn.kinetic

    @property
    def M8(self) -> sp.Matrix:
        return self.dyn.M

    @property
    def EL_lhs(self) -> sp.Matrix:
        return self.dyn.EL_lhs

    @property
    def C8(self) -> sp.Matrix:
        return self.dyn.C

    @property
    def Q8(self) -> sp.Matrix:
        return self.dyn.Q

    @property
    def B8(self) -> sp.Matrix:
        return self.dyn.B

    @property
    def F8(self) -> sp.Matrix:
        return self.dyn.F

    @property
    def total_mass(self) -> sp.Expr:
        return self.loads.total_mass

    @property
    def normal_loads(self) -> dict[str, sp.Expr]:
        return self.loads.N

    @property
    def contact_velocity(self) -> dict[str, sp.Matrix]:
        """(longitudinal, lateral) velocity of each wheel's contact point (and castor), body frame."""
        return self.bf.contact_velocity

    @property
    def rho_rates(self) -> dict[str, sp.Expr]:
        """Definitions of the paper's extra coordinates (eqs. 2-4): the longitudinal speed of
        each wheel centre, the lateral speed of each axle (world velocities)."""
        out = {}
        for w in self.S.spec.wheels:
            out[f"rho_{w.name}"] = self.bf.centre_velocity[w.name][0]
        for a in self.S.spec.axles:
            first = next(w.name for w in self.S.spec.wheels if w.axle == a.name)
            out[self.S.spec.lateral_label(a.name)] = self.bf.centre_velocity[first][1]
        return out

    @property
    def slip(self) -> dict[str, sp.Expr]:
        """Slip velocities (eqs. 19-21): delta_dot_<w> = r theta_dot - rho_dot = -(contact
        longitudinal speed); zeta_dot of each axle = its contact lateral speed."""
        out = {f"delta_{w.name}": sp.expand(-self.bf.contact_velocity[w.name][0]) for w in self.S.spec.wheels}
        for a in self.S.spec.axles:
            first = next(w.name for w in self.S.spec.wheels if w.axle == a.name)
            out[self.S.spec.lateral_label(a.name)] = self.bf.contact_velocity[first][1]
        return out

    def geometry_gravity_normal(self) -> sp.Expr:
        """The normal component of gravity on the ground plane (-g cos(slope)): the weight
        per unit mass pressing the robot onto the ground is its negative."""
        from .lagrangian import gravity_vector
        return gravity_vector(self.geometry)[2]

    @property
    def platform_velocity_sq(self) -> sp.Expr:
        """xdot_p^2 + ydot_p^2 of the platform's mass centre (eq. 6)."""
        v = velocity(self.bodies[0].position, self.S)
        return simplify_trig((v.T * v)[0])


def derive_mechanics(S: Symbols) -> Mechanics:
    G = geometry(S)
    D = dynamics(G)
    L = normal_loads(G)
    bf = body_frame(G, D, L)
    return Mechanics(S, G, D, L, bf)
