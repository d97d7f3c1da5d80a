"""Tests of rrc_rrs_pin.outputs: atomic writes, exact CSV, strict JSON, clear errors."""

from __future__ import annotations

import json
import os
import stat

import numpy as np
import pytest

from rrc_rrs_pin.errors import ParameterError, ClosedLoopError
from rrc_rrs_pin.outputs import (
    OutputError,
    atomic_open,
    atomic_write,
    ensure_directory,
    read_csv,
    write_csv,
    write_json,
)


class WriterFailed(Exception):
    """Raised on purpose by a writer, to test what a failing write leaves behind."""


def _failing_writer(handle):
    handle.write("half of the content")
    raise WriterFailed("the writer broke halfway")


def test_atomic_write_writes_the_content(tmp_path):
    """A successful write leaves exactly the written content and no temporary file."""
    path = atomic_write(tmp_path / "a.txt", lambda f: f.write("line 1\nline 2\n"))
    assert path == tmp_path / "a.txt"
    assert path.read_text() == "line 1\nline 2\n"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a.txt"]


def test_atomic_write_binary_mode(tmp_path):
    """binary=True writes bytes unchanged."""
    payload = bytes(range(256))
    atomic_write(tmp_path / "b.bin", lambda f: f.write(payload), binary=True)
    assert (tmp_path / "b.bin").read_bytes() == payload


def test_failing_writer_leaves_no_file_and_no_temporary(tmp_path):
    """A writer that raises leaves neither the target nor a temporary file, and its error propagates."""
    with pytest.raises(WriterFailed):
        atomic_write(tmp_path / "never.csv", _failing_writer)
    assert list(tmp_path.iterdir()) == []


def test_failing_writer_leaves_an_existing_file_untouched(tmp_path):
    """A writer that raises over an existing file leaves its old content and nothing else."""
    path = tmp_path / "keep.csv"
    path.write_text("old content\n")
    before = path.stat()
    with pytest.raises(WriterFailed):
        atomic_write(path, _failing_writer)
    assert path.read_text() == "old content\n"
    assert path.stat().st_ino == before.st_ino, "the old file must not even be replaced"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["keep.csv"]


def test_interrupt_inside_atomic_open_cleans_up(tmp_path):
    """A KeyboardInterrupt inside the with-block also removes the temporary file."""
    with pytest.raises(KeyboardInterrupt):
        with atomic_open(tmp_path / "x.txt") as handle:
            handle.write("partial")
            raise KeyboardInterrupt
    assert list(tmp_path.iterdir()) == []


def test_atomic_write_replaces_an_existing_file(tmp_path):
    """A successful write replaces the old content completely."""
    path = tmp_path / "r.txt"
    path.write_text("a much longer old content that must not survive\n")
    atomic_write(path, lambda f: f.write("new\n"))
    assert path.read_text() == "new\n"


def test_replacement_is_a_new_file_not_an_overwrite(tmp_path):
    """A reader that opened the old file keeps reading the old content: the file is swapped, not rewritten."""
    path = tmp_path / "summary.json"
    path.write_text("old content\n")
    with open(path) as reader:
        atomic_write(path, lambda f: f.write("new content\n"))
        assert reader.read() == "old content\n"
    assert path.read_text() == "new content\n"


def test_new_file_gets_the_umask_permissions_not_0600(tmp_path):
    """The final file has the mode a plain open() would give (0666 & ~umask), unlike a tempfile's 0600."""
    umask = os.umask(0)
    os.umask(umask)
    path = atomic_write(tmp_path / "mode.txt", lambda f: f.write("x"))
    assert stat.S_IMODE(path.stat().st_mode) == 0o666 & ~umask


def test_folder_under_a_regular_file_raises_output_error(tmp_path):
    """A path whose 'folder' is a regular file raises a one-line OutputError naming the path.

    Tests run as root, which may write anywhere, so a path through a regular
    file is the reliable way to get an unwritable folder.
    """
    (tmp_path / "afile").write_text("I am a file, not a folder\n")
    target = tmp_path / "afile" / "x.csv"
    with pytest.raises(OutputError) as caught:
        write_csv(target, {"t": [0.0, 1.0]})
    error = caught.value
    assert isinstance(error, ClosedLoopError) and isinstance(error, OSError)
    assert str(target) in str(error)
    assert "\n" not in str(error)
    assert error.path == target
    assert (tmp_path / "afile").read_text() == "I am a file, not a folder\n"


def test_missing_folder_raises_output_error(tmp_path):
    """Writing into a folder that does not exist raises OutputError; the folder is not created."""
    target = tmp_path / "missing" / "s.json"
    with pytest.raises(OutputError, match="missing"):
        write_json(target, {"a": 1})
    assert not (tmp_path / "missing").exists()


def test_target_that_is_a_folder_raises_output_error_and_cleans_up(tmp_path):
    """When the final rename fails (the target is a folder), OutputError is raised and no temporary is left."""
    (tmp_path / "out.csv").mkdir()
    with pytest.raises(OutputError, match="out.csv"):
        write_csv(tmp_path / "out.csv", {"t": [0.0]})
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out.csv"]
    assert list((tmp_path / "out.csv").iterdir()) == []


def test_ensure_directory_creates_parents_and_rejects_a_file(tmp_path):
    """ensure_directory makes nested folders, and raises OutputError where a file blocks the way."""
    folder = ensure_directory(tmp_path / "a" / "b")
    assert folder.is_dir()
    assert ensure_directory(folder) == folder  # existing folder: fine
    (tmp_path / "afile").write_text("")
    with pytest.raises(OutputError, match="afile"):
        ensure_directory(tmp_path / "afile" / "sub")


def test_csv_header_and_exact_round_trip(tmp_path):
    """The header is the given names in order, and every float reads back bit-for-bit."""
    rng = np.random.default_rng(20251211)
    t = np.linspace(0.0, 20.0, 41)
    x = rng.normal(size=41) * 10.0 ** rng.integers(-12, 12, size=41)
    columns = {"t": t, "x_p": x, "z_p": -x / 3.0}
    path = write_csv(tmp_path / "trajectory.csv", columns)
    lines = path.read_text().splitlines()
    assert lines[0] == "t,x_p,z_p"
    assert len(lines) == 42
    back = read_csv(path)
    assert list(back) == ["t", "x_p", "z_p"]
    for name, values in columns.items():
        np.testing.assert_array_equal(back[name], values)
        # Bit-for-bit, not merely close: the text must reparse to the same double.
        assert all(float(a).hex() == float(b).hex() for a, b in zip(back[name], values))


def test_csv_keeps_signs_and_hard_values(tmp_path):
    """Negative zero, subnormals and extremes survive the CSV unchanged."""
    values = np.array([-0.0, 5e-324, -1.7976931348623157e308, 0.1, 1.0 / 3.0])
    write_csv(tmp_path / "hard.csv", ["J12"], values[:, None])
    back = read_csv(tmp_path / "hard.csv")["J12"]
    assert [v.hex() for v in back.tolist()] == [v.hex() for v in values.tolist()]


def test_csv_header_with_2d_data(tmp_path):
    """A header plus an (N, k) array writes the same file as the equivalent mapping."""
    data = np.arange(12.0).reshape(4, 3) / 7.0
    write_csv(tmp_path / "a.csv", ["t", "tau1", "tau2"], data)
    write_csv(tmp_path / "b.csv", {"t": data[:, 0], "tau1": data[:, 1], "tau2": data[:, 2]})
    assert (tmp_path / "a.csv").read_text() == (tmp_path / "b.csv").read_text()


@pytest.mark.parametrize(
    ("columns", "data", "match"),
    [
        ({"t": [0.0, 1.0], "x": [0.0]}, None, "same length"),
        ({"t": [[0.0, 1.0]]}, None, "1-D"),
        ({"a,b": [0.0]}, None, "commas"),
        (["t", "x"], np.zeros((3, 3)), r"\(N, 2\)"),
        (["t", "t"], np.zeros((3, 2)), "unique"),
        ({}, None, "at least one column"),
        (["t"], None, "mapping"),
    ],
)
def test_csv_rejects_malformed_tables(tmp_path, columns, data, match):
    """Mismatched lengths, bad names or shapes raise ParameterError, and no file appears."""
    with pytest.raises(ParameterError, match=match):
        write_csv(tmp_path / "bad.csv", columns, data)
    assert list(tmp_path.iterdir()) == []


def test_csv_rejects_nan_naming_column_and_row(tmp_path):
    """A NaN is refused with a message naming its column and row, and nothing is written."""
    with pytest.raises(ParameterError, match=r"'tau2'.*row 2"):
        write_csv(tmp_path / "nan.csv", {"tau1": [1.0, 2.0, 3.0], "tau2": [1.0, 2.0, np.nan]})
    assert list(tmp_path.iterdir()) == []


def test_json_round_trip_with_numpy_values(tmp_path):
    """Numpy scalars and arrays are written as plain JSON numbers and lists, with a final newline."""
    obj = {"samples": np.int64(3), "E1": np.float32(0.5), "theta1": np.array([0.25, 1.5]), "mode": "RRR"}
    path = write_json(tmp_path / "summary.json", obj)
    text = path.read_text()
    assert text.endswith("}\n")
    assert json.loads(text) == {"samples": 3, "E1": 0.5, "theta1": [0.25, 1.5], "mode": "RRR"}


def test_json_refuses_nan_and_leaves_the_old_file(tmp_path):
    """NaN is not strict JSON: ParameterError, and an existing file keeps its content."""
    path = tmp_path / "summary.json"
    path.write_text('{"old": true}\n')
    with pytest.raises(ParameterError, match="summary.json"):
        write_json(path, {"E1": float("nan")})
    assert path.read_text() == '{"old": true}\n'
    assert sorted(p.name for p in tmp_path.iterdir()) == ["summary.json"]


def test_atomic_open_rejects_other_modes(tmp_path):
    """Only 'w' and 'wb' make sense for a whole-file atomic write."""
    with pytest.raises(ParameterError, match="'a'"):
        with atomic_open(tmp_path / "x", "a"):
            pass
    assert list(tmp_path.iterdir()) == []


# --------------------------------------------------------------------------- output sets

from rrc_rrs_pin.outputs import CsvStream, OutputSet  # noqa: E402


def _write_set(folder, text: str, names=("a.txt", "b.txt")) -> None:
    with OutputSet(folder, list(names)) as staged:
        for name in names:
            staged.path(name).write_text(f"{name}: {text}")


def test_output_set_moves_complete_files_into_place_and_leaves_nothing_else(tmp_path):
    """On success every file is in the folder with its content, and no staging folder remains."""
    _write_set(tmp_path / "new" / "out", "one")
    assert sorted(p.name for p in (tmp_path / "new" / "out").iterdir()) == ["a.txt", "b.txt"]
    assert (tmp_path / "new" / "out" / "b.txt").read_text() == "b.txt: one"


def test_output_set_failing_midway_keeps_the_previous_set(tmp_path):
    """An exception after one of two files is written leaves the old set byte-identical and no temporary."""
    _write_set(tmp_path, "old")
    before = {p.name: p.read_bytes() for p in tmp_path.iterdir()}
    with pytest.raises(WriterFailed):
        with OutputSet(tmp_path, ["a.txt", "b.txt"]) as staged:
            staged.path("a.txt").write_text("new")
            raise WriterFailed("halfway")
    assert {p.name: p.read_bytes() for p in tmp_path.iterdir()} == before


def test_output_set_with_a_missing_file_replaces_nothing(tmp_path):
    """Leaving the block without writing every declared file is an OutputError; the old set stays."""
    _write_set(tmp_path, "old")
    with pytest.raises(OutputError, match="misses b.txt"):
        with OutputSet(tmp_path, ["a.txt", "b.txt"]) as staged:
            staged.path("a.txt").write_text("new")
    assert (tmp_path / "a.txt").read_text() == "a.txt: old"


def test_output_set_checks_destinations_before_the_block_runs(tmp_path):
    """A folder in a file's place, or a folder under a regular file, fails on entering: the block never runs."""
    (tmp_path / "b.txt").mkdir()
    ran = []
    with pytest.raises(OutputError, match="b.txt: a folder of that name is in the way"):
        with OutputSet(tmp_path, ["a.txt", "b.txt"]):
            ran.append(True)
    (tmp_path / "file").write_text("x")
    with pytest.raises(OutputError, match="is not a folder"):
        with OutputSet(tmp_path / "file" / "out", ["a.txt"]):
            ran.append(True)
    with pytest.raises(OutputError, match="MB are free"):
        with OutputSet(tmp_path / "big", ["a.txt"], needed_bytes=10**18):
            ran.append(True)
    assert ran == [] and not (tmp_path / "big").exists()


def test_output_set_is_locked_against_a_second_writer(tmp_path):
    """While one set is open on a folder, a second one on it fails at once; after it closes, it works."""
    with OutputSet(tmp_path, ["a.txt"]) as staged:
        staged.path("a.txt").write_text("first")
        with pytest.raises(OutputError, match="another run is writing into"):
            OutputSet(tmp_path, ["a.txt"]).__enter__()
    _write_set(tmp_path, "second", names=("a.txt",))
    assert (tmp_path / "a.txt").read_text() == "a.txt: second"


def test_output_set_stages_extra_files_beside_themselves(tmp_path):
    """An extra destination in another folder is written with the set and only with it."""
    html = tmp_path / "elsewhere" / "page.html"
    with pytest.raises(WriterFailed):
        with OutputSet(tmp_path / "out", ["a.txt"], extra=[html]) as staged:
            staged.extra_path(html).write_text("page")
            raise WriterFailed("before the commit")
    assert not html.exists() and not (tmp_path / "out").exists() and not (tmp_path / "elsewhere").exists()
    with OutputSet(tmp_path / "out", ["a.txt"], extra=[html]) as staged:
        staged.path("a.txt").write_text("a")
        staged.extra_path(html).write_text("page")
    assert html.read_text() == "page" and [p.name for p in html.parent.iterdir()] == ["page.html"]


def test_csv_stream_equals_write_csv(tmp_path):
    """A CSV streamed in three chunks is byte-identical to write_csv of the whole table, and reads back exactly."""
    rng = np.random.default_rng(8)
    table = rng.normal(size=(50, 3)) * 10.0 ** rng.integers(-20, 20, size=(50, 3))
    write_csv(tmp_path / "whole.csv", ["a", "b", "c"], table)
    with open(tmp_path / "streamed.csv", "w") as handle:
        stream = CsvStream(handle, ["a", "b", "c"])
        for part in np.array_split(table, 3):
            stream.write(part)
    assert (tmp_path / "streamed.csv").read_bytes() == (tmp_path / "whole.csv").read_bytes()
    assert np.array_equal(np.column_stack(list(read_csv(tmp_path / "streamed.csv").values())), table)
    with pytest.raises(ParameterError, match="row 51"):
        stream.write(np.array([[0.0, 1.0, 2.0], [np.nan, 0.0, 0.0]]))


# --------------------------------------------------------------------------- owners, stale staging, rollback

from rrc_rrs_pin.outputs import MARKER  # noqa: E402


def _snapshot(folder):
    """{relative path: bytes} of every file under ``folder``, hidden ones included."""
    return {str(p.relative_to(folder)): p.read_bytes() for p in sorted(folder.rglob("*")) if p.is_file()}


def _owned_set(folder, command, text, names=("a.txt", "b.txt")):
    with OutputSet(folder, list(names), command=command) as staged:
        for name in names:
            staged.path(name).write_text(f"{name}: {text}")


def test_a_folder_of_another_command_is_refused_and_its_own_is_reused(tmp_path):
    """The marker names the owner: another command is refused before the block runs; the owner writes again."""
    _owned_set(tmp_path, "run", "old")
    assert json.loads((tmp_path / MARKER).read_text()) == {"command": "run", "files": ["a.txt", "b.txt"]}
    before = _snapshot(tmp_path)
    ran = []
    with pytest.raises(OutputError, match="holds the outputs of 'rrc-rrs-pin run', not of 'rrc-rrs-pin gains'"):
        with OutputSet(tmp_path, ["a.txt"], command="gains"):
            ran.append(True)
    assert ran == [] and _snapshot(tmp_path) == before
    _owned_set(tmp_path, "run", "new")
    assert (tmp_path / "a.txt").read_text() == "a.txt: new"


def test_files_of_the_previous_set_that_the_new_one_lacks_are_removed(tmp_path):
    """A set of unnamed files (a study) replaces the whole previous set, not just the files of the same names."""
    with OutputSet(tmp_path, None, command="study workspace") as staged:
        (staged.staging / "slice_1.png").write_text("1")
        (staged.staging / "slice_2.png").write_text("2")
    with OutputSet(tmp_path, None, command="study workspace") as staged:
        (staged.staging / "slice_1.png").write_text("one")
    assert sorted(p.name for p in tmp_path.iterdir()) == [MARKER, "slice_1.png"]
    assert staged.destinations() == [tmp_path / "slice_1.png"]


def test_stale_staging_of_a_killed_set_is_removed_under_the_lock(tmp_path):
    """A .staging-* folder and parked temporaries left by a SIGKILL vanish at the next set."""
    (tmp_path / ".staging-dead").mkdir()
    (tmp_path / ".staging-dead" / "a.txt").write_text("half")
    (tmp_path / ".a.txt.1234.old.tmp").write_text("parked")
    (tmp_path / "keep.txt").write_text("not ours")
    _owned_set(tmp_path, "run", "new")
    assert sorted(p.name for p in tmp_path.iterdir()) == [MARKER, "a.txt", "b.txt", "keep.txt"]


def test_an_extra_file_naming_a_file_of_the_set_is_refused(tmp_path):
    """--html out/summary.json must not replace the data with the animation."""
    _owned_set(tmp_path, "run", "old")
    before = _snapshot(tmp_path)
    for clash in ("a.txt", MARKER):
        with pytest.raises(OutputError, match="is a file of the output set"):
            with OutputSet(tmp_path, ["a.txt", "b.txt"], command="run", extra=[tmp_path / "x" / ".." / clash]):
                pass
    assert _snapshot(tmp_path) == before


def test_a_folder_appearing_at_a_destination_before_the_commit_rolls_back(tmp_path):
    """The destinations are checked again at the commit; the previous set stays byte-identical."""
    _owned_set(tmp_path, "run", "old")
    before = _snapshot(tmp_path)
    with pytest.raises(OutputError, match="b.txt: a folder of that name is in the way"):
        with OutputSet(tmp_path, ["a.txt", "b.txt"], command="run") as staged:
            staged.path("a.txt").write_text("new")
            staged.path("b.txt").write_text("new")
            (tmp_path / "b.txt").unlink()
            (tmp_path / "b.txt").mkdir()
    (tmp_path / "b.txt").rmdir()
    after = _snapshot(tmp_path)
    assert after == {k: v for k, v in before.items() if k != "b.txt"}
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".staging") or p.name.endswith(".tmp")]


def test_a_rename_failing_midway_puts_every_old_file_back(tmp_path, monkeypatch):
    """The second move of the commit fails: the first file moved is undone, the old inodes are back."""
    _owned_set(tmp_path, "run", "old")
    before, inode = _snapshot(tmp_path), (tmp_path / "a.txt").stat().st_ino
    real_replace, calls = os.replace, []

    def failing_replace(source, destination):
        calls.append(destination)
        if len(calls) == 2:
            raise OSError(28, "No space left on device", str(destination))
        return real_replace(source, destination)

    monkeypatch.setattr(os, "replace", failing_replace)
    with pytest.raises(OutputError, match="No space left on device; the previous outputs were put back unchanged"):
        with OutputSet(tmp_path, ["a.txt", "b.txt"], command="run") as staged:
            staged.path("a.txt").write_text("new")
            staged.path("b.txt").write_text("new")
    monkeypatch.setattr(os, "replace", real_replace)
    assert _snapshot(tmp_path) == before and (tmp_path / "a.txt").stat().st_ino == inode
    assert sorted(p.name for p in tmp_path.iterdir()) == [MARKER, "a.txt", "b.txt"]


def test_a_resumable_set_marks_its_folder_on_entering(tmp_path):
    """A sweep writes into its folder as it goes: the marker is there even if it is interrupted."""
    with pytest.raises(KeyboardInterrupt):
        with OutputSet(tmp_path, None, command="study sweep", resume=True):
            (tmp_path / "results.jsonl").write_text("{}\n")
            raise KeyboardInterrupt
    assert json.loads((tmp_path / MARKER).read_text())["command"] == "study sweep"
    assert (tmp_path / "results.jsonl").read_text() == "{}\n"
    with pytest.raises(OutputError, match="holds the outputs of 'rrc-rrs-pin study sweep'"):
        with OutputSet(tmp_path, ["a.txt"], command="run"):
            pass


def test_a_resumable_set_that_fails_before_writing_leaves_no_claim(tmp_path):
    """A sweep refused at once (a bad study file) neither creates its folder nor marks an existing one."""
    for folder in (tmp_path / "new", tmp_path):
        with pytest.raises(WriterFailed):
            with OutputSet(folder, None, command="study sweep", resume=True):
                raise WriterFailed("bad study file")
    assert list(tmp_path.iterdir()) == []
