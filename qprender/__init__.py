"""qprender: force and pose rendering on underactuated hand exoskeletons.

Each rendering strategy of Sarac et al. (RA-L 2018) is a small constrained QP with a closed
form; constraints add rows; solvers are interchangeable by name; a guard checks every
answer. Quick start::

    import qprender as qr
    state = qr.RenderState(x=x, J_a=J_a, J_p=J_p)
    proxy = qr.render(state, x_d, qr.ForceSpace(stiffness=0.5), solver="closed-form")
    proxy.tau_a, proxy.gamma_r, proxy.status
"""

from typing import TYPE_CHECKING, Any

from . import passivity
from .constraints import (
    ActuatorRateLimit,
    ActuatorSaturation,
    Constraint,
    EnergyTank,
    PassivityController,
    ProxyJointLimits,
)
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

if TYPE_CHECKING:
    from .device_description import DeviceDescription, load_device
    from .yamlio import ConfigFileError

__version__ = "0.1.0"

#: The device descriptions (files, read with pydantic and yaml), imported on first use so
#: that ``import qprender`` loads the rendering core only: name → module. A run
#: configuration is the application's: ``qprender.app.load_config``.
_LAZY = {
    "ConfigFileError": "yamlio",
    "DeviceDescription": "device_description",
    "load_device": "device_description",
}


def __getattr__(name: str) -> Any:
    if name in _LAZY:
        import importlib

        value = getattr(importlib.import_module(f".{_LAZY[name]}", __name__), name)
        globals()[name] = value
        return value
    raise AttributeError(f"module 'qprender' has no attribute {name!r}")


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(__all__))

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
    "PassivityController",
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
    "load_device",
    "passivity",
    "render",
]
