"""scripts/bake.py against bad input and faults, each in a subprocess of its own.

Every failing case asserts four things: the exit code, exactly one line on stderr, no output and no
temporary file left (in the folders given and in TMPDIR), and the input file unchanged (bytes and
mtime). The cases that succeed check what was written instead.
"""
from __future__ import annotations

import json
import os
import signal
import subprocess
import sys

import pytest

from bakecli import FAST, SCRIPT, assert_refused, readonly, signal_when, stderr_lines

# --- values refused before anything is read ------------------------------------------------------

BAD_VALUES = [
    (("--spacing", "-1"), "--spacing", "-1"),
    (("--spacing", "0"), "--spacing", "0"),
    (("--spacing", "nan"), "--spacing", "nan"),
    (("--spacing", "inf"), "--spacing", "inf"),
    (("--spacing", "abc"), "--spacing", "abc"),
    (("--spacing", ""), "--spacing", ""),
    (("--threshold", "2"), "--threshold", "2"),
    (("--threshold", "1"), "--threshold", "1"),
    (("--threshold", "0"), "--threshold", "0"),
    (("--threshold", "-1"), "--threshold", "-1"),
    (("--threshold", "nan"), "--threshold", "nan"),
    (("--threshold", "-inf"), "--threshold", "-inf"),
    (("--spacing", "-1e-3"), "--spacing", "-0.001"),
    (("--texel-size", "0"), "--texel-size", "0"),
    (("--texel-size", "-0.5"), "--texel-size", "-0.5"),
    (("--texel-size", "nan"), "--texel-size", "nan"),
    (("--time-limit", "-5"), "--time-limit", "-5"),
    (("--time-limit", "nan"), "--time-limit", "nan"),
    (("--time-limit", "inf"), "--time-limit", "inf"),
    (("--samples", "0"), "--samples", "0"),
    (("--samples", "-3"), "--samples", "-3"),
    (("--samples", "1.5"), "--samples", "1.5"),
    (("--samples", str(2**24 + 1)), "--samples", str(2**24 + 1)),
    (("--quality", "ultra"), "--quality", "ultra"),
    (("--visibility", "maybe"), "--visibility", "maybe"),
    (("--bogus",), "--bogus", ""),
    (("--cluster", "foo"), "--cluster", "foo"),
    (("--cluster", "local:0"), "--cluster", "local:0"),
    (("--spacing",), "--spacing", ""),
    (("a.blend", "b.blend"), "b.blend", ""),
]


@pytest.mark.parametrize("args, setting, value", BAD_VALUES, ids=[" ".join(a) or "empty" for a, _, _ in BAD_VALUES])
def test_bad_value_is_refused_naming_it(work, scenes, args, setting, value):
    source = work.copy(scenes, "box.blend")
    report = work.root / "out" / "report.json"
    args = args if "a.blend" in args else (str(source), *args)
    before = work.files()
    done = work.run(*args, "--report", report)
    line = assert_refused(done, before, work, setting)
    assert value in line


def test_threshold_blender_cannot_hold_is_refused(work, scenes):
    """0.995 is in (0, 1) but the Threshold setting holds at most 0.99: refused, not clamped."""
    source = work.copy(scenes, "box.blend")
    before = work.files()
    done = work.run(source, "--spacing", "0.25", "--texel-size", "0.25", "--threshold", "0.995", "--report", work.root / "r.json")
    assert_refused(done, before, work, "--threshold", "0.995", "0.99")


# --- files and output paths -------------------------------------------------------------------------

def test_missing_input(work):
    before = work.files()
    assert_refused(work.run(work.root / "missing.blend", "--report", work.root / "r.json"), before, work,
                   "no such file", "missing.blend")


def test_input_is_a_folder(work):
    (work.root / "folder.blend").mkdir()
    before = work.files()
    assert_refused(work.run(work.root / "folder.blend", "--report", work.root / "r.json"), before, work, "not a file")


@pytest.mark.parametrize("content", [b"", b"not a blend file at all\n" * 40, "truncated"], ids=["empty", "text", "truncated"])
def test_input_that_is_not_a_blend(work, scenes, content):
    """Blender prints its own warnings while it fails to read these: none reach stderr."""
    path = work.root / "in" / "broken.blend"
    path.parent.mkdir()
    path.write_bytes((scenes / "box.blend").read_bytes()[:3000] if content == "truncated" else content)
    before = work.files()
    done = work.run(path, *FAST, "--report", work.root / "r.json", "--output", work.root / "o.blend")
    assert_refused(done, before, work, "broken.blend")


@pytest.mark.parametrize("clash", [("--output", "--report"), ("--output", "--render"), ("--report", "--render")])
def test_two_outputs_on_one_path_are_refused(work, scenes, clash):
    source = work.copy(scenes, "box.blend")
    same = work.root / "same.file"
    before = work.files()
    done = work.run(source, *FAST, clash[0], same, clash[1], same)
    assert_refused(done, before, work, "same file", clash[0], clash[1])


@pytest.mark.parametrize("via_link", [False, True], ids=["same name", "through a symlink"])
@pytest.mark.parametrize("option", ["--report", "--render"])
def test_an_output_on_the_input_is_refused(work, scenes, option, via_link):
    source = work.copy(scenes, "box.blend")
    target = source
    if via_link:
        target = work.root / "alias.blend"
        target.symlink_to(source)
    before = work.files()
    done = work.run(source, *FAST, option, target)
    assert_refused(done, before, work, option, "input file")


def test_paths_with_spaces_and_accents(work, scenes):
    source = work.copy(scenes, "box.blend")
    out = work.root / "sortie à côté" / "b b.blend"
    done = work.run(source, *FAST, "--output", out, "--report", out.with_suffix(".json"))
    assert done.returncode == 0, done.stderr
    assert sorted(p.name for p in out.parent.iterdir()) == ["b b.blend", "b b.json"]


def test_output_backup_clashing_with_another_output_is_refused(work, scenes):
    source = work.copy(scenes, "box.blend")
    before = work.files()
    done = work.run(source, *FAST, "--output", work.root / "x.blend", "--report", work.root / "x.blend1")
    assert_refused(done, before, work, "backup", "--report")


def test_output_that_is_a_folder_is_refused(work, scenes):
    source = work.copy(scenes, "box.blend")
    (work.root / "out").mkdir()
    before = work.files()
    assert_refused(work.run(source, *FAST, "--output", work.root / "out"), before, work, "--output", "directory")


def test_report_under_a_file_is_refused_before_the_bake(work, scenes):
    source = work.copy(scenes, "box.blend")
    (work.root / "plain.txt").write_text("a file, not a folder")
    before = work.files()
    done = work.run(source, *FAST, "--output", work.root / "o.blend", "--report", work.root / "plain.txt" / "r.json")
    assert_refused(done, before, work, "--report", "not a directory")
    assert "baked" not in done.stdout  # refused before the bake


def test_unwritable_report_folder_leaves_nothing(work, scenes):
    source = work.copy(scenes, "box.blend")
    locked = work.root / "locked"
    locked.mkdir()
    command, undo = readonly(locked, [sys.executable, str(SCRIPT)])
    before = work.files()
    try:
        done = work.run(source, *FAST, "--output", work.root / "o.blend", "--render", work.root / "o.png",
                        "--samples", "1", "--report", locked / "r.json", command=command)
    finally:
        undo()
    assert_refused(done, before, work, "--report", str(locked))
    assert "baked" not in done.stdout


def test_missing_output_folders_are_made_and_removed_on_failure(work, scenes):
    source = work.copy(scenes, "dark.blend")  # fails in the bake: no light
    before = work.files()
    done = work.run(source, *FAST, "--output", work.root / "new" / "deeper" / "o.blend")
    assert_refused(done, before, work, "no light")

    source = work.copy(scenes, "box.blend")
    done = work.run(source, *FAST, "--output", work.root / "new" / "deeper" / "o.blend")
    assert done.returncode == 0, done.stderr
    assert (work.root / "new" / "deeper" / "o.blend").stat().st_size > 0


# --- scenes the bake refuses ------------------------------------------------------------------------

def test_scene_without_light(work, scenes):
    source = work.copy(scenes, "dark.blend")
    before = work.files()
    done = work.run(source, *FAST, "--output", work.root / "o.blend", "--report", work.root / "r.json")
    assert_refused(done, before, work, "no light")


def test_nan_vertex_names_the_object(work, scenes):
    source = work.copy(scenes, "nan.blend")
    before = work.files()
    done = work.run(source, *FAST, "--output", work.root / "o.blend", "--report", work.root / "r.json")
    assert_refused(done, before, work, "Odd Vertex")


def test_spacing_too_fine_for_memory_is_refused_before_allocating(work, scenes):
    source = work.copy(scenes, "box.blend")
    before = work.files()
    done = work.run(source, "--spacing", "1e-5", "--report", work.root / "r.json")
    assert_refused(done, before, work, "spacing", "GiB")


def test_memory_error_is_one_line(work, scenes):
    """An address-space limit the memory check does not know of: the allocation fails (MemoryError)
    and the run still ends in one line and leaves nothing."""
    source = work.copy(scenes, "box.blend")
    before = work.files()
    limit = "import resource, runpy, sys; resource.setrlimit(resource.RLIMIT_AS, (int(sys.argv.pop(1)), resource.RLIM_INFINITY)); sys.argv = sys.argv[1:]; runpy.run_path(sys.argv[0], run_name='__main__')"
    done = work.run(source, "--spacing", "0.012", "--texel-size", "0.012", "--report", work.root / "r.json",
                    command=[sys.executable, "-c", limit, str(2 * 2**30), str(SCRIPT)])
    line = assert_refused(done, before, work)
    assert "memory" in line or "GiB" in line, line  # a MemoryError, or the memory check once it knows the limit


def test_inf_vertex_names_the_object(work, scenes):
    source = work.copy(scenes, "inf.blend")
    before = work.files()
    done = work.run(source, *FAST, "--output", work.root / "o.blend", "--report", work.root / "r.json")
    assert_refused(done, before, work, "Odd Vertex")


def test_zero_area_object_is_skipped(work, scenes):
    source = work.copy(scenes, "zero_area.blend")
    report = work.root / "r.json"
    done = work.run(source, *FAST, "--report", report)
    assert done.returncode == 0, done.stderr
    assert any("Flat Sliver" in line for line in json.loads(report.read_text())["skipped"])


# --- what a successful bake writes --------------------------------------------------------------

def reopen(path, code: str) -> subprocess.CompletedProcess:
    """Open `path` in a fresh bpy process and run `code` there (it asserts)."""
    done = subprocess.run([sys.executable, "-c", f"import bpy, os, sys\nbpy.ops.wm.open_mainfile(filepath=sys.argv[1])\n{code}",
                           str(path)], capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr[-3000:]
    return done


HANG = {"RADIOSITY_ATLAS_DEADLINE": "3"}  # seconds an injected xatlas hang takes to be noticed


def test_an_xatlas_hang_is_survived(work, scenes):
    """One injected hang in the lightmap UVs' child process (radiosity_addon/lightmaps/atlas_worker.py): the
    atlas is made again in a fresh child and the bake goes on to write everything."""
    source = work.copy(scenes, "box.blend")
    report = work.root / "r.json"
    done = work.run(source, *FAST, "--report", report, "--quiet", env=dict(HANG, RADIOSITY_ATLAS_HANGS="1"))
    assert done.returncode == 0, done.stderr
    assert json.loads(report.read_text())["texel_count"] > 0


def test_an_xatlas_hang_twice_fails_in_one_line_naming_the_object(work, scenes):
    source = work.copy(scenes, "box.blend")
    before = work.files()
    # --quiet: the two waits outlast the first progress line, and the error is then the only line
    done = work.run(source, *FAST, "--quiet", "--report", work.root / "r.json", "--output", work.root / "b.blend",
                    env=dict(HANG, RADIOSITY_ATLAS_HANGS="2"))
    assert_refused(done, before, work, "object '", "xatlas", "twice")


def test_relative_texture_and_library_paths_survive_output_elsewhere(work, scenes):
    source = work.copy(scenes, "textured") / "scene.blend"
    before = source.read_bytes()
    output = work.root / "elsewhere" / "deeper" / "baked.blend"
    output.parent.mkdir(parents=True)
    done = work.run(source, "--spacing", "0.2", "--texel-size", "0.2", "--output", output)
    assert done.returncode == 0, done.stderr
    assert stderr_lines(done) == []
    assert source.read_bytes() == before
    reopen(output, (
        "wood = bpy.data.images['wood']\n"
        "assert wood.filepath.startswith('//'), wood.filepath\n"
        "assert os.path.isfile(bpy.path.abspath(wood.filepath)), wood.filepath\n"
        "assert tuple(wood.size) == (16, 16) and wood.has_data  # loaded from the file\n"
        "lib = bpy.data.libraries['lamps.blend']\n"
        "assert os.path.isfile(bpy.path.abspath(lib.filepath)), lib.filepath\n"
        "lamp = bpy.data.objects['Linked Lamp']\n"
        "assert lamp.library is not None and lamp.data is not None and lamp.data.energy == 300.0\n"
        "assert 'Radiosity Lightmap' in bpy.data.images\n"))
    assert sorted(p.name for p in output.parent.iterdir()) == ["baked.blend"]


def test_output_equal_to_input_keeps_a_blend1_backup(work, scenes):
    source = work.copy(scenes, "box.blend")
    old = source.read_bytes()
    done = work.run(source, *FAST, "--output", source)
    assert done.returncode == 0, done.stderr
    backup = source.with_name("box.blend1")
    assert backup.read_bytes() == old
    assert source.read_bytes() != old
    reopen(source, "assert 'Radiosity Lightmap' in bpy.data.images")
    assert sorted(p.name for p in source.parent.iterdir()) == ["box.blend", "box.blend1"]


def test_output_over_another_blend_backs_it_up(work, scenes):
    source = work.copy(scenes, "box.blend")
    existing = work.root / "existing.blend"
    existing.write_bytes(b"old bytes")
    existing.chmod(0o640)
    done = work.run(source, *FAST, "--output", existing)
    assert done.returncode == 0, done.stderr
    assert (work.root / "existing.blend1").read_bytes() == b"old bytes"
    assert existing.stat().st_mode & 0o777 == 0o640


def test_everything_written_together(work, scenes):
    source = work.copy(scenes, "box.blend")
    before = source.read_bytes(), source.stat().st_mtime_ns
    out = work.root / "out"
    out.mkdir()
    done = work.run(source, *FAST, "--output", out / "b.blend", "--report", out / "r.json",
                    "--render", out / "b.png", "--samples", "1", "--threshold", "auto")
    assert done.returncode == 0, done.stderr
    assert stderr_lines(done) == []
    assert sorted(p.name for p in out.iterdir()) == ["b.blend", "b.png", "r.json"]
    assert (out / "b.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    report = json.loads((out / "r.json").read_text())
    assert report["vpl_count"] > 0 and "8-bit" in report["stop_reason"]  # --threshold auto
    assert (source.read_bytes(), source.stat().st_mtime_ns) == before


def test_output_through_a_bind_mount(work, scenes):
    """A target behind a bind mount of the same file system (where moving a file from another
    folder fails with EXDEV): each output is staged in its own folder, so it still lands."""
    if os.geteuid() != 0 or subprocess.run(["unshare", "-m", "true"]).returncode != 0:
        pytest.skip("needs root and mount namespaces")
    source = work.copy(scenes, "box.blend")
    real, mounted = work.root / "real", work.root / "mounted"
    real.mkdir()
    mounted.mkdir()
    script = 'mount --bind "$0" "$1" && shift && exec "$@"'
    done = work.run(source, *FAST, "--output", mounted / "b.blend", "--report", mounted / "r.json",
                    command=["unshare", "-m", "sh", "-c", script, str(real), str(mounted), sys.executable, str(SCRIPT)])
    assert done.returncode == 0, done.stderr
    assert sorted(p.name for p in real.iterdir()) == ["b.blend", "r.json"]


def test_save_exr_goes_beside_the_output_only(work, scenes):
    source = work.copy(scenes, "exr.blend")
    out = work.root / "out"
    out.mkdir()
    done = work.run(source, *FAST, "--output", out / "b.blend")
    assert done.returncode == 0, done.stderr
    exr = out / "radiosity" / "Radiosity_Lightmap.exr"
    assert exr.read_bytes()[:4] == b"\x76\x2f\x31\x01"
    assert not (source.parent / "radiosity").exists()
    reopen(out / "b.blend", (
        "im = bpy.data.images['Radiosity Lightmap']\n"
        f"assert os.path.samefile(bpy.path.abspath(im.filepath_raw), {str(exr)!r}), im.filepath_raw\n"))
    assert sorted(p.name for p in (out / "radiosity").iterdir()) == ["Radiosity_Lightmap.exr"]


def test_save_exr_writes_nothing_when_an_output_fails(work, scenes):
    source = work.copy(scenes, "exr.blend")
    (work.root / "plain.txt").write_text("a file")
    before = work.files()
    done = work.run(source, *FAST, "--output", work.root / "out" / "b.blend", "--report", work.root / "plain.txt" / "r")
    assert_refused(done, before, work, "--report")


def test_time_limit_stops_with_exit_3_and_writes_the_lighting_so_far(work, scenes):
    source = work.copy(scenes, "box.blend")
    report = work.root / "r.json"
    done = work.run(source, "--spacing", "0.1", "--texel-size", "0.1", "--threshold", "1e-6", "--time-limit", "0.05", "--report", report, "--quiet")
    assert done.returncode == 3, done.stderr
    data = json.loads(report.read_text())
    assert data["stop_reason"].startswith("stopped by the time limit")
    assert stderr_lines(done) == []


# --- signals --------------------------------------------------------------------------------------

MOMENTS = {  # when the signal comes: (stdout marker or None, seconds after it, spacing, extra options)
    "start": (None, 0.3, "0.25", ()),  # while the child starts
    "open": ("radiosity bake: opening", 0.0, "0.25", ()),
    "bake": ("radiosity bake: baking", 0.5, "0.03", ()),  # a bake of about 15 s
    "save": ("radiosity bake: saving", 0.0, "0.25", ("--samples", "100000")),
    "render": ("radiosity bake: rendering", 1.0, "0.25", ("--samples", "100000")),
}


@pytest.mark.parametrize("signum", [signal.SIGINT, signal.SIGTERM], ids=["SIGINT", "SIGTERM"])
@pytest.mark.parametrize("moment", list(MOMENTS))
def test_signal_leaves_nothing(work, scenes, moment, signum):
    marker, delay, spacing, extra = MOMENTS[moment]
    source = work.copy(scenes, "box.blend")
    out = work.root / "out"
    out.mkdir()
    before = work.files()
    process = work.start(source, "--spacing", spacing, "--texel-size", spacing, "--threshold", "1e-4", *extra, "--output", out / "b.blend",
                         "--report", out / "r.json", "--render", out / "b.png")
    seen, _latency = signal_when(process, marker, delay, signum)
    if moment == "bake":
        assert "radiosity bake: saving" not in seen  # the signal came before the save
    done = subprocess.CompletedProcess(process.args, process.returncode, seen + process.stdout.read(), process.stderr.read())
    assert_refused(done, before, work, "cancelled", signal.Signals(signum).name, code=128 + signum)


def test_time_limited_bake_keeps_at_least_the_direct_light(work, scenes):
    source = work.copy(scenes, "box.blend")
    direct, limited = work.root / "direct.blend", work.root / "limited.blend"
    done = work.run(source, "--spacing", "0.1", "--texel-size", "0.1", "--interreflection", "off", "--output", direct)
    assert done.returncode == 0, done.stderr
    done = work.run(source, "--spacing", "0.1", "--texel-size", "0.1", "--threshold", "1e-6", "--time-limit", "0.05", "--output", limited)
    assert done.returncode == 3, done.stderr
    reopen(direct, (
        "import numpy as np\n"
        "def texels(path):\n"
        "    bpy.ops.wm.open_mainfile(filepath=path)\n"
        "    image = bpy.data.images['Radiosity Lightmap']\n"
        "    pixels = np.empty(len(image.pixels), dtype=np.float32)\n"
        "    image.pixels.foreach_get(pixels)\n"
        "    return pixels.reshape(-1, 4)\n"
        f"direct, limited = texels({str(direct)!r}), texels({str(limited)!r})\n"
        "assert direct.shape == limited.shape\n"
        "lit = (direct[:, 3] > 0) & (direct[:, :3].max(axis=1) > 0)\n"
        "short = (limited[lit, :3] < 0.99 * direct[lit, :3]).any(axis=1)\n"
        "assert lit.sum() > 100 and not short.any(), f'{short.sum()} of {lit.sum()} lit texels below the direct light'\n"))


# --- a Dask cluster -----------------------------------------------------------------------------------

def test_cluster_without_dask_says_how_to_install_it(monkeypatch):
    from scripts import bake as cli

    monkeypatch.setitem(sys.modules, "distributed", None)  # as if not installed
    with pytest.raises(cli.Refused, match="--cluster needs Dask.*pip install -r requirements-cluster.txt"):
        cli.parse_args(["--cluster", "tcp://farm:8786"])


def test_unreachable_scheduler_is_one_line_before_the_bake(work, scenes):
    import socket

    pytest.importorskip("distributed")
    source = work.copy(scenes, "box.blend")
    with socket.socket() as probe:  # a port nobody listens on
        probe.bind(("127.0.0.1", 0))
        port = probe.getsockname()[1]
    before = work.files()
    done = work.run(source, *FAST, "--cluster", f"127.0.0.1:{port}", "--report", work.root / "r.json")
    assert_refused(done, before, work, f"cannot reach the Dask scheduler at tcp://127.0.0.1:{port}")


def test_a_bake_on_a_local_cluster(work, scenes):
    pytest.importorskip("distributed")
    source = work.copy(scenes, "smooth.blend")
    report = work.root / "report.json"
    done = work.run(source, *FAST, "--cluster", "local:2", "--report", report)
    assert done.returncode == 0, done.stderr[-3000:]
    baked = json.loads(report.read_text())
    assert baked["texel_count"] > 0  # the texels were lit apart, on the cluster
    assert not any("nothing to do" in note for note in baked["notes"])
