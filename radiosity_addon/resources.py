"""How much memory this process may use: the smallest of physical RAM, the address-space limit
(RLIMIT_AS) and the memory limit of the control group (cgroup) the process runs in.

A container or a CI job is usually limited by its cgroup, not by the machine's RAM; a shell's
`ulimit -v` sets RLIMIT_AS. Past either, an allocation fails (MemoryError) or the kernel kills the
process, so a memory check must compare against the smallest of the three.

The cgroup is found the way the kernel describes it: /proc/self/cgroup names the process's group
in each hierarchy (v2: the line `0::/path`; v1: the line whose controllers include `memory`), and
/proc/self/mountinfo says where that hierarchy is mounted and which of its groups the mount shows
(a container sees its own group as the mount's root). A limit set on an ancestor group binds too,
so every group from the process's own up to the mount's root is read. Pure standard library.
"""
from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

# cgroup v1 writes "no limit" as the largest page-aligned signed 64-bit value; anything this large
# is no limit on any machine.
_UNLIMITED_FROM = 2**62


@dataclass(frozen=True)
class MemoryLimit:
    """A limit in bytes and where it comes from ("physical memory", "RLIMIT_AS", "cgroup memory.max ...")."""

    bytes: int
    source: str


def physical_memory() -> MemoryLimit | None:
    """Total physical RAM, or None where the platform does not say."""
    try:
        pages, page_size = os.sysconf("SC_PHYS_PAGES"), os.sysconf("SC_PAGE_SIZE")
    except (AttributeError, ValueError, OSError):
        return _windows_physical_memory()
    if pages > 0 and page_size > 0:
        return MemoryLimit(int(pages) * int(page_size), "physical memory")
    return None


def _windows_physical_memory() -> MemoryLimit | None:
    try:
        import ctypes

        class MemoryStatus(ctypes.Structure):
            _fields_ = [("length", ctypes.c_uint32), ("load", ctypes.c_uint32)] + [
                (name, ctypes.c_uint64) for name in ("total_physical", "available_physical", "total_page_file",
                                                     "available_page_file", "total_virtual", "available_virtual",
                                                     "available_extended_virtual")]

        status = MemoryStatus()
        status.length = ctypes.sizeof(MemoryStatus)
        if ctypes.windll.kernel32.GlobalMemoryStatusEx(ctypes.byref(status)):  # type: ignore[attr-defined]
            return MemoryLimit(int(status.total_physical), "physical memory")
    except (AttributeError, ImportError, OSError):
        pass
    return None


def address_space_limit() -> MemoryLimit | None:
    """The soft RLIMIT_AS (`ulimit -v`), or None when there is none or the platform has no such limit."""
    try:
        import resource
    except ImportError:  # Windows
        return None
    try:
        soft, _hard = resource.getrlimit(resource.RLIMIT_AS)
    except (AttributeError, ValueError, OSError):
        return None
    if soft == resource.RLIM_INFINITY or soft < 0 or soft >= _UNLIMITED_FROM:
        return None
    return MemoryLimit(int(soft), "RLIMIT_AS")


@dataclass(frozen=True)
class _Mount:
    root: str  # the group of the hierarchy this mount shows at its mount point
    point: str
    fstype: str
    super_options: tuple[str, ...]


def _mounts(mountinfo: str) -> list[_Mount]:
    mounts = []
    for line in mountinfo.splitlines():
        fields = line.split()
        if "-" not in fields:
            continue
        dash = fields.index("-")
        if dash < 5 or len(fields) < dash + 4:
            continue
        mounts.append(_Mount(root=_unescape(fields[3]), point=_unescape(fields[4]), fstype=fields[dash + 1],
                             super_options=tuple(fields[dash + 3].split(","))))
    return mounts


def _unescape(field: str) -> str:
    """mountinfo writes space, tab, newline and backslash in paths as octal escapes."""
    for code, char in (("\\040", " "), ("\\011", "\t"), ("\\012", "\n"), ("\\134", "\\")):
        field = field.replace(code, char)
    return field


def _groups(proc_cgroup: str) -> dict[str, str]:
    """{"v2": path, "v1": path of the memory controller's group} from /proc/self/cgroup."""
    groups = {}
    for line in proc_cgroup.splitlines():
        parts = line.split(":", 2)
        if len(parts) != 3:
            continue
        number, controllers, path = parts
        if number == "0" and controllers == "":
            groups["v2"] = path
        elif "memory" in controllers.split(","):
            groups["v1"] = path
    return groups


def _group_directories(mount: _Mount, group: str, fs_root: Path) -> list[Path]:
    """The group's directory under the mount, then each ancestor's up to the mount point."""
    root = mount.root.rstrip("/")
    if group == root or group.startswith(root + "/"):
        relative = group[len(root):]
    else:  # a group outside what the mount shows: its own limits are not readable here
        return []
    point = fs_root / mount.point.lstrip("/")
    parts = [part for part in relative.split("/") if part]
    return [point.joinpath(*parts[:depth]) for depth in range(len(parts), -1, -1)]


def _read_limit(path: Path) -> int | None:
    try:
        text = path.read_text().strip()
    except (OSError, UnicodeDecodeError):
        return None
    if text == "max":
        return None
    try:
        value = int(text)
    except ValueError:
        return None
    return value if 0 <= value < _UNLIMITED_FROM else None


def cgroup_memory_limit(proc_self: Path = Path("/proc/self"), fs_root: Path = Path("/")) -> MemoryLimit | None:
    """The tightest memory limit of the process's cgroup and its ancestors (v2 memory.max, v1
    memory.limit_in_bytes), or None when there is none or no cgroup. `proc_self` and `fs_root` let
    tests stand in a fake /proc/self and file system."""
    try:
        groups = _groups((proc_self / "cgroup").read_text())
        mounts = _mounts((proc_self / "mountinfo").read_text())
    except (OSError, UnicodeDecodeError):
        return None
    best: MemoryLimit | None = None
    for mount in mounts:
        if mount.fstype == "cgroup2" and "v2" in groups:
            group, file_name = groups["v2"], "memory.max"
        elif mount.fstype == "cgroup" and "memory" in mount.super_options and "v1" in groups:
            group, file_name = groups["v1"], "memory.limit_in_bytes"
        else:
            continue
        for directory in _group_directories(mount, group, fs_root):
            value = _read_limit(directory / file_name)
            if value is not None and (best is None or value < best.bytes):
                best = MemoryLimit(value, f"cgroup {file_name} of {directory}")
    return best


def memory_limit() -> MemoryLimit | None:
    """The smallest of physical RAM, RLIMIT_AS and the cgroup limit, with its source; None when the
    platform tells none of them."""
    known = [limit for limit in (physical_memory(), address_space_limit(), cgroup_memory_limit()) if limit is not None]
    return min(known, key=lambda limit: limit.bytes) if known else None


def memory_limit_bytes() -> int | None:
    """Bytes this process may use at most (see `memory_limit`); None when nothing is known."""
    limit = memory_limit()
    return limit.bytes if limit is not None else None
