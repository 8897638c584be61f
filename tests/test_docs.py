"""Every code block of README.md and docs/ that is meant to run, run as a user would.

Sybil finds the fenced blocks. Each runs in a folder of its own (not the repository), in a
fresh interpreter or shell that imports the *installed* qprender (``python -I``: the
current folder is not on the path):

- ``python``: run; it fails on an exception. Each block stands alone (its own imports).
- ``sh``: run by bash with ``-euo pipefail``; every command must exit 0.
- ``yaml``: read by qprender's strict reader (YAML 1.2, no duplicate keys); a complete run
  configuration is also validated by ``qprender validate``, placed where the shipped
  configurations are (its relative paths resolve as theirs do).
- ``toml``: parsed.
- ``text``: shown, never run (synopses, program output).

A block that is meant to run but cannot here (it creates a virtual environment, installs a
package) is preceded by ``<!-- skip: next "why" -->``; the reason is checked to be there.
"""

from __future__ import annotations

import os
import re
import shutil
import subprocess
import sys
import unittest
from pathlib import Path

import pytest
from sybil import Example, Sybil
from sybil.parsers.markdown import CodeBlockParser, SkipParser

from qprender.control.summary import RunSummary
from qprender.resources import devices_dir
from qprender.yamlio import read_yaml

from .helpers import ROOT

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover - Python 3.10
    import tomli as tomllib

DOCUMENTS = sorted([ROOT / "README.md", *(ROOT / "docs").rglob("*.md"),
                    *(ROOT / "devices").glob("*/README.md")])
LANGUAGES = {"python", "sh", "yaml", "toml", "text"}
FENCE = re.compile(r"^ *```(.*)$", re.M)
SKIP = re.compile(r"<!-- skip: (\w+)(.*?)-->")
TIMEOUT_S = 600


def _environment() -> dict[str, str]:
    env = {k: v for k, v in os.environ.items() if not k.startswith("PYTHON")}
    env["PATH"] = os.pathsep.join((str(Path(sys.executable).parent), env.get("PATH", "")))
    env.update(COLUMNS="80", MPLBACKEND="Agg")
    return env


def _run(example: Example, argv: list[str]) -> str | None:
    folder: Path = example.namespace["folder"]
    done = subprocess.run(argv, cwd=folder, env=_environment(), capture_output=True,
                          text=True, timeout=TIMEOUT_S, check=False)
    if done.returncode != 0:
        return (f"exit {done.returncode}\n--- stdout\n{done.stdout[-3000:]}"
                f"\n--- stderr\n{done.stderr[-3000:]}")
    return None


def run_python(example: Example) -> str | None:
    return _run(example, [sys.executable, "-I", "-c", str(example.parsed)])


def run_shell(example: Example) -> str | None:
    return _run(example, ["bash", "-euo", "pipefail", "-c", str(example.parsed)])


def check_yaml(example: Example) -> str | None:
    folder: Path = example.namespace["folder"]
    configs = folder / "devices" / "index_finger" / "configs"
    if not configs.is_dir():
        shutil.copytree(devices_dir(), folder / "devices",
                        ignore=shutil.ignore_patterns("__pycache__"))
    path = configs / f"snippet-{example.line}.yaml"
    path.write_text(str(example.parsed), encoding="utf-8")
    data, _ = read_yaml(path)  # raises ConfigFileError: a duplicate key, a syntax error
    if isinstance(data, dict) and {"device", "strategy"} <= data.keys():
        return _run(example, [sys.executable, "-I", "-m", "qprender", "validate", str(path)])
    return None


def check_toml(example: Example) -> None:
    tomllib.loads(str(example.parsed))


SYBIL = Sybil(parsers=[
    CodeBlockParser("python", run_python),
    CodeBlockParser("sh", run_shell),
    CodeBlockParser("yaml", check_yaml),
    CodeBlockParser("toml", check_toml),
    SkipParser(),
])


def evaluate(path: Path, folder: Path) -> tuple[list[str], list[str]]:
    """Run every block of a page in ``folder``: the reasons of its documented skips, and
    its failures (one message each)."""
    document = SYBIL.parse(path)
    document.namespace["folder"] = folder
    skipped, failures = [], []
    for example in document:
        try:
            example.evaluate()
        except unittest.SkipTest as reason:  # a documented skip, not a skipped test
            skipped.append(str(reason))
        except Exception as error:  # each failure is reported, the page goes on
            failures.append(str(error))
    return skipped, failures


@pytest.mark.parametrize("path", DOCUMENTS, ids=lambda p: str(p.relative_to(ROOT)))
def test_every_runnable_block_runs(path: Path, tmp_path: Path) -> None:
    skipped, failures = evaluate(path, tmp_path)
    assert not failures, "\n\n".join(failures)
    assert all(reason.strip() for reason in skipped), skipped


@pytest.mark.parametrize("path", DOCUMENTS, ids=lambda p: str(p.relative_to(ROOT)))
def test_every_block_says_its_language(path: Path) -> None:
    """An untagged or unknown fence would be neither run nor shown as what it is."""
    text = path.read_text(encoding="utf-8")
    opening = FENCE.findall(text)[::2]  # fences alternate: opening, closing
    assert all(not f.strip() for f in FENCE.findall(text)[1::2]), "a closing fence has a tag"
    unknown = [lang for lang in opening if lang.strip() not in LANGUAGES]
    assert not unknown, f"{path.name}: fences tagged {unknown}; use one of {sorted(LANGUAGES)}"
    silent = [action for action, reason in SKIP.findall(text)
              if action != "end" and not reason.strip()]
    assert not silent, f"{path.name}: a skip without its reason"


def test_a_failing_block_fails_the_test(tmp_path: Path) -> None:
    """The evaluators report a failing command, a failing snippet and a bad YAML key."""
    page = tmp_path / "page.md"
    page.write_text("```python\nraise SystemExit('boom')\n```\n\n```sh\nfalse\n```\n\n"
                    "```yaml\na: 1\na: 2\n```\n\n"
                    "```yaml\ndevice: {kind: sim, description: ../device.yaml}\n"
                    "strategy: {name: warp}\n```\n", encoding="utf-8")
    _, failures = evaluate(page, tmp_path)
    assert len(failures) == 4, failures
    assert "boom" in failures[0] and "exit 1" in failures[1] and "given twice" in failures[2]
    assert "exit 2" in failures[3] and "strategy.name" in failures[3]


def test_the_snippets_of_docs_control_loop_run(tmp_path: Path,
                                               monkeypatch: pytest.MonkeyPatch) -> None:
    """The one call (its result) and the loop of one's own (its summary of 2000 steps),
    in a folder of their own (the one call writes a log)."""
    from qprender.app import RunResult

    monkeypatch.chdir(tmp_path)
    text = (ROOT / "docs" / "control-loop.md").read_text(encoding="utf-8")
    blocks = text.split("```python\n")[1:]
    assert len(blocks) == 2, "docs/control-loop.md: the one call and the loop's parts"
    one_call: dict[str, object] = {}
    exec(compile(blocks[0].split("```")[0], "docs/control-loop.md", "exec"), one_call)
    assert isinstance(one_call["result"], RunResult) and (tmp_path / "grasp.mcap").is_file()
    parts: dict[str, object] = {}
    exec(compile(blocks[1].split("```")[0], "docs/control-loop.md", "exec"), parts)
    summary = parts["summary"]
    assert isinstance(summary, RunSummary) and summary.steps == 2000


#: ``test_x.py::test_name`` in a page, and ``::test_name`` after it (the same file)
TEST_REFERENCE = re.compile(r"(test_\w+\.py)?::(test_\w+)")


def test_every_test_a_page_names_exists() -> None:
    """A page that cites a test as its evidence names one that exists (the tests moved
    when they came to mirror the code; two citations went stale unnoticed)."""
    defined: dict[str, set[str]] = {}
    for path in (ROOT / "tests").glob("test_*.py"):
        defined[path.name] = set(re.findall(r"^\s*def (test_\w+)", path.read_text(), re.M))
    missing, seen = [], 0
    for page in [ROOT / "README.md", *sorted((ROOT / "docs").rglob("*.md"))]:
        current = ""
        for file, name in TEST_REFERENCE.findall(page.read_text(encoding="utf-8")):
            current = file or current
            seen += 1
            if name not in defined.get(current, set()):
                missing.append(f"{page.relative_to(ROOT)}: {current}::{name}")
    assert seen >= 20 and missing == []
