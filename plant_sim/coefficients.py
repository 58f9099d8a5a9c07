"""CyberShip II coefficient sets (SI units; see docs/plant.md for the table).

Rigid body and added mass are common to both sets. Damping follows Fossen's
notation: X_uu is X_|u|u, Y_vv is Y_|v|v, Y_rv is Y_|r|v, Y_vr is Y_|v|r and so on.
"""

from dataclasses import dataclass


@dataclass(frozen=True)
class Coefficients:
    name: str
    source: str
    # rigid body
    m: float
    I_z: float
    x_g: float
    # added mass
    X_udot: float
    Y_vdot: float
    Y_rdot: float
    N_vdot: float
    N_rdot: float
    # surge damping
    X_u: float
    X_uu: float
    X_uuu: float
    # sway damping
    Y_v: float
    Y_vv: float
    Y_rv: float
    Y_r: float
    Y_vr: float
    Y_rr: float
    # yaw damping
    N_v: float
    N_vv: float
    N_rv: float
    N_r: float
    N_vr: float
    N_rr: float

    def __post_init__(self):
        # M = M_RB + M_A must be symmetric (ideal-fluid added mass): m23 == m32.
        if self.Y_rdot != self.N_vdot:
            raise ValueError(
                f"{self.name}: added mass must be symmetric (Y_rdot == N_vdot), "
                f"got Y_rdot={self.Y_rdot}, N_vdot={self.N_vdot}"
            )

    @property
    def m11(self) -> float:
        return self.m - self.X_udot

    @property
    def m22(self) -> float:
        return self.m - self.Y_vdot

    @property
    def m23(self) -> float:
        """m23 = m32 = m x_g - Y_rdot (= m x_g - N_vdot)."""
        return self.m * self.x_g - self.Y_rdot

    @property
    def m33(self) -> float:
        return self.I_z - self.N_rdot


_RIGID_AND_ADDED = dict(
    m=23.8, I_z=1.76, x_g=0.046,
    X_udot=-2.0, Y_vdot=-10.0, Y_rdot=0.0, N_vdot=0.0, N_rdot=-1.0,
)

SET_B = Coefficients(
    name="B",
    source=(
        "R. Skjetne, T. I. Fossen and P. V. Kokotovic, 'Adaptive maneuvering, with "
        "experiments, for a model ship in a marine control laboratory', "
        "Automatica 41(2), 289-298, 2005"
    ),
    **_RIGID_AND_ADDED,
    X_u=-0.7225, X_uu=-1.3274, X_uuu=-5.8664,
    Y_v=-0.8612, Y_vv=-36.2823, Y_rv=-0.805, Y_r=0.1079, Y_vr=-0.845, Y_rr=-3.45,
    N_v=0.1052, N_vv=5.0437, N_rv=0.130, N_r=-1.900, N_vr=0.080, N_rr=-0.75,
)

SET_A = Coefficients(
    name="A",
    source=(
        "R. Skjetne, O. N. Smogeli and T. I. Fossen, 'A nonlinear ship manoeuvering "
        "model: Identification and adaptive control with experiments for a model "
        "ship', Modeling, Identification and Control 25(1), 3-27, 2004, "
        "doi:10.4173/mic.2004.1.1"
    ),
    **_RIGID_AND_ADDED,
    X_u=-0.72253, X_uu=-1.32742, X_uuu=-5.86643,
    Y_v=-0.88965, Y_vv=-36.47287, Y_rv=-0.805, Y_r=-7.250, Y_vr=-0.845, Y_rr=-3.45,
    N_v=0.03130, N_vv=3.95645, N_rv=0.130, N_r=-1.900, N_vr=0.080, N_rr=-0.75,
)

COEFFICIENT_SETS = {"B": SET_B, "A": SET_A}


def coefficients(name: str = "B") -> Coefficients:
    """The coefficient set ``name`` ("B", the default, or "A")."""
    try:
        return COEFFICIENT_SETS[name]
    except KeyError:
        raise ValueError(
            f"unknown coefficient set {name!r}; allowed: {sorted(COEFFICIENT_SETS)}"
        ) from None
