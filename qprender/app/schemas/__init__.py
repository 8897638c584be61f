"""The configuration schemas, one module per component family, mirroring the core:
`.strategies`, `.constraints`, `.scenarios`, `.estimators` and
`.devices`, each holding its family's schemas and its registry table; `.base`
holds what they share (the field types, `BuildContext`, the base schemas).
The run file itself is [`qprender.app.config`][qprender.app.config].

Adding a built-in component is its class in the core and its schema, with one table line,
in the family's module here; a plugin does the same in its own package, with an entry
point instead of the table line (docs/plugins.md).
"""

from __future__ import annotations

from ...registry import Registry
from .constraints import CONSTRAINTS
from .devices import DEVICES
from .estimators import ESTIMATORS
from .scenarios import SCENARIOS
from .strategies import STRATEGIES

#: Every registry by the plural a user reads in ``qprender info``.
REGISTRIES: dict[str, Registry] = {
    "strategies": STRATEGIES,
    "constraints": CONSTRAINTS,
    "scenarios": SCENARIOS,
    "stiffness estimators": ESTIMATORS,
    "devices": DEVICES,
}

__all__ = ["CONSTRAINTS", "DEVICES", "ESTIMATORS", "REGISTRIES", "SCENARIOS", "STRATEGIES"]
