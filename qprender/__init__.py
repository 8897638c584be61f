"""qprender: force and pose rendering on underactuated hand exoskeletons.

Each rendering strategy of Sarac et al. (RA-L 2018) is a small constrained QP with a closed
form; constraints add rows; solvers are interchangeable by name; a guard checks every
answer. Quick start::

    import qprender as qr
    state = qr.RenderState(x=x, J_a=J_a, J_p=J_p)
    proxy = qr.render(state, x_d, qr.ForceSpace(stiffness=0.5), solver="closed-form")
    proxy.tau_a, proxy.gamma, proxy.status
"""

from . import passivity
from .config import load_config
from .constraints import (
    ActuatorRateLimit,
    ActuatorSaturation,
    Constraint,
    EnergyTank,
    ProxyJointLimits,
)
from .device_description import DeviceDescription, load_device
from .errors import (
    ConfigurationError,
    InvalidStateError,
    KinematicsError,
    QPRenderError,
    SolverNotFound,
    UnsupportedProblem,
)
from .problem import QP, RenderProblem
from .render import DEFAULT_SOLVER, Renderer, render
from .solvers import available_solvers
from .state import Proxy, RenderState, Residuals, Status
from .strategies import (
    ActuatorSpace,
    ForceSpace,
    Naive,
    OperationalSpace,
    StiffnessEstimator,
    Strategy,
)
from .yamlio import ConfigFileError

__version__ = "0.1.0"

__all__ = [
    "DEFAULT_SOLVER",
    "QP",
    "ActuatorRateLimit",
    "ActuatorSaturation",
    "ActuatorSpace",
    "ConfigFileError",
    "ConfigurationError",
    "Constraint",
    "DeviceDescription",
    "EnergyTank",
    "ForceSpace",
    "InvalidStateError",
    "KinematicsError",
    "Naive",
    "OperationalSpace",
    "Proxy",
    "ProxyJointLimits",
    "QPRenderError",
    "RenderProblem",
    "RenderState",
    "Renderer",
    "Residuals",
    "SolverNotFound",
    "Status",
    "StiffnessEstimator",
    "Strategy",
    "UnsupportedProblem",
    "__version__",
    "available_solvers",
    "load_config",
    "load_device",
    "passivity",
    "render",
]
