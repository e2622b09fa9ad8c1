"""The Cluster setting's forms (radiosity_addon/cluster.py), checked without Dask; a bake without a
cluster never imports it."""
from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

from radiosity_addon import cluster

REPO = Path(__file__).resolve().parents[2]


@pytest.mark.parametrize("text, address", [
    ("tcp://10.0.0.5:8786", "tcp://10.0.0.5:8786"), ("scheduler.studio.lan:8786", "tcp://scheduler.studio.lan:8786"),
    (" tls://farm-1:8786 ", "tls://farm-1:8786"), ("tcp://[::1]:8786", "tcp://[::1]:8786"), ("local:2", "local:2"),
])
def test_scheduler_addresses_are_taken(text, address):
    assert cluster.check_address(text) == address


@pytest.mark.parametrize("text", ["foo", "tcp://host", "http://host:8786", "tcp://host:0", "tcp://host:70000",
                                  "local:0", "local:many", f"local:{cluster.MAX_LOCAL_WORKERS + 1}", "tcp://:8786"])
def test_other_text_is_refused_in_one_line(text):
    with pytest.raises(ValueError) as caught:
        cluster.check_address(text)
    assert repr(text) in str(caught.value) and "\n" not in str(caught.value)


def test_without_dask_a_cluster_is_refused_with_how_to_install_it(monkeypatch):
    monkeypatch.setitem(sys.modules, "distributed", None)  # as if not installed
    assert "pip install -r requirements-cluster.txt" in cluster.dask_missing()
    with pytest.raises(cluster.ClusterError, match="requirements-cluster.txt"):
        with cluster.texel_runner("local:1"):
            pytest.fail("no runner without Dask")


def test_a_bake_without_a_cluster_never_imports_dask():
    code = ("import sys; from radiosity_addon.bake import bake; from radiosity_addon.cluster import texel_runner;"
            "from radiosity_addon.scenes import cornell_box; from radiosity_addon.settings import BakeSettings\n"
            "with texel_runner('') as runner:\n"
            "    assert runner is None\n"
            "    bake(cornell_box(), BakeSettings(spacing=0.3, two_level='on', texel_size=0.15), texel_runner=runner)\n"
            "assert not [n for n in ('dask', 'distributed') if sys.modules.get(n) is not None], 'Dask was imported'")
    subprocess.run([sys.executable, "-c", code], cwd=REPO, check=True, timeout=120)
