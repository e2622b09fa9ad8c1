"""scripts/bake.py --preview-dir: each preview of the bake as float EXRs for a pipeline that watches,
listed in previews.json and timed in the report's preview_seconds; refused before the bake where it
could mix with the user's files, and removed when the bake fails."""
from __future__ import annotations

import json

from bakecli import FAST, assert_refused

EXR_MAGIC = b"\x76\x2f\x31\x01"


def test_previews_are_written_listed_and_timed(work, scenes):
    source = work.copy(scenes, "box.blend")
    folder, report = work.root / "previews", work.root / "report.json"
    done = work.run(source, *FAST, "--preview-dir", folder, "--report", report)
    assert done.returncode == 0, done.stderr[-3000:]
    data = json.loads(report.read_text())
    listed = json.loads((folder / "previews.json").read_text())["previews"]
    assert listed and len(listed) == data["previews"] == len(data["preview_seconds"])
    assert listed[0]["phase"] == "Direct light"
    assert sorted(p.name for p in folder.iterdir()) == sorted([p["folder"] for p in listed] + ["previews.json"])
    baked = {o["name"] for o in data["objects"]}
    for preview in listed:
        files = sorted((folder / preview["folder"]).iterdir())
        assert len(files) == len(baked) and [f.name for f in files] == sorted(preview["files"])
        assert all(f.read_bytes()[:4] == EXR_MAGIC for f in files)
    seconds = data["preview_seconds"]
    assert seconds == sorted(seconds) and 0 < seconds[0] and seconds[-1] <= data["total_seconds"]


def test_a_folder_that_holds_files_is_refused_before_the_bake(work, scenes):
    source = work.copy(scenes, "box.blend")
    folder = work.root / "previews"
    folder.mkdir()
    (folder / "mine.txt").write_text("the user's")
    before = work.files()
    done = work.run(source, *FAST, "--preview-dir", folder, "--report", work.root / "report.json")
    assert_refused(done, before, work, "--preview-dir", "not empty")


def test_a_failed_bake_leaves_no_preview_folder(work, scenes):
    source = work.copy(scenes, "dark.blend")
    before = work.files()
    done = work.run(source, *FAST, "--preview-dir", work.root / "previews", "--report", work.root / "report.json")
    assert_refused(done, before, work)
