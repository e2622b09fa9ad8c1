"""Helpers of the fuzz suite: scripts/bake.py runs in a subprocess of its own, with its own TMPDIR,
and every case checks its exit code, its stderr, what it left in the folders it was given, and its
input file."""
from __future__ import annotations

import hashlib
import os
import shutil
import subprocess
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[2]
SCRIPT = REPO / "scripts" / "bake.py"
FAST = ("--spacing", "0.25", "--texel-size", "0.25", "--threshold", "0.05")  # the demo box in about a second


@dataclass
class Workspace:
    """A test's folder: its inputs, its TMPDIR (must end empty), and a record of what was there."""

    root: Path
    tmp: Path

    def copy(self, scenes: Path, name: str) -> Path:
        source = scenes / name
        target = self.root / "in" / name
        if source.is_dir():
            shutil.copytree(source, target)
        else:
            target.parent.mkdir(parents=True, exist_ok=True)
            shutil.copy2(source, target)
        return target

    def files(self) -> dict[str, tuple[int, str]]:
        """Every file and folder under the workspace (TMPDIR apart): name -> (mtime_ns, sha256)."""
        found = {}
        for path in sorted(self.root.rglob("*")):
            if self.tmp in path.parents or path == self.tmp:
                continue
            if path.is_file():
                found[str(path.relative_to(self.root))] = (path.stat().st_mtime_ns,
                                                           hashlib.sha256(path.read_bytes()).hexdigest())
            else:
                found[str(path.relative_to(self.root)) + "/"] = (0, "")
        return found

    def env(self, **extra: str) -> dict[str, str]:
        return dict(os.environ, TMPDIR=str(self.tmp), **extra)

    def run(self, *args: str, timeout: float = 240, command: list[str] | None = None,
            env: dict[str, str] | None = None) -> subprocess.CompletedProcess:
        command = command or [sys.executable, str(SCRIPT)]
        return subprocess.run([*command, *map(str, args)], capture_output=True, text=True, timeout=timeout,
                              env=self.env(**(env or {})), cwd=self.root)

    def start(self, *args: str) -> subprocess.Popen:
        return subprocess.Popen([sys.executable, str(SCRIPT), *map(str, args)], stdout=subprocess.PIPE,
                                stderr=subprocess.PIPE, text=True, env=self.env(), cwd=self.root)


def stderr_lines(done) -> list[str]:
    return [line for line in done.stderr.splitlines() if line.strip()]


def assert_refused(done, before: dict, work: Workspace, *words: str, code: int = 1) -> str:
    """The four checks of a failed or cancelled run: its exit code, exactly one line on stderr (naming
    `words`), nothing written or left (no output, no temporary file), and the input unchanged (bytes
    and mtime: `before` is `work.files()` taken before the run)."""
    lines = stderr_lines(done)
    assert done.returncode == code, (done.returncode, done.stderr[-3000:])
    assert len(lines) == 1, done.stderr[-3000:]
    for word in words:
        assert word.lower() in lines[0].lower(), lines[0]
    after = work.files()
    assert after == before, {"added": sorted(set(after) - set(before)), "removed": sorted(set(before) - set(after)),
                             "changed": sorted(k for k in before if k in after and before[k] != after[k])}
    return lines[0]


def signal_when(process: subprocess.Popen, marker: str | None, delay: float, signum: int,
                limit: float = 120) -> tuple[str, float]:
    """Send `signum` `delay` seconds after `marker` appears on the bake's stdout (None: after its start);
    returns the stdout read until then and the seconds from the signal to the process's exit."""
    seen = []
    if marker is not None:
        started = time.monotonic()
        for line in process.stdout:
            seen.append(line)
            if marker in line:
                break
            assert time.monotonic() - started < limit, "marker never came"
        else:
            raise AssertionError(f"the bake ended before {marker!r}: {''.join(seen)[-2000:]}")
    time.sleep(delay)
    assert process.poll() is None, "the bake ended before the signal"
    sent = time.monotonic()
    process.send_signal(signum)
    process.wait(timeout=60)
    return "".join(seen), time.monotonic() - sent


def readonly(directory: Path, command: list[str]) -> tuple[list[str], callable]:
    """`command` run with `directory` read-only, and an undo: as root (which writes through chmod), a
    read-only bind mount in a private mount namespace of the command's own; otherwise chmod 555."""
    if os.geteuid() == 0:
        if shutil.which("unshare") is None or subprocess.run(["unshare", "-m", "true"]).returncode != 0:
            pytest.skip("root without mount namespaces: no way to make a read-only folder")
        script = 'mount --bind "$0" "$0" && mount -o remount,bind,ro "$0" && exec "$@"'
        return ["unshare", "-m", "sh", "-c", script, str(directory), *command], lambda: None
    directory.chmod(0o555)
    return command, lambda: directory.chmod(0o755)
