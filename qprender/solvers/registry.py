"""Solvers by name: which work here, and a fresh backend for a name.

Names: ``closed-form``; the native backends of `NATIVE` (``daqp``, ``osqp``,
``clarabel``: their own APIs with kept workspaces, plus any a plugin adds in the
``qprender.solvers`` entry-point group, a [`Backend`][qprender.solvers.base.Backend] class);
any other solver installed for ``qpsolvers`` (``proxqp``, ``quadprog``, ``piqp``, ...); and
``qpsolvers:NAME`` to force the generic path for any of them. A native backend is available
when its module imports (it imports its solver package). The name is looked up before
anything is called, so an error inside a solver is never reported as "solver not found".
"""

from __future__ import annotations

import importlib
from collections.abc import Callable
from functools import cache
from typing import Any

from ..errors import ConfigurationError, PluginError, SolverNotFound
from ..registry import Registry, load_target
from .base import Backend

CLOSED_FORM = "closed-form"
GENERIC_PREFIX = "qpsolvers:"

#: The native backends by name, in the one registry shape
# ([`qprender.registry`][qprender.registry]).
NATIVE = Registry("solver", "qprender.solvers", {
    "daqp": "qprender.solvers.daqp_native:DAQPBackend",
    "osqp": "qprender.solvers.osqp_native:OSQPBackend",
    "clarabel": "qprender.solvers.clarabel_native:ClarabelBackend",
}, field="solver.name")


@cache
def _importable(package: str) -> bool:
    try:
        importlib.import_module(package)
    except ImportError:
        return False
    return True


def _native(name: str) -> Callable[..., Backend] | PluginError:
    """The backend class of a native name, or why it cannot be imported here (its solver
    package is missing, or a plugin is broken)."""
    entry = NATIVE.entry(name)
    return _load_native(entry.name, entry.target, entry.origin)


@cache
def _load_native(name: str, target: str, origin: str) -> Callable[..., Backend] | PluginError:
    try:
        backend: Callable[..., Backend] = load_target(target, f"solver {name!r} from {origin}",
                                                      NATIVE.field)
    except PluginError as exc:
        return exc
    return backend


def _native_names() -> list[str]:
    return [n for n in NATIVE.names() if not isinstance(_native(n), PluginError)]


def _qpsolvers_names() -> list[str]:
    if not _importable("qpsolvers"):
        return []
    import qpsolvers

    return sorted(str(s) for s in qpsolvers.available_solvers)


def available_solvers() -> list[str]:
    """Every solver name that works on this machine, closed form first: the native
    backends, the other solvers qpsolvers has here by their own name, then
    ``qpsolvers:NAME`` for every solver qpsolvers has (for one without a native backend,
    the same backend as its plain name)."""
    generic = _qpsolvers_names()
    native = NATIVE.names()
    names = [CLOSED_FORM, *_native_names()]
    names += [n for n in generic if n not in native]
    names += [GENERIC_PREFIX + n for n in generic]
    return names


def distinct_solvers() -> list[str]:
    """`available_solvers()` with each backend once: ``qpsolvers:NAME`` left out where
    ``NAME`` itself already takes the generic path (what the tests and the benchmark run
    per solver)."""
    native = NATIVE.names()
    return [n for n in available_solvers()
            if not (n.startswith(GENERIC_PREFIX) and n[len(GENERIC_PREFIX):] not in native)]


def loop_solvers() -> list[str]:
    """The solver names allowed in the device loop here: every solve is bounded (an
    iteration limit, and a time limit where the solver has one). ``quadprog`` and any
    solver without a limit qprender can set are left out."""
    from .generic import BOUNDS

    def bounded(name: str) -> bool:
        inner = name[len(GENERIC_PREFIX):] if name.startswith(GENERIC_PREFIX) else name
        if name in NATIVE:  # a native backend says so itself (a plugin's may not be)
            backend = _native(name)
            return not isinstance(backend, PluginError) and bool(
                getattr(backend, "bounded", False))
        return name == CLOSED_FORM or inner in BOUNDS

    return [n for n in available_solvers() if bounded(n)]


def _factory(name: str) -> Callable[..., Backend]:
    if name == CLOSED_FORM:
        from .closed_form import ClosedFormBackend

        return ClosedFormBackend
    generic = _qpsolvers_names()
    if name.startswith(GENERIC_PREFIX):
        inner = name[len(GENERIC_PREFIX):]
        if inner not in generic:
            raise SolverNotFound(name, available_solvers())
        return _generic(inner)
    if name in NATIVE:
        backend = _native(name)
        if isinstance(backend, PluginError):
            raise SolverNotFound(name, available_solvers(),
                                 f"The native {name} backend cannot be used here: {backend}.")
        return backend
    if name in generic:
        return _generic(name)
    raise SolverNotFound(name, available_solvers())


def _generic(inner: str) -> Callable[..., Backend]:
    from .generic import GenericBackend

    def make(**settings: Any) -> Backend:
        return GenericBackend(inner, **settings)

    return make


def make_backend(name: str, **settings: Any) -> Backend:
    """A fresh backend for ``name`` (with optional solver settings overriding ours).

    Raises:
        SolverNotFound: the name is unknown or its package is missing; the message lists
            the names available here and how to install more.
    """
    if not isinstance(name, str):
        raise SolverNotFound(repr(name), available_solvers())
    return _factory(name)(**settings)


def check_settings(name: str, settings: dict[str, Any]) -> None:
    """Refuse solver settings the solver does not take, before any control step.

    The backend is built with ``settings`` and solves a one-variable QP (min ½z² − z with
    z ≤ 0.5): a setting the solver rejects, or one under which it cannot solve even that
    (no answer, or one off by more than 1 %), is an error here instead of a fallback on
    every step. The answer's accuracy is not judged here (loose tolerances are a choice;
    the guard checks every answer). A solver that silently ignores unknown settings (some
    qpsolvers back-ends do) passes: qprender cannot see those.

    Raises:
        ConfigurationError: field ``solver.settings``, naming the solver and its complaint.
        SolverNotFound: the name is unknown here.
    """
    import numpy as np

    from ..problem import QP

    if not settings:
        return
    field = "solver.settings"
    try:
        backend = make_backend(name, **settings)
    except SolverNotFound:
        raise
    except Exception as exc:  # TypeError (no settings at all), or the backend's own check
        raise ConfigurationError(field, f"{name} does not take {sorted(settings)}: {exc}",
                                 settings) from None
    probe = QP(np.eye(1), np.array([-1.0]), np.zeros((0, 1)), np.zeros(0), np.eye(1),
               np.array([-np.inf]), np.array([0.5]))
    try:
        result = backend.solve_qp(probe)
    except Exception as exc:
        raise ConfigurationError(field, f"{name} rejects {sorted(settings)}: "
                                 f"{type(exc).__name__}: {exc}", settings) from None
    z = None if result.z is None else float(np.asarray(result.z).reshape(-1)[0])
    if not result.found or z is None or not abs(z - 0.5) <= 5e-3:
        raise ConfigurationError(field, f"with {settings}, {name} cannot solve a one-variable "
                                 f"test QP (got z = {z}, expected 0.5; {result.message})",
                                 settings)
