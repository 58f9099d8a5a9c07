"""plant_sim: CyberShip II plant (3-DOF dynamics, saturation, disturbances, RK4).

Note: ``plant_sim.coefficients`` is the function ``coefficients(name)``; import the
module's other names with ``from plant_sim.coefficients import ...``.
"""

from .coefficients import COEFFICIENT_SETS, Coefficients, coefficients
from .disturbance import NoDisturbance, RandomMultisine, Sinusoids, Sum
from .dynamics import MODELS, Fossen3DOF, PaperEq7
from .plant import Plant
from .saturation import saturate

__all__ = [
    "saturate",
    "Plant",
    "Fossen3DOF",
    "PaperEq7",
    "MODELS",
    "coefficients",
    "COEFFICIENT_SETS",
    "Coefficients",
    "Sinusoids",
    "RandomMultisine",
    "Sum",
    "NoDisturbance",
]
