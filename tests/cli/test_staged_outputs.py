"""scripts/staged_outputs.py on its own: all outputs or none, whatever rename fails."""
from __future__ import annotations

import os
from pathlib import Path

import pytest

from scripts.staged_outputs import OutputError, OutputSet


def listing(folder: Path) -> dict[str, bytes]:
    return {str(p.relative_to(folder)): p.read_bytes() for p in sorted(folder.rglob("*")) if p.is_file()}


def staged_set(tmp_path: Path, names: list[str], input_path: Path | None = None) -> OutputSet:
    """Plan and reserve outputs (option, file name) and write each staged file's new bytes."""
    options = ["--output", "--report", "--render"]
    outputs = OutputSet.plan([(options[i], str(tmp_path / n)) for i, n in enumerate(names)],
                             str(input_path) if input_path else None)
    outputs.reserve()
    for output in outputs.outputs:
        Path(output.staged).write_bytes(b"new " + os.path.basename(output.target).encode())
    return outputs


def test_commit_puts_every_output_in_place_and_keeps_modes(tmp_path):
    (tmp_path / "r.json").write_bytes(b"old report")
    (tmp_path / "r.json").chmod(0o600)
    outputs = staged_set(tmp_path, ["b.blend", "r.json", "p.png"])
    outputs.commit()
    outputs.finish()
    assert listing(tmp_path) == {"b.blend": b"new b.blend", "r.json": b"new r.json", "p.png": b"new p.png"}
    assert (tmp_path / "r.json").stat().st_mode & 0o777 == 0o600


def test_a_failing_rename_undoes_the_ones_before(tmp_path, monkeypatch):
    (tmp_path / "b.blend").write_bytes(b"old blend")
    (tmp_path / "b.blend1").write_bytes(b"older blend")
    (tmp_path / "r.json").write_bytes(b"old report")
    before = listing(tmp_path)
    outputs = staged_set(tmp_path, ["b.blend", "r.json", "p.png"])
    real_rename, calls = os.rename, []

    def rename(source, destination):
        calls.append(destination)
        if destination.endswith("p.png"):
            raise PermissionError(13, "Permission denied")
        real_rename(source, destination)

    monkeypatch.setattr(os, "rename", rename)
    with pytest.raises(OutputError, match="--render .*p.png.*Permission denied"):
        outputs.commit()
    monkeypatch.undo()
    # blend1 aside, blend -> blend1, staged -> blend, report aside, staged -> report, then the render fails
    assert [c.endswith("p.png") for c in calls[:6]] == [False] * 5 + [True]  # then the 5 undone
    assert listing(tmp_path) == before


def test_replaced_blend_becomes_blend1_as_blender_does(tmp_path):
    (tmp_path / "b.blend").write_bytes(b"old blend")
    (tmp_path / "b.blend1").write_bytes(b"older blend")
    outputs = staged_set(tmp_path, ["b.blend"], input_path=tmp_path / "b.blend")
    outputs.commit()
    outputs.finish()
    assert listing(tmp_path) == {"b.blend": b"new b.blend", "b.blend1": b"old blend"}


def test_undo_after_a_whole_commit(tmp_path):
    (tmp_path / "b.blend").write_bytes(b"old blend")
    before = listing(tmp_path)
    outputs = staged_set(tmp_path, ["b.blend", "r.json"])
    outputs.commit()
    outputs.undo()
    assert listing(tmp_path) == before


def test_discard_removes_staged_files_what_blender_leaves_beside_them_and_new_folders(tmp_path):
    outputs = staged_set(tmp_path, ["new/deeper/b.blend"])
    staged = outputs.outputs[0].staged
    Path(staged + "@").write_bytes(b"half a save")
    outputs.discard()
    assert list(tmp_path.iterdir()) == []


def test_plan_refuses_one_file_under_two_names(tmp_path):
    (tmp_path / "real.json").write_text("x")
    (tmp_path / "link.json").symlink_to(tmp_path / "real.json")
    with pytest.raises(OutputError, match="same file"):
        OutputSet.plan([("--report", str(tmp_path / "real.json")), ("--render", str(tmp_path / "link.json"))])
    with pytest.raises(OutputError, match="same file"):
        OutputSet.plan([("--output", str(tmp_path / "a.blend")), ("--report", str(tmp_path / "sub" / ".." / "a.blend"))])


def test_plan_refuses_the_input_for_anything_but_the_blend(tmp_path):
    source = tmp_path / "in.blend"
    source.write_bytes(b"BLENDER")
    with pytest.raises(OutputError, match="input file"):
        OutputSet.plan([("--report", str(source))], str(source))
    assert OutputSet.plan([("--output", str(source))], str(source)).outputs[0].backup == str(source) + "1"


def test_reserve_failure_leaves_nothing(tmp_path):
    (tmp_path / "file").write_text("not a folder")
    outputs = OutputSet.plan([("--output", str(tmp_path / "new" / "b.blend")),
                              ("--report", str(tmp_path / "file" / "r.json"))])
    with pytest.raises(OutputError, match="--report .*Not a directory"):
        outputs.reserve()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["file"]


def test_plan_survives_a_round_trip(tmp_path):
    outputs = OutputSet.plan([("--output", str(tmp_path / "b.blend"))])
    assert OutputSet.from_dict(outputs.to_dict()) == outputs
