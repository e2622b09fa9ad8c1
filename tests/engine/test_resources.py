"""The memory limit: each source faked on its own, then the smallest of them."""
from __future__ import annotations

import os
import resource
from pathlib import Path

import pytest

from radiosity_addon import resources
from radiosity_addon.resources import MemoryLimit

GIB = 2**30
V1_UNLIMITED = 9223372036854771712  # what cgroup v1 writes for "no limit"


def fake_proc(tmp_path: Path, cgroup: str, mountinfo: str) -> Path:
    proc = tmp_path / "proc_self"
    proc.mkdir()
    (proc / "cgroup").write_text(cgroup)
    (proc / "mountinfo").write_text(mountinfo)
    return proc


def write(path: Path, text: str) -> None:
    """A group's limit file: memory.max under the fake v2 mount, memory.limit_in_bytes under v1's."""
    path.mkdir(parents=True, exist_ok=True)
    v2 = "cgroup/v2" in path.as_posix()
    (path / ("memory.max" if v2 else "memory.limit_in_bytes")).write_text(text)


V2_MOUNT = "30 23 0:26 / /sys/fs/cgroup/v2 rw,nosuid - cgroup2 cgroup2 rw,nsdelegate\n"
V1_MOUNTS = ("33 32 0:30 / /sys/fs/cgroup/cpu rw,relatime - cgroup cgroup rw,cpu\n"
             "36 32 0:33 / /sys/fs/cgroup/memory rw,relatime - cgroup cgroup rw,memory\n")


def test_physical_memory_is_pages_times_page_size(monkeypatch):
    values = {"SC_PHYS_PAGES": 1000, "SC_PAGE_SIZE": 4096}
    monkeypatch.setattr(os, "sysconf", lambda name: values[name])
    assert resources.physical_memory() == MemoryLimit(4_096_000, "physical memory")


def test_rlimit_as_counts_only_when_set(monkeypatch):
    monkeypatch.setattr(resource, "getrlimit", lambda kind: (3 * GIB, resource.RLIM_INFINITY))
    assert resources.address_space_limit() == MemoryLimit(3 * GIB, "RLIMIT_AS")
    monkeypatch.setattr(resource, "getrlimit", lambda kind: (resource.RLIM_INFINITY, resource.RLIM_INFINITY))
    assert resources.address_space_limit() is None


def test_the_real_rlimit_as_is_read_in_a_child():
    import subprocess
    import sys

    code = ("import resource; resource.setrlimit(resource.RLIMIT_AS, (5 * 2**30, resource.RLIM_INFINITY));"
            "from radiosity_addon import resources; print(resources.address_space_limit().bytes)")
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                          cwd=Path(__file__).resolve().parents[2], check=True)
    assert int(done.stdout) == 5 * 2**30


def test_cgroup_v2_memory_max_of_the_group_and_its_ancestors(tmp_path):
    proc = fake_proc(tmp_path, "0::/user.slice/job.scope\n", V2_MOUNT)
    base = tmp_path / "sys/fs/cgroup/v2"
    write(base / "user.slice/job.scope", "max\n")
    write(base / "user.slice", f"{2 * GIB}\n")
    write(base, "max\n")
    limit = resources.cgroup_memory_limit(proc, tmp_path)
    assert limit.bytes == 2 * GIB and "memory.max" in limit.source and limit.source.endswith("user.slice")
    write(base / "user.slice/job.scope", f"{GIB}\n")  # the tighter one wins
    assert resources.cgroup_memory_limit(proc, tmp_path).bytes == GIB


def test_cgroup_v2_with_no_limit_anywhere(tmp_path):
    proc = fake_proc(tmp_path, "0::/a\n", V2_MOUNT)
    write(tmp_path / "sys/fs/cgroup/v2/a", "max\n")
    assert resources.cgroup_memory_limit(proc, tmp_path) is None


def test_cgroup_v1_memory_controller_is_found_among_others(tmp_path):
    cgroup = "5:cpu,cpuacct:/other\n4:memory:/docker/abc\n0::/\n"
    proc = fake_proc(tmp_path, cgroup, V1_MOUNTS)
    base = tmp_path / "sys/fs/cgroup/memory"
    write(base / "docker/abc", f"{V1_UNLIMITED}\n")
    write(base / "docker", f"{3 * GIB}\n")
    write(base, f"{V1_UNLIMITED}\n")
    limit = resources.cgroup_memory_limit(proc, tmp_path)
    assert limit.bytes == 3 * GIB and "memory.limit_in_bytes" in limit.source


def test_cgroup_v1_unlimited_is_no_limit(tmp_path):
    proc = fake_proc(tmp_path, "4:memory:/a\n", V1_MOUNTS)
    write(tmp_path / "sys/fs/cgroup/memory/a", f"{V1_UNLIMITED}\n")
    assert resources.cgroup_memory_limit(proc, tmp_path) is None


def test_container_mount_shows_its_own_group_as_root(tmp_path):
    """Without a cgroup namespace a container's /sys/fs/cgroup is a bind of its own group: the
    mount's root field is that group, and the limit file sits at the mount point itself."""
    proc = fake_proc(tmp_path, "0::/docker/abc\n", "30 23 0:26 /docker/abc /sys/fs/cgroup/v2 rw - cgroup2 cgroup2 rw\n")
    write(tmp_path / "sys/fs/cgroup/v2", f"{GIB}\n")
    assert resources.cgroup_memory_limit(proc, tmp_path).bytes == GIB


def test_no_cgroup_files_means_no_cgroup_limit(tmp_path):
    assert resources.cgroup_memory_limit(tmp_path / "missing", tmp_path) is None
    proc = fake_proc(tmp_path, "garbage\n", "not a mount line\n")
    assert resources.cgroup_memory_limit(proc, tmp_path) is None


@pytest.mark.parametrize("smallest", ["physical", "rlimit", "cgroup"])
def test_memory_limit_is_the_smallest_source(monkeypatch, smallest):
    sizes = {"physical": 16 * GIB, "rlimit": 12 * GIB, "cgroup": 8 * GIB}
    sizes[smallest] = GIB
    monkeypatch.setattr(resources, "physical_memory", lambda: MemoryLimit(sizes["physical"], "physical memory"))
    monkeypatch.setattr(resources, "address_space_limit", lambda: MemoryLimit(sizes["rlimit"], "RLIMIT_AS"))
    monkeypatch.setattr(resources, "cgroup_memory_limit", lambda: MemoryLimit(sizes["cgroup"], "cgroup memory.max"))
    assert resources.memory_limit_bytes() == GIB
    assert resources.memory_limit().source.startswith({"physical": "physical", "rlimit": "RLIMIT",
                                                        "cgroup": "cgroup"}[smallest])


def test_memory_limit_skips_unknown_sources(monkeypatch):
    monkeypatch.setattr(resources, "physical_memory", lambda: MemoryLimit(4 * GIB, "physical memory"))
    monkeypatch.setattr(resources, "address_space_limit", lambda: None)
    monkeypatch.setattr(resources, "cgroup_memory_limit", lambda: None)
    assert resources.memory_limit_bytes() == 4 * GIB
    monkeypatch.setattr(resources, "physical_memory", lambda: None)
    assert resources.memory_limit_bytes() is None


def test_this_machine_is_no_more_than_its_ram():
    physical = resources.physical_memory()
    assert physical is not None and resources.memory_limit_bytes() <= physical.bytes
