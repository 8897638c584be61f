"""Where a command writes (qprender.outputs): the checks before the work, and atomic
writes that never leave half a file under the final name."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

from qprender.errors import OutputPathError, QPRenderError
from qprender.outputs import (
    PARTIAL,
    atomic_path,
    output_file,
    output_folder,
    save_figure,
    write_csv,
    write_text,
)


def test_a_file_output_is_checked_before_the_work(tmp_path: Path) -> None:
    (tmp_path / "there.txt").write_text("kept")
    (tmp_path / "folder").mkdir()
    with pytest.raises(OutputPathError, match=r"^--log: .*there\.txt exists \(--force"):
        output_file(tmp_path / "there.txt", "--log")
    assert output_file(tmp_path / "there.txt", "--log", force=True) == tmp_path / "there.txt"
    assert (tmp_path / "there.txt").read_text() == "kept"  # a check writes nothing
    with pytest.raises(OutputPathError, match="is a folder; give a file name"):
        output_file(tmp_path / "folder", "--csv", force=True)
    with pytest.raises(OutputPathError, match=r"there\.txt is a file, not a folder"):
        output_file(tmp_path / "there.txt" / "x.csv", "--csv")  # under a file
    new = output_file(tmp_path / "a" / "b" / "x.csv", "--csv")
    assert new.parent.is_dir() and not new.exists()  # the folder made, the file not
    assert list(new.parent.iterdir()) == []  # the probe removed itself


def test_a_folder_output_is_checked_before_the_work(tmp_path: Path) -> None:
    (tmp_path / "file").write_text("")
    with pytest.raises(OutputPathError, match=r"^--out: .*file is a file, not a folder"):
        output_folder(tmp_path / "file", "--out")
    study = tmp_path / "study"
    study.mkdir()
    (study / "summary.md").write_text("old")
    (study / "metrics.csv").write_text("old")
    with pytest.raises(OutputPathError, match=r"already holds summary\.md and 1 more of its "
                                              r"files \(--force to overwrite them\)"):
        output_folder(study, "--out", ("summary.md", "metrics.csv", "ttests.csv"))
    assert output_folder(study, "--out", ("summary.md",), force=True) == study
    assert output_folder(study, "--out", ("other.md",)) == study  # nothing to overwrite
    assert output_folder(tmp_path / "new" / "deep", "--out").is_dir()
    assert issubclass(OutputPathError, QPRenderError) and issubclass(OutputPathError, OSError)


def test_an_unwritable_folder_is_refused(tmp_path: Path,
                                         monkeypatch: pytest.MonkeyPatch) -> None:
    """A folder that takes no file (here a probe that fails as a read-only or full file
    system makes it fail; root ignores permission bits, so chmod cannot show it)."""
    import tempfile

    def refuse(*args: object, **kwargs: object) -> None:
        raise PermissionError(13, "Permission denied")

    monkeypatch.setattr(tempfile, "NamedTemporaryFile", refuse)
    with pytest.raises(OutputPathError, match=r"^--out: cannot write into .*: Permission "
                                              "denied$"):
        output_folder(tmp_path, "--out")


def test_an_interrupted_write_leaves_the_old_file_and_no_partial_one(tmp_path: Path) -> None:
    target = tmp_path / "summary.md"
    target.write_text("the old summary")
    with pytest.raises(KeyboardInterrupt), atomic_path(target) as tmp:
        tmp.write_text("half a new su")
        raise KeyboardInterrupt  # Ctrl-C in the middle of the write
    assert target.read_text() == "the old summary"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["summary.md"]
    write_text(target, "the new summary")
    assert target.read_text() == "the new summary"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["summary.md"]


def test_a_partial_file_is_hidden_beside_its_target_and_follows_the_umask(
        tmp_path: Path) -> None:
    target = tmp_path / "metrics.csv"
    with atomic_path(target) as tmp:
        assert tmp.parent == tmp_path and tmp.name.startswith(".metrics.csv.")
        assert tmp.name.endswith(PARTIAL) and not target.exists()
        tmp.write_text("a\n")
    old = os.umask(0o022)
    os.umask(old)
    assert target.stat().st_mode & 0o777 == 0o666 & ~old  # not mkstemp's 0600


def test_csv_and_figures_are_written_whole(tmp_path: Path) -> None:
    write_csv(tmp_path / "t.csv", [{"a": 1, "b": 2.5}, {"a": 3, "b": float("nan")}])
    assert (tmp_path / "t.csv").read_text().splitlines() == ["a,b", "1,2.5", "3,nan"]
    write_csv(tmp_path / "empty.csv", [])
    assert not (tmp_path / "empty.csv").exists()
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots()
    ax.plot([0, 1], [0, 1])
    save_figure(fig, tmp_path / "f.png", dpi=50)
    plt.close(fig)
    assert (tmp_path / "f.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["f.png", "t.csv"]
