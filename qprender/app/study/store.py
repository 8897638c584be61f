"""Finished trials kept beside a study's report, so that a stopped study resumes.

Each trial is stored as it ends, one file per trial under ``<out>/trials/``, named by the
SHA-256 of everything its numbers depend on (`trial_key()`): the trial itself, its
subject, its condition, its scenario, the shared settings, the device, and the code that
runs it (qprender's sources and the versions of the numerical packages). Rerunning the
same study loads what is stored and runs only the rest; a changed configuration changes
the keys of the trials it changes, and only those run again. A stop (Ctrl-C, SIGTERM)
loses at most the trials in flight.

The files are Python pickles: a store is this machine's own cache of its own work. Do not
resume from a folder somebody else gave you (loading a pickle can run code).
"""

from __future__ import annotations

import contextlib
import dataclasses
import hashlib
import json
import pickle
import shutil
from collections.abc import Mapping, Sequence
from functools import cache
from importlib import metadata
from pathlib import Path
from typing import Any

import numpy as np
from pydantic import BaseModel

from ...outputs import atomic_path
from .results import TaskResult

#: The store's folder under the study's output folder.
FOLDER = "trials"
#: The file a partial report leaves in the store (removed by the complete report).
PARTIAL_MARK = "PARTIAL"
#: The packages whose versions change a trial's numbers (those installed are keyed).
NUMERICAL_PACKAGES = ("numpy", "scipy", "numba", "qpsolvers", "daqp", "osqp", "proxsuite",
                      "quadprog", "clarabel", "piqp", "highspy", "cvxopt", "ecos", "scs")
#: Bumped when a stored trial's format changes.
FORMAT = 1


@cache
def code_fingerprint() -> str:
    """SHA-256 of qprender's Python sources (path and bytes of each) and of the versions of
    the installed `NUMERICAL_PACKAGES`: a trial stored by other code is not reused."""
    digest = hashlib.sha256(f"format {FORMAT}\n".encode())
    package = Path(__file__).resolve().parents[2]
    for source in sorted(package.rglob("*.py")):
        digest.update(str(source.relative_to(package)).encode() + b"\0")
        digest.update(source.read_bytes())
    for name in NUMERICAL_PACKAGES:
        with contextlib.suppress(metadata.PackageNotFoundError):
            digest.update(f"{name} {metadata.version(name)}\n".encode())
    return digest.hexdigest()


def _plain(value: Any) -> Any:
    """``value`` as JSON can hold it, exactly: arrays as nested lists of floats' reprs."""
    if isinstance(value, np.ndarray):
        return {"array": [repr(float(v)) for v in value.ravel()], "shape": list(value.shape)}
    if isinstance(value, float | np.floating):
        return repr(float(value))
    if isinstance(value, Mapping):
        return {str(k): _plain(v) for k, v in value.items()}
    if dataclasses.is_dataclass(value) and not isinstance(value, type):
        return {f.name: _plain(getattr(value, f.name)) for f in dataclasses.fields(value)}
    if isinstance(value, BaseModel):
        return _plain(value.model_dump(mode="python"))
    if isinstance(value, Sequence) and not isinstance(value, str):
        return [_plain(v) for v in value]
    if value is None or isinstance(value, bool | int | str):
        return value
    return repr(value)


def trial_key(inputs: Mapping[str, Any]) -> str:
    """The key of a trial: SHA-256 of its ``inputs`` (every value its numbers depend on;
    [`qprender.app.study.runner.trial_inputs()`][qprender.app.study.runner.trial_inputs]) and of
    `code_fingerprint()`."""
    text = json.dumps({"code": code_fingerprint(), "inputs": _plain(inputs)},
                      sort_keys=True, separators=(",", ":"))
    return hashlib.sha256(text.encode()).hexdigest()


class TrialStore:
    """The finished trials of the studies written into one output folder.

    Args:
        out: the study's output folder; the trials go to ``out/trials/``.
    """

    def __init__(self, out: Path) -> None:
        self.folder = out / FOLDER

    def path(self, key: str) -> Path:
        """The file of the trial ``key``."""
        return self.folder / f"{key}.pickle"

    def count(self, keys: Sequence[str]) -> int:
        """How many of ``keys`` are stored."""
        return sum(self.path(k).is_file() for k in keys)

    def load(self, key: str) -> TaskResult | None:
        """The stored trial ``key``, or ``None`` when there is none (or its file cannot be
        read: it is then run again, and stored anew)."""
        path = self.path(key)
        try:
            with path.open("rb") as fh:
                result = pickle.load(fh)  # this machine's own store (module doc)
        except (OSError, EOFError, pickle.UnpicklingError, AttributeError, ImportError,
                TypeError, ValueError):
            return None
        return result if isinstance(result, TaskResult) else None

    def save(self, key: str, result: TaskResult) -> None:
        """Store a finished trial (atomically: a stop during the write leaves no file)."""
        self.folder.mkdir(parents=True, exist_ok=True)
        with atomic_path(self.path(key)) as tmp, tmp.open("wb") as fh:
            pickle.dump(result, fh, protocol=pickle.HIGHEST_PROTOCOL)

    @property
    def partial(self) -> bool:
        """Whether the folder's report is a partial one (a stopped study's)."""
        return (self.folder / PARTIAL_MARK).is_file()

    def mark_partial(self, partial: bool) -> None:
        """Say whether the report beside the store is partial."""
        mark = self.folder / PARTIAL_MARK
        if partial:
            self.folder.mkdir(parents=True, exist_ok=True)
            mark.write_text("the report beside this folder is partial: rerun the same "
                            "command to resume\n", encoding="utf-8")
        else:
            mark.unlink(missing_ok=True)

    def clear(self) -> None:
        """Forget every stored trial."""
        shutil.rmtree(self.folder, ignore_errors=True)
