"""Where a command writes: checked before the work, written atomically after it.

Every command that writes files (``study``, ``bench``, ``run --log``, ``export``,
``recover``, ``calibrate``) checks its destination first with `output_file()` or
`output_folder()`: the folder can be created and written into, a file is not where a
folder is meant (or the reverse), and nothing already there is overwritten unless the user
said ``--force``. So a bad path fails at once, with one line, before minutes of work.

The files themselves are written through `atomic_path()`: into a temporary file in
the same folder, renamed over the final name only once complete (``os.replace``, atomic
on POSIX and Windows), so an interrupted write never leaves half a file under the final
name.
"""

from __future__ import annotations

import contextlib
import csv
import os
import secrets
import tempfile
from collections.abc import Iterable, Iterator, Mapping, Sequence
from pathlib import Path
from typing import Any

from .errors import OutputPathError

#: The suffix of a file being written (before its rename), e.g. ``summary.md.partial``.
PARTIAL = ".partial"


def _probe(folder: Path, option: str) -> None:
    """Create ``folder`` (and its parents) and check that a file can be made in it."""
    if folder.exists() and not folder.is_dir():
        raise OutputPathError(option, f"{folder} is a file, not a folder")
    try:
        folder.mkdir(parents=True, exist_ok=True)
        with tempfile.NamedTemporaryFile(dir=folder, prefix=".qprender-probe-"):
            pass
    except OSError as exc:
        reason = exc.strerror or str(exc)
        raise OutputPathError(option, f"cannot write into {folder}: {reason}") from None


def output_file(path: Path, option: str, force: bool = False) -> Path:
    """Check that ``path`` can be written as a file: its folder exists or can be made and
    takes files, ``path`` is not a folder, and it does not exist unless ``force`` (a
    device or a pipe that is there, such as ``/dev/null``, is written to, not replaced).

    Args:
        path: the file to be written.
        option: how the user named it (``"--log"``), for the message.
        force: an existing file may be replaced.

    Returns:
        ``path``.

    Raises:
        OutputPathError: naming the option, the path and what is wrong.
    """
    if path.is_dir():
        raise OutputPathError(option, f"{path} is a folder; give a file name")
    if path.exists() and not path.is_file():  # a device or a pipe (/dev/null): written to
        if not os.access(path, os.W_OK):
            raise OutputPathError(option, f"cannot write to {path}: Permission denied")
        return path
    if path.exists() and not force:
        raise OutputPathError(option, f"{path} exists (--force to overwrite it)")
    _probe(path.parent, option)
    return path


def output_folder(path: Path, option: str, writes: Iterable[str] = (),
                  force: bool = False) -> Path:
    """Check that ``path`` can be the folder of a command's files: it is a folder or can be
    made one, it takes files, and none of the names it will write (``writes``) is there
    already unless ``force``.

    Raises:
        OutputPathError: naming the option, the path and what is wrong (the first name
            that would be overwritten, and how many).
    """
    _probe(path, option)
    there = [name for name in writes if (path / name).exists()]
    if there and not force:
        more = f" and {len(there) - 1} more of its files" if len(there) > 1 else ""
        raise OutputPathError(option, f"{path} already holds {there[0]}{more} "
                                      "(--force to overwrite them)")
    return path


@contextlib.contextmanager
def atomic_path(path: Path) -> Iterator[Path]:
    """A temporary path beside ``path`` to write the whole file to; renamed to ``path``
    when the block ends without an exception, removed when it raises.

    Example:
        >>> with atomic_path(Path("out.csv")) as tmp:  # doctest: +SKIP
        ...     tmp.write_text("a,b\\n1,2\\n")
    """
    # a fresh name the writer creates itself (mkstemp's file would keep mode 0600 through
    # the rename, where a file written in place follows the umask)
    tmp = path.with_name(f".{path.name}.{os.getpid()}-{secrets.token_hex(4)}{PARTIAL}")
    try:
        yield tmp
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(OSError):
            tmp.unlink()
        raise


def write_text(path: Path, text: str) -> None:
    """``path.write_text(text)`` (UTF-8), atomically (`atomic_path()`)."""
    with atomic_path(path) as tmp:
        tmp.write_text(text, encoding="utf-8")


def write_csv(path: Path, rows: Sequence[Mapping[str, Any]]) -> None:
    """The rows as CSV, one column per key of the first row (nothing when there are no
    rows), atomically (`atomic_path()`)."""
    if not rows:
        return
    with atomic_path(path) as tmp, tmp.open("w", newline="", encoding="utf-8") as fh:
        writer = csv.DictWriter(fh, fieldnames=list(rows[0]))
        writer.writeheader()
        writer.writerows(rows)


def save_figure(figure: Any, path: Path, dpi: int) -> None:
    """A matplotlib figure saved to ``path`` (its format from the suffix), atomically
    (`atomic_path()`)."""
    with atomic_path(path) as tmp:
        figure.savefig(tmp, dpi=dpi, format=path.suffix.lstrip(".") or "png")
