"""scripts/bake.py as a pipeline runs it: a subprocess with the bpy module."""
from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[2]
SCRIPT = REPO / "scripts" / "bake.py"


def run(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, str(SCRIPT), *args], capture_output=True, text=True, timeout=300)


def test_demo_bake_writes_report_blend_and_render(tmp_path):
    report, output, render = tmp_path / "report.json", tmp_path / "demo.blend", tmp_path / "demo.png"
    done = run("--spacing", "0.25", "--threshold", "0.05", "--visibility", "on", "--report", str(report),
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
