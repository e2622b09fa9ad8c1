"""scripts/bake.py as a pipeline runs it: a subprocess with the bpy module."""
from __future__ import annotations

import json
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[2]
SCRIPT = REPO / "scripts" / "bake.py"


def run(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, str(SCRIPT), *args], capture_output=True, text=True, timeout=300)


def test_demo_bake_writes_report_blend_and_render(tmp_path):
    report, output, render = tmp_path / "report.json", tmp_path / "demo.blend", tmp_path / "demo.png"
    done = run("--spacing", "0.25", "--texel-size", "0.25", "--threshold", "0.05", "--visibility", "on", "--report", str(report),
               "--output", str(output), "--render", str(render), "--samples", "2")
    assert done.returncode == 0, done.stderr
    data = json.loads(report.read_text())
    assert data["vpl_count"] > 0 and data["solve_method"] == "accelerated" and data["gathers"] > 0 and data["shots"] == 0
    assert any(e["name"] == "occlusion" and e["enabled"] and e["forced"] for e in data["effects"])
    names = {o["name"] for o in data["objects"]}
    assert {"Floor", "Light", "Tall Block", "Left Wall"} <= names
    assert all(o["image"] == "Radiosity Lightmap" and o["instancer"] is None for o in data["objects"])
    assert {a["status"] for a in data["accounts"]} == {"baked"}
    assert output.read_bytes()[:4] in (b"BLEN", b"\x28\xb5\x2f\xfd")  # plain or zstd-compressed
    assert render.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"

    # the saved file reopens baked: open it in a second process and look
    check = subprocess.run([sys.executable, "-c", (
        "import bpy, sys; import numpy as np; bpy.ops.wm.open_mainfile(filepath=sys.argv[1]);"
        "im = bpy.data.images['Radiosity Lightmap']; assert im.packed_file is not None and im.is_float;"
        "m = bpy.data.materials['White']; tag = 'radiosity_baker';"
        "assert [n for n in m.node_tree.nodes if n.type == 'GROUP' and n.node_tree.get(tag) == 'shader'];"
        "floor = bpy.data.objects['Floor']; assert floor.modifiers[-1].node_group.get(tag) == 'writer';"
        "name = floor.modifiers[-1].node_group['attribute'];"
        "ev = floor.evaluated_get(bpy.context.evaluated_depsgraph_get()).data;"
        "v = np.empty(len(ev.loops) * 3, dtype=np.float32); ev.attributes[name].data.foreach_get('vector', v);"
        "assert (v.reshape(-1, 3)[:, 2] == floor['radiosity_baker_id']).all();"
        "p = np.empty(len(im.pixels), dtype=np.float32); im.pixels.foreach_get(p);"
        "assert p.max() > 1.0, p.max()"), str(output)], capture_output=True, text=True, timeout=120)
    assert check.returncode == 0, check.stderr[-2000:]


def test_failure_is_one_line_and_writes_nothing(tmp_path):
    report = tmp_path / "report.json"
    done = run("--spacing", "0", "--report", str(report))
    assert done.returncode == 1
    lines = [line for line in done.stderr.splitlines() if line.strip()]
    assert lines[-1].startswith("radiosity bake failed:") and "spacing" in lines[-1]
    assert not report.exists()

    done = run(str(tmp_path / "missing.blend"), "--report", str(report))
    assert done.returncode == 1 and "no such file" in done.stderr
    assert not report.exists()


PROGRESS_LINE = re.compile(r"radiosity bake: (Preparing|Direct light|Bounces|Writing textures) (\d+)%"
                           r"(, about [0-9.]+ (s|min|h) left)? \((\d+) s in\)$")


def test_a_long_bake_prints_its_progress_on_stderr_unless_quiet(tmp_path):
    """A progress line every PROGRESS_EVERY (4) seconds, so never 5 s without one; a failure's line
    (here a Ctrl-C) comes last; --quiet prints none. The bake (16k elements, 23 s here) is stopped
    at its second line: long enough that a machine three times as fast still prints two."""
    process = subprocess.Popen([sys.executable, str(SCRIPT), "--spacing", "0.04", "--texel-size", "0.04", "--threshold", "1e-4",
                                "--report", str(tmp_path / "r.json")], stderr=subprocess.PIPE, stdout=subprocess.DEVNULL,
                               text=True)
    lines = []
    try:
        for line in process.stderr:
            lines.append(line.rstrip("\n"))
            if len(lines) == 2:
                process.send_signal(signal.SIGINT)
                break
        rest = process.stderr.read()
        process.wait(timeout=60)
    finally:
        process.kill()
    lines += [line for line in rest.splitlines() if line.strip()]
    assert process.returncode == 130, lines
    progress = [PROGRESS_LINE.match(line) for line in lines[:-1]]
    assert len(progress) >= 2 and all(progress), lines
    assert lines[-1].startswith("radiosity bake cancelled") and not PROGRESS_LINE.match(lines[-1])
    stamps = [int(match.group(5)) for match in progress]
    assert all(0 < later - earlier <= 5 for earlier, later in zip(stamps, stamps[1:])), stamps
    assert stamps[0] <= 5
    shares = [int(match.group(2)) for match in progress]
    assert shares == sorted(shares), shares
    assert not (tmp_path / "r.json").exists()

    quiet = subprocess.Popen([sys.executable, str(SCRIPT), "--spacing", "0.04", "--texel-size", "0.04", "--threshold", "1e-4", "--quiet"],
                             stderr=subprocess.PIPE, stdout=subprocess.PIPE, text=True)
    try:
        for line in quiet.stdout:  # the bake has begun: more than PROGRESS_EVERY of it, then Ctrl-C
            if "radiosity bake: baking" in line:
                break
        time.sleep(6.0)
        assert quiet.poll() is None, "the bake ended before a progress line was due"
        quiet.send_signal(signal.SIGINT)
        _, errors = quiet.communicate(timeout=60)
    finally:
        quiet.kill()
    assert quiet.returncode == 130 and len(errors.strip().splitlines()) == 1, errors
    assert "--quiet" in run("--help").stdout
