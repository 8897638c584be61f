"""YAML files validated by pydantic, with errors that name the file, the line and the field.

PyYAML implements YAML 1.1, where ``1e-6`` is the *string* '1e-6' and ``on``, ``yes``, ``no``
are booleans. qprender reads its files with YAML 1.2 core-schema rules instead: ``1e-6`` is a
float; only ``true``/``false`` are booleans, so ``on``/``yes`` stay strings (and are then
rejected by a boolean field, which is strict). Pydantic reports errors as paths; this module
maps each path to its line through the node marks of ``yaml.compose``.
"""

from __future__ import annotations

import json
import re
from collections.abc import Iterator
from pathlib import Path
from typing import Any, TypeVar

import yaml
from pydantic import BaseModel, ValidationError

from .errors import ConfigFileError as ConfigFileError  # defined in the one hierarchy, used here

M = TypeVar("M", bound=BaseModel)




class Yaml12Loader(yaml.SafeLoader):
    """SafeLoader with YAML 1.2 core-schema booleans and floats."""


def _install_resolvers() -> None:
    resolvers = {
        key: [(tag, regexp) for tag, regexp in entries
              if tag not in ("tag:yaml.org,2002:bool", "tag:yaml.org,2002:float")]
        for key, entries in yaml.SafeLoader.yaml_implicit_resolvers.items()
    }
    Yaml12Loader.yaml_implicit_resolvers = resolvers
    Yaml12Loader.add_implicit_resolver(
        "tag:yaml.org,2002:bool", re.compile(r"^(?:true|True|TRUE|false|False|FALSE)$"),
        list("tTfF"))
    Yaml12Loader.add_implicit_resolver(
        "tag:yaml.org,2002:float",
        re.compile(r"""^(?:[-+]?(?:\.[0-9]+|[0-9]+(?:\.[0-9]*)?)(?:[eE][-+]?[0-9]+)?
                    |[-+]?\.(?:inf|Inf|INF)|\.(?:nan|NaN|NAN))$""", re.X),
        list("-+0123456789."))
    # integers keep PyYAML's resolver; a float regex match wins only when it is no int
    ints = Yaml12Loader.yaml_implicit_resolvers
    for key in "-+0123456789":
        entries = ints.get(key, [])
        ints[key] = sorted(entries, key=lambda e: e[0] != "tag:yaml.org,2002:int")


_install_resolvers()


def _marks(node: yaml.Node | None,
           path: tuple[Any, ...] = ()) -> Iterator[tuple[tuple[Any, ...], int]]:
    if node is None:
        return
    yield path, node.start_mark.line + 1
    if isinstance(node, yaml.MappingNode):
        for key, value in node.value:
            here = (*path, key.value)
            yield here, key.start_mark.line + 1
            for sub, line in _marks(value, here):
                if sub != here:
                    yield sub, line
    elif isinstance(node, yaml.SequenceNode):
        for i, item in enumerate(node.value):
            yield from _marks(item, (*path, i))


def read_yaml(path: str | Path) -> tuple[Any, dict[tuple[Any, ...], int]]:
    """The data of a YAML file (a mapping) and the line of every entry (path tuple →
    1-based line).

    Raises:
        ConfigFileError: the file is missing, unreadable, not text, empty, not valid YAML,
            not a mapping at the top, or has a key twice in one mapping.
    """
    p = Path(path)
    try:
        text = p.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise ConfigFileError(p, None, "", "file not found") from None
    except OSError as exc:
        raise ConfigFileError(p, None, "", f"cannot read the file ({exc.strerror})") from None
    except UnicodeDecodeError:
        raise ConfigFileError(p, None, "", "not a text file (a YAML configuration is UTF-8 "
                              "text; is this a log?)") from None
    try:
        node = yaml.compose(text, Loader=Yaml12Loader)  # a SafeLoader
        data = yaml.load(text, Loader=Yaml12Loader)
    except yaml.MarkedYAMLError as exc:
        mark = exc.problem_mark or exc.context_mark
        line = mark.line + 1 if mark is not None else None
        raise ConfigFileError(p, line, "", f"not valid YAML: {exc.problem}") from None
    except yaml.YAMLError as exc:
        raise ConfigFileError(p, None, "", f"not valid YAML: {exc}") from None
    if data is None:
        raise ConfigFileError(p, 1, "", "the file is empty")
    if not isinstance(data, dict):
        raise ConfigFileError(p, 1, "", "not a configuration: the top level must be a "
                              f"mapping of fields, not a {type(data).__name__}")
    _refuse_duplicate_keys(p, node)
    return data, dict(_marks(node))


def _refuse_duplicate_keys(path: Path, node: yaml.Node | None, where: str = "") -> None:
    """A key given twice in one mapping is an error (YAML forbids it; PyYAML keeps the last
    one silently, so ``max_force_N: 25`` then ``max_force_N: 30`` would mean 30)."""
    if isinstance(node, yaml.MappingNode):
        seen: dict[Any, int] = {}
        for key, value in node.value:
            line = key.start_mark.line + 1
            name = key.value
            field = f"{where}.{name}" if where else str(name)
            if name in seen:
                raise ConfigFileError(path, line, field, f"given twice (first on line "
                                      f"{seen[name]}); remove one")
            seen[name] = line
            _refuse_duplicate_keys(path, value, field)
    elif isinstance(node, yaml.SequenceNode):
        for i, item in enumerate(node.value):
            _refuse_duplicate_keys(path, item, f"{where}.{i}" if where else str(i))


def _line_of(loc: tuple[Any, ...], marks: dict[tuple[Any, ...], int]) -> int | None:
    for end in range(len(loc), -1, -1):
        if loc[:end] in marks:
            return marks[loc[:end]]
    return None


def _describe(error: dict[str, Any]) -> str:
    kind, msg = error["type"], error["msg"]
    ctx = error.get("ctx") or {}
    if kind == "extra_forbidden":
        return "unknown field"
    if kind == "union_tag_invalid":
        return f"must be one of {ctx.get('expected_tags', '?')} (got {ctx.get('tag')!r})"
    if kind == "missing":
        return "required field is missing"
    if kind in ("greater_than", "greater_than_equal", "less_than", "less_than_equal"):
        op = {"greater_than": ">", "greater_than_equal": "≥", "less_than": "<",
              "less_than_equal": "≤"}[kind]
        bound = next(iter(ctx.values())) if ctx else "?"
        msg = f"must be {op} {bound:g}" if isinstance(bound, float) else f"must be {op} {bound}"
    if msg.startswith("Value error, "):
        msg = msg[len("Value error, "):]
    text = str(msg[0].lower() + msg[1:]) if msg else kind
    if kind != "missing" and "input" in error:
        text += f" (got {error['input']!r})"
    return text


def validate_file(model: type[M], path: str | Path, data: Any = None,
                  marks: dict[tuple[Any, ...], int] | None = None) -> M:
    """Read ``path`` (unless ``data`` is given) and validate it as ``model``.

    Raises:
        ConfigFileError: naming the file, the line and the dotted field of the first error;
            every further error follows on a line of its own (``more``).
    """
    if data is None:
        data, marks = read_yaml(path)
    marks = marks or {}
    try:
        return model.model_validate(data)
    except ValidationError as exc:
        found: list[tuple[int | None, str, str]] = []
        for error in exc.errors():
            entry = _locate(dict(error), marks)
            # one line per field: a union's other branches ("or a list") add nothing
            if all(entry[:2] != seen[:2] for seen in found):
                found.append(entry)
        (line, field, message), rest = found[0], found[1:]
        more = tuple(f"{path}:{ln}: {fd}: {msg}" if ln is not None else f"{path}: {fd}: {msg}"
                     for ln, fd, msg in rest)
        raise ConfigFileError(path, line, field, message, more) from None


def _locate(error: dict[str, Any], marks: dict[tuple[Any, ...], int],
            keys: set[Any] | None = None) -> tuple[int | None, str, str]:
    """(line, dotted field, message) of one pydantic error; ``keys``: the mapping keys the
    data holds (default: those of ``marks``)."""
    loc = tuple(error["loc"])
    if error["type"] == "union_tag_invalid":  # point at the tag field itself
        loc += (str((error.get("ctx") or {}).get("discriminator", "")).strip("'\""),)
    # drop pydantic's type tags ("constrained-float", "list[...]") and discriminator
    # tags ("surrogate_finger" in kinematics.surrogate_finger.x): they are not fields. A
    # key the file holds is always kept, whatever its characters ("max-force-N")
    keys = _path_keys(marks) if keys is None else keys
    clean = tuple(part for part in loc
                  if part in keys or not (isinstance(part, str)
                                          and re.search(r"[\[\]\-\s:]", part)))
    clean = tuple(part for part in clean if part in keys or isinstance(part, int)
                  or part == clean[-1])
    field = ".".join(_key(part) for part in clean)
    return _line_of(clean, marks), field, _describe(error)


def _key(part: Any) -> str:
    """A part of a dotted field name: a key that is not a plain name (``max-force-N``,
    ``a.b``, ``max force``) in double quotes, so the name reads back unambiguously."""
    text = str(part)
    if isinstance(part, int) or re.fullmatch(r"[A-Za-z_][A-Za-z0-9_]*", text):
        return text
    return json.dumps(text, ensure_ascii=False)


def _path_keys(marks: dict[tuple[Any, ...], int]) -> set[Any]:
    return {part for key in marks for part in key}


def _data_keys(data: Any) -> set[Any]:
    """Every mapping key anywhere in ``data``."""
    if isinstance(data, dict):
        return set(data) | {k for v in data.values() for k in _data_keys(v)}
    if isinstance(data, list | tuple):
        return {k for v in data for k in _data_keys(v)}
    return set()


def first_error(exc: ValidationError, data: Any) -> tuple[str, str]:
    """(dotted field, message) of the first error of validating ``data`` that is not from
    a file (a mapping built in code), worded as `validate_file()` words it."""
    _, field, message = _locate(dict(exc.errors()[0]), {}, _data_keys(data))
    return field, message


def is_study(data: Any) -> bool:
    """Whether the data of a configuration file is a study's (its ``device`` is the path of
    a device description and it names no strategy) rather than a run's."""
    return isinstance(data, dict) and isinstance(data.get("device"), str) \
        and "strategy" not in data
