"""The CAN bus of a run as python-can's tools take it: ``--interface``, ``--channel``,
``--bitrate`` and ``--bus-kwargs KEY=VALUE`` over the configuration's ``device`` fields,
and, when asked, python-can's own configuration (its files: ``~/.canrc``, ``~/can.conf``,
``/etc/can.conf``, ``can.ini`` on Windows; its environment: ``CAN_INTERFACE``,
``CAN_CHANNEL``, ``CAN_BITRATE``) under them.

The order, last wins: the configuration file, python-can's configuration (only with
``python_can_config``), the options given. The result is validated as the file is (a
``virtual`` interface still needs the emulator section, a bitrate must be positive).
"""

from __future__ import annotations

import re
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

#: python-can's ``--bus-kwargs`` form: ``name=value``, the value cast as python-can casts it.
_KWARG = re.compile(r"^(?P<name>[_a-zA-Z][_a-zA-Z0-9]*)=(?P<value>\S*)$")
#: The bus fields python-can's configuration can give (its other keys go to ``options``).
_BUS_FIELDS = ("interface", "channel", "bitrate")
#: Keys of python-can's configuration that are not the bus's (how it was found).
_NOT_OPTIONS = frozenset({"context", "fd", "data_bitrate", "timing", "auto_reset",
                          "receive_own_messages"})


@dataclass(frozen=True)
class BusOptions:
    """What a command was given for the CAN bus (``None``: not given).

    Attributes:
        interface: python-can's interface name (``socketcan``, ``slcan``, ``pcan``, …).
        channel: the interface's channel (``can0``, ``/dev/ttyACM0``, …).
        bitrate: bit/s.
        bus_kwargs: ``name=value`` pairs for the interface, over ``device.options``.
        python_can_config: take what python-can's own configuration gives first.
        can_log: a file for every frame sent and received (``device.can_log``).
    """

    interface: str | None = None
    channel: str | None = None
    bitrate: int | None = None
    bus_kwargs: Sequence[str] = field(default_factory=tuple)
    python_can_config: bool = False
    can_log: str | None = None

    def given(self) -> bool:
        """Anything at all was given (a simulator's run refuses any of it)."""
        return bool(self.interface or self.channel or self.bitrate is not None
                    or self.bus_kwargs or self.python_can_config or self.can_log)

    def first_given(self) -> str:
        """The first option given, as a user typed it, for a message."""
        for name, value in (("--interface", self.interface), ("--channel", self.channel),
                            ("--bitrate", self.bitrate), ("--bus-kwargs", self.bus_kwargs),
                            ("--python-can-config", self.python_can_config),
                            ("--can-log", self.can_log)):
            if value:
                return name
        return ""


def parse_bus_kwargs(pairs: Sequence[str]) -> dict[str, str | int | float | bool]:
    """``name=value`` pairs as python-can's ``--bus-kwargs`` reads them (``1000`` an int,
    ``0.5`` a float, ``true``/``false`` a bool, anything else a string).

    Raises:
        ValueError: a pair that is not ``name=value``, naming it.
    """
    from can.util import cast_from_string

    out: dict[str, str | int | float | bool] = {}
    for pair in pairs:
        match = _KWARG.match(pair)
        if match is None:
            raise ValueError(f"--bus-kwargs: {pair!r} is not name=value (e.g. "
                             "sleep_after_open=0)")
        out[match["name"]] = cast_from_string(match["value"])
    return out


def python_can_settings() -> dict[str, Any]:
    """What python-can's own configuration gives for a bus (``can.util.load_config``: its
    environment variables, ``can.ini``/``~/.canrc`` and the like), as device fields:
    ``interface``, ``channel``, ``bitrate`` and the rest as ``options``.

    Raises:
        ValueError: it names no interface python-can knows (the message says where it
            looks).
    """
    import can.util

    try:
        found = dict(can.util.load_config())
    except can.CanInterfaceNotImplementedError as exc:
        files = ", ".join(can.util.CONFIG_FILES)
        raise ValueError(f"--python-can-config: python-can's configuration gives no bus "
                         f"({exc}); it reads CAN_INTERFACE, CAN_CHANNEL, CAN_BITRATE and "
                         f"{files}") from None
    settings: dict[str, Any] = {k: found.pop(k) for k in _BUS_FIELDS if k in found}
    if "channel" in settings:
        settings["channel"] = str(settings["channel"])
    options = {k: v for k, v in found.items() if k not in _NOT_OPTIONS and v is not None}
    if options:
        settings["options"] = options
    return settings


def apply(device: Mapping[str, Any], options: BusOptions) -> dict[str, Any]:
    """The ``device`` section of a configuration with ``options`` over it (see the module
    docstring for the order).

    Raises:
        ValueError: a device that is not on CAN, or a ``--bus-kwargs`` pair that is not
            ``name=value``; the message names the option.
    """
    section = dict(device)
    if not options.given():
        return section
    if section.get("kind") != "can":
        raise ValueError(f"{options.first_given()}: the configuration's device is not on "
                         f"a CAN bus (device.kind: {section.get('kind')}); these options "
                         "need device.kind: can")
    if options.python_can_config:
        found = python_can_settings()
        merged_options = {**dict(section.get("options") or {}), **found.pop("options", {})}
        section.update(found)
        if merged_options:
            section["options"] = merged_options
    for name in _BUS_FIELDS:
        value = getattr(options, name)
        if value is not None:
            section[name] = value
    if options.bus_kwargs:
        section["options"] = {**dict(section.get("options") or {}),
                              **parse_bus_kwargs(options.bus_kwargs)}
    if options.can_log:
        section["can_log"] = options.can_log
    return section
