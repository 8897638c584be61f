"""The exception hierarchy (qprender/errors.py): one root, every class defined there once,
and the modules that raise one re-export that very class (their import paths stay)."""

from __future__ import annotations

import importlib
import inspect

import pytest

import qprender as qr
from qprender import errors

#: module → the exception it re-exports from errors.py
REEXPORTS = {
    "qprender.can.protocol": "ProtocolError",
    "qprender.can.calibration": "CalibrationError",
    "qprender.app.log": "LogFormatError",
    "qprender.app.live": "LiveViewError",
    "qprender.yamlio": "ConfigFileError",
    "qprender.control.scheduling": "SchedulingError",
    "qprender.registry": "PluginError",
    "qprender.device": "DeviceError",
}


def _classes() -> list[type[BaseException]]:
    return [c for _, c in inspect.getmembers(errors, inspect.isclass)
            if issubclass(c, BaseException) and c.__module__ == errors.__name__]


def test_every_exception_has_the_one_root() -> None:
    classes = _classes()
    assert len(classes) >= 14
    for cls in classes:
        assert issubclass(cls, qr.QPRenderError), cls


@pytest.mark.parametrize(("module", "name"), sorted(REEXPORTS.items()))
def test_a_module_re_exports_the_class_itself(module: str, name: str) -> None:
    assert getattr(importlib.import_module(module), name) is getattr(errors, name)


def test_a_configuration_error_names_its_field_and_value() -> None:
    exc = qr.ConfigurationError("strategy.stiffness", "must be > 0", -1.0)
    assert exc.field == "strategy.stiffness"
    assert str(exc).startswith("strategy.stiffness: must be > 0")
    assert isinstance(exc, ValueError)  # callers that catch ValueError still do
