"""Engine work in a child process of this Python: the shared start-up and message framing.

A child is this Python (`python_executable`) running this file. It first reads a header (this
process's `sys.path`, the engine's package name and its folder), stands in for the engine's parent
packages (the extension's own `__init__` imports bpy, so it never runs in a child) and imports the
engine under the same package name as here, so the engine's plain dataclasses of numpy arrays
pickle across unchanged; then it hands its pipes to the `serve(inbox, outbox)` of the engine module
the header names (bake_process, atlas_worker).

Messages are pickles, each after its 8-byte length, over the child's stdin and a private duplicate
of its stdout. Whatever else the child prints (C libraries too) goes to its stderr.
"""
from __future__ import annotations

import importlib
import importlib.machinery
import os
import pickle
import struct
import subprocess
import sys
import types
from typing import BinaryIO

HEADER = struct.Struct("<Q")


def python_executable() -> str | None:
    """The Python interpreter to run a child in: this one (Blender's bundled Python is
    `sys.executable`), or, where that names Blender itself (some Linux distributions' builds), the
    interpreter in this Python's prefix; None if there is none."""
    version = f"{sys.version_info.major}.{sys.version_info.minor}"
    for candidate in (sys.executable, os.path.join(sys.prefix, "bin", f"python{version}"),
                      os.path.join(sys.prefix, "bin", "python3"), os.path.join(sys.prefix, "python.exe")):
        if candidate and os.path.basename(candidate).lower().startswith("python") and os.path.isfile(candidate):
            return candidate
    return None


def send(stream: BinaryIO, message: object) -> None:
    data = pickle.dumps(message, protocol=pickle.HIGHEST_PROTOCOL)
    stream.write(HEADER.pack(len(data)))
    stream.write(data)
    stream.flush()


def receive(stream: BinaryIO) -> object:
    """The next message; EOFError when the other side has closed."""
    head = stream.read(HEADER.size)
    if len(head) < HEADER.size:
        raise EOFError
    size = HEADER.unpack(head)[0]
    data = stream.read(size)
    if len(data) < size:
        raise EOFError
    return pickle.loads(data)


def start(module: str, python: str) -> subprocess.Popen:
    """A child of `python` serving the engine module `module` (its `serve(inbox, outbox)`), its
    header already sent; talk to it over its stdin and stdout with `send` and `receive`."""
    flags = getattr(subprocess, "CREATE_NO_WINDOW", 0)  # Windows: no console window for the child
    process = subprocess.Popen([python, os.path.abspath(__file__)], stdin=subprocess.PIPE, stdout=subprocess.PIPE,
                               creationflags=flags)
    package = __package__ or ""
    root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    send(process.stdin, {"path": list(sys.path), "package": package, "root": root, "module": module})
    return process


def _stand_in_parents(package: str, root: str) -> None:
    """Empty packages for the parents of `package` (the extension's own `__init__` imports bpy):
    the innermost is the folder `root`, so `package` and its modules import from there."""
    parts = package.split(".")[:-1]
    for depth in range(1, len(parts) + 1):
        name = ".".join(parts[:depth])
        module = types.ModuleType(name)
        module.__path__ = [root] if depth == len(parts) else []
        module.__spec__ = importlib.machinery.ModuleSpec(name, None, is_package=True)
        sys.modules[name] = module


def _boot() -> None:
    if sys.stderr is None:  # a parent without a console (Blender on Windows)
        sys.stderr = open(os.devnull, "w")
    inbox = sys.stdin.buffer
    outbox = os.fdopen(os.dup(sys.stdout.fileno()), "wb")
    os.dup2(sys.stderr.fileno(), sys.stdout.fileno())  # stray output (C libraries too) goes to stderr
    sys.stdout = sys.stderr
    header = receive(inbox)
    sys.path[:] = header["path"]
    if header["package"]:
        _stand_in_parents(header["package"], header["root"])
    module = importlib.import_module((header["package"] + "." if header["package"] else "") + header["module"])
    module.serve(inbox, outbox)
    sys.stderr.flush()
    os._exit(0)  # not a normal exit: threads may still be reading stdin, and no native destructor runs


if __name__ == "__main__":
    _boot()
