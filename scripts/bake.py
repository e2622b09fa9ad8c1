"""Bake radiosity headless.

    python scripts/bake.py [FILE.blend] [options]                 (the bpy module)
    blender -b FILE.blend --python scripts/bake.py -- [options]   (Blender; options after --)

Without FILE (and with no file loaded) it bakes the built-in demo scene, a Cornell-like box.

Exit codes:
    0    baked; every output was written.
    1    refused or failed (a bad option or value, a bad file or scene, an output that cannot be
         written, an error in Blender): one line on stderr says what and names the setting, object
         or path at fault; nothing was written.
    3    baked, but the time limit stopped the solve before its threshold: every output was written
         with the lighting reached so far; the report's stop reason and residual say how far.
    130  cancelled by SIGINT (Ctrl-C), 143 cancelled by SIGTERM: nothing was written.

Time limit: `--time-limit S` caps the bake at S seconds and keeps the best lighting reached by then;
0 means no limit; leaving it out keeps the file's own setting (the sidebar's Time Limit).

Nothing is lost: the input file is only read. Every output is first written as a hidden temporary
file beside its target (so a saved .blend's relative texture and library paths are remapped for
where it goes) and all of them are renamed into place together once the bake, the save and the
render have succeeded; a replaced .blend keeps its old bytes as `.blend1`, as Blender's own save
does. Every output path is checked, and the panel's Save EXR folder beside `--output` made, before
the bake starts.

Estimate: before baking, a line `radiosity bake: estimate: about 180,000 texels, 1,700 points, about 4 s` on stdout
gives the texels, points and time the sidebar would show (a range until this machine has baked a few
times); `--dry-run` prints it and stops.

Cluster: `--cluster tcp://HOST:PORT` lights the lightmap's texels on the workers of a running Dask
scheduler (`dask scheduler`, `dask worker tcp://HOST:PORT`); `--cluster local:N` starts N worker
processes on this computer for the bake. The scheduler is reached and every worker checked (Python,
embreex, xatlas) before the bake starts; otherwise one line says which is at fault.

Progress: a bake that runs longer than a few seconds prints a line on stderr every 4 s, such as
`radiosity bake: Bounces 45%, about 12 s left (8 s in)`; `--quiet` prints none. On failure the last
line of stderr is the one line that says why (with --quiet, the only one).

How it runs: this process checks the options and the output paths, then runs the bake in a child
process (scripts/bake_worker.py, in the same Python with the bpy module or the same Blender binary)
whose messages it keeps: Blender's warnings and tracebacks reach stderr only with --verbose. A
signal kills the child at once, rendering included, and every temporary file is removed.
"""
from __future__ import annotations

import argparse
import json
import math
import os
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

# Run as a file (by Python, or by Blender's --python, which puts no folder on sys.path at all), this
# script finds its sibling modules (scripts.*) and the engine (radiosity_addon) from the repository's root.
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from scripts.staged_outputs import OutputError, OutputSet

REPO = Path(__file__).resolve().parent.parent

EXIT_FAILED, EXIT_TIME_LIMIT = 1, 3
WORKER = Path(__file__).resolve().parent / "bake_worker.py"
EXIT_GRACE_SECONDS = 30  # how long a child that has reported may take to exit
MAX_SAMPLES = 1 << 24  # Cycles' own limit
JOB, STATUS, WORKER_OUTPUTS, PROGRESS = "job.json", "status.json", "worker_outputs.json", "progress.json"  # in the job folder
PROGRESS_EVERY = 4.0  # seconds between progress lines on stderr (the first comes this long into the bake)


class Refused(RuntimeError):
    """A bad option or value: refused before anything is read or written."""


class Cancelled(BaseException):
    def __init__(self, signum: int) -> None:
        super().__init__(signum)
        self.signum = signum


class _Parser(argparse.ArgumentParser):
    def error(self, message: str):  # one line, not usage + message
        raise Refused(message)


def _number(text: str) -> float:
    try:
        return float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number, got {text!r}") from None


def _threshold(text: str) -> float | str:
    return "auto" if text.strip().lower() == "auto" else _number(text)


def _integer(text: str) -> int:
    try:
        return int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a whole number, got {text!r}") from None


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(
        prog="bake.py", description="Bake radiosity into a .blend's materials.",
        formatter_class=argparse.RawDescriptionHelpFormatter,
        epilog="exit codes:\n"
               "  0    baked; every output written\n"
               "  1    refused or failed (one line on stderr says why); nothing written\n"
               "  3    baked, but the time limit stopped the solve: outputs written with the lighting so far\n"
               "  130  cancelled by SIGINT, 143 by SIGTERM; nothing written")
    parser.add_argument("file", nargs="?", help=".blend to bake (default: the loaded file, else the demo scene)")
    parser.add_argument("--quality", choices=("draft", "medium", "high", "reference"),
                        help="a quality preset: spacing relative to the scene's size and a threshold (default: the file's setting)")
    parser.add_argument("--spacing", type=_number,
                        help="point spacing (of the bounced light's solve) in scene units, > 0 (overrides --quality)")
    parser.add_argument("--texel-size", type=_number,
                        help="lightmap texel size in scene units, > 0 (overrides --quality; each object's Lightmap "
                             "Scale divides it)")
    parser.add_argument("--threshold", type=_threshold,
                        help="stop at this residual, a fraction of the emitted light in (0, 1), or 'auto': "
                             "once the unshot light changes no texel by half an 8-bit step")
    parser.add_argument("--visibility", choices=("auto", "on", "off"))
    for effect in ("colour", "interreflection", "unreachable"):
        parser.add_argument(f"--{effect}", choices=("auto", "on", "off"), help=f"override the automatic {effect} decision")
    parser.add_argument("--store", choices=("irradiance", "radiosity"),
                        help="what the lightmap holds: the light arriving (default; materials multiply it by their "
                             "colour) or the light leaving, colour included (for engines that expect it)")
    parser.add_argument("--time-limit", type=_number,
                        help="seconds the whole bake may take, >= 0 (0: no limit); when reached, the lighting "
                             "so far is kept and the exit code is 3")
    parser.add_argument("--cluster", metavar="ADDRESS",
                        help="light the texels on the workers of a Dask scheduler at tcp://HOST:PORT, or on N worker "
                             "processes of this computer with local:N (needs Dask: pip install -r requirements-cluster.txt); "
                             "'' for this computer (default: the file's Cluster setting)")
    parser.add_argument("--report", help="write the bake report as JSON here")
    parser.add_argument("--preview-dir", metavar="DIR",
                        help="write each preview of the bake (the lightmaps so far, one float EXR per object) into "
                             "DIR/NNNN/ as it is ready, and list them in DIR/previews.json; DIR must be new or "
                             "empty, and a failed or cancelled bake removes what it wrote there")
    parser.add_argument("--output", help="save the baked .blend here (the input itself: its old bytes become .blend1)")
    parser.add_argument("--render", help="render the baked result with Cycles to this PNG")
    parser.add_argument("--samples", type=_integer, default=16, help="Cycles samples for --render, >= 1 (default 16)")
    parser.add_argument("--verbose", action="store_true", help="show Blender's own messages, warnings and tracebacks")
    parser.add_argument("--dry-run", action="store_true",
                        help="check the options and the file, print the estimated texels, points and time (from this "
                             "machine's earlier bakes), and stop: nothing is baked or written")
    parser.add_argument("--quiet", action="store_true",
                        help=f"print no progress lines (otherwise a bake prints one on stderr every {PROGRESS_EVERY:g} s, "
                             "each starting 'radiosity bake: ' and a phase; a failure's one line comes last)")
    return parser


NUMBER_OPTIONS = ("--spacing", "--texel-size", "--threshold", "--time-limit", "--samples")


def _attach_negative_numbers(argv: list[str]) -> list[str]:
    """`--spacing -1e-3` as `--spacing=-1e-3`: argparse takes a value that starts with '-' and is not
    a plain negative integer or decimal for an option, and would say "expected one argument"."""
    joined, i = [], 0
    while i < len(argv):
        if argv[i] in NUMBER_OPTIONS and i + 1 < len(argv) and argv[i + 1].startswith("-"):
            try:
                float(argv[i + 1])
            except ValueError:
                pass
            else:
                joined.append(f"{argv[i]}={argv[i + 1]}")
                i += 2
                continue
        joined.append(argv[i])
        i += 1
    return joined


def parse_args(argv: list[str]) -> argparse.Namespace:
    """Parse and check every value as given, before Blender can clamp it."""
    args = build_parser().parse_args(_attach_negative_numbers(argv))
    if args.spacing is not None and not (math.isfinite(args.spacing) and args.spacing > 0):
        raise Refused(f"--spacing must be a finite number of scene units > 0, got {args.spacing:g}")
    if args.texel_size is not None and not (math.isfinite(args.texel_size) and args.texel_size > 0):
        raise Refused(f"--texel-size must be a finite number of scene units > 0, got {args.texel_size:g}")
    if args.threshold not in (None, "auto") and not (math.isfinite(args.threshold) and 0 < args.threshold < 1):
        raise Refused(f"--threshold must be between 0 and 1 (exclusive) or 'auto', got {args.threshold:g}")
    if args.time_limit is not None and not (math.isfinite(args.time_limit) and args.time_limit >= 0):
        raise Refused(f"--time-limit must be a finite number of seconds >= 0 (0: no limit), got {args.time_limit:g}")
    if not 1 <= args.samples <= MAX_SAMPLES:
        raise Refused(f"--samples must be a whole number from 1 to {MAX_SAMPLES}, got {args.samples}")
    if args.cluster and args.cluster.strip():
        args.cluster = _cluster_address(args.cluster)
    return args


def _cluster_address(text: str) -> str:
    """--cluster's address, checked for its form and for Dask being installed (nothing is reached yet:
    the bake connects to the scheduler, and checks its workers, before it starts)."""
    from radiosity_addon.cluster import INSTALL_HINT, check_address, dask_missing

    try:
        address = check_address(text)
    except ValueError as error:
        raise Refused(f"--cluster: {error}") from None
    if dask_missing():
        raise Refused(f"--cluster needs Dask, which is not installed: {INSTALL_HINT}")
    return address


def script_args() -> list[str]:
    if "--" in sys.argv:
        return sys.argv[sys.argv.index("--") + 1:]
    if Path(sys.argv[0]).resolve() == Path(__file__).resolve():
        return sys.argv[1:]
    return []


def one_line(text: str, limit: int = 400) -> str:
    """Whitespace folded, Blender's "Error: " prefix dropped, at most `limit` characters."""
    text = " ".join(str(text).split()).removeprefix("Error: ")
    return text if len(text) <= limit else text[:limit - 3] + "..."


# ---------------------------------------------------------------------------------------------------
# This process: check, stage, supervise the child (scripts/bake_worker.py), commit.

_signals: list[int] = []


def _on_signal(signum: int, _frame) -> None:
    _signals.append(signum)


def _check_cancel() -> None:
    if _signals:
        raise Cancelled(_signals[0])


def _in_blender_binary() -> bool:
    bpy = sys.modules.get("bpy")
    return bpy is not None and bool(getattr(bpy.app, "binary_path", ""))


def _input_path(args: argparse.Namespace) -> str | None:
    if args.file:
        path = os.path.abspath(os.path.expanduser(args.file))
        if not os.path.exists(path):
            raise Refused(f"no such file: {args.file}")
        if not os.path.isfile(path):
            raise Refused(f"{args.file} is not a file")
        if not os.access(path, os.R_OK):
            raise Refused(f"cannot read {args.file}")
        return path
    if _in_blender_binary():
        import bpy

        return bpy.data.filepath or None
    return None


def _worker_command(job_dir: str) -> list[str]:
    if _in_blender_binary():
        import bpy

        return [bpy.app.binary_path, "-b", "--python-exit-code", "1", "--python", str(WORKER), "--", job_dir]
    return [sys.executable, str(WORKER), job_dir]


def _die_with_parent() -> None:
    """In the child: be killed if this process dies, even by SIGKILL (Linux)."""
    try:
        import ctypes

        ctypes.CDLL(None, use_errno=True).prctl(1, signal.SIGKILL)  # PR_SET_PDEATHSIG
    except (OSError, AttributeError):
        pass


class ProgressPrinter:
    """Prints the child's latest progress (its PROGRESS file) on stderr every PROGRESS_EVERY seconds
    while the bake runs, with the time since the bake began."""

    def __init__(self, path: str) -> None:
        self.path = path
        self.began: float | None = None  # when the bake's first progress appeared
        self.printed = 0.0

    def poll(self) -> None:
        now = time.monotonic()
        if self.began is not None and now - self.printed < PROGRESS_EVERY:
            return
        progress = _read_json(self.path)
        if progress is None:
            return
        if self.began is None:
            self.began = self.printed = now
            return
        if progress.get("fraction", 0) >= 1.0:  # baked: saving and rendering print their own steps
            return
        self.printed = now
        print(f"radiosity bake: {progress['line']} ({now - self.began:.0f} s in)", file=sys.stderr, flush=True)


def _run_worker(job_dir: str, verbose: bool, quiet: bool = False) -> dict:
    """Run the bake in a child; returns its status, or raises Cancelled (child killed) or
    RuntimeError (child died without reporting)."""
    log_path = os.path.join(job_dir, "worker.log")
    status_path = os.path.join(job_dir, STATUS)
    env = dict(os.environ, TMPDIR=os.path.join(job_dir, "tmp"))  # Blender's session folder goes in here too
    os.mkdir(env["TMPDIR"])
    with open(log_path, "wb") as log:
        # preexec_fn is unsafe in a process with threads, as Blender's own is
        die_with_parent = _die_with_parent if sys.platform.startswith("linux") and not _in_blender_binary() else None
        process = subprocess.Popen(_worker_command(job_dir), stdin=subprocess.DEVNULL, stderr=None if verbose else log,
                                   env=env, start_new_session=True, preexec_fn=die_with_parent)
        reported_at = None
        printer = None if quiet else ProgressPrinter(os.path.join(job_dir, PROGRESS))
        while True:
            if printer is not None:
                printer.poll()
            if _signals:
                _kill(process)
                raise Cancelled(_signals[0])
            try:
                code = process.wait(timeout=0.05)
                break
            except subprocess.TimeoutExpired:
                pass
            if reported_at is None and os.path.exists(status_path):
                reported_at = time.monotonic()
            if reported_at is not None and time.monotonic() - reported_at > EXIT_GRACE_SECONDS:
                _kill(process)
                raise RuntimeError(f"Blender did not exit within {EXIT_GRACE_SECONDS} s of finishing the bake")
    status = _read_json(status_path)
    if status is not None and code == 0:
        return status
    if status is not None and "error" in status:
        return status
    if code < 0:
        name = signal.Signals(-code).name
        cause = ("it was killed, probably for lack of memory: use a larger --spacing" if -code == signal.SIGKILL
                 else f"Blender crashed ({name})")
    else:
        cause = f"Blender exited with code {code}"
    last = _last_line(log_path)
    return {"error": f"{cause} {'after' if status else 'before'} finishing the bake" + (f"; its last message: {last}" if last else "")}


def _kill(process: subprocess.Popen) -> None:
    """Kill the child and anything it started (it leads its own session) at once."""
    try:
        if hasattr(os, "killpg"):
            os.killpg(process.pid, signal.SIGKILL)
        else:  # Windows
            process.kill()
    except (ProcessLookupError, PermissionError):
        pass
    process.wait()


def _read_json(path: str) -> dict | None:
    try:
        with open(path, encoding="utf-8") as handle:
            return json.load(handle)
    except (OSError, ValueError):
        return None


def _write_json(path: str, data: dict) -> None:
    """Written whole or not at all: a reader never sees half of it."""
    with open(path + ".part", "w", encoding="utf-8") as handle:
        json.dump(data, handle, indent=2)
    os.replace(path + ".part", path)


def _last_line(path: str) -> str:
    try:
        with open(path, encoding="utf-8", errors="replace") as handle:
            lines = [line.strip() for line in handle if line.strip()]
    except OSError:
        return ""
    return one_line(lines[-1], 200) if lines else ""


def supervise(argv: list[str]) -> int:
    previous = {s: signal.signal(s, _on_signal) for s in (signal.SIGINT, signal.SIGTERM)}
    job_dir = tempfile.mkdtemp(prefix="radiosity_bake_")
    outputs = OutputSet()
    previews = PreviewDir(None)
    committed = False
    try:
        args = parse_args(argv)
        input_path = _input_path(args)
        requested = [(option, getattr(args, option[2:])) for option in ("--output", "--render", "--report")]
        outputs = OutputSet.plan([(o, p) for o, p in requested if p], input_path)
        outputs.reserve()
        previews = PreviewDir(args.preview_dir)
        _check_cancel()
        _write_json(os.path.join(job_dir, JOB), {"argv": argv, "input": input_path, "outputs": outputs.to_dict(),
                                                 "preview_dir": previews.folder})
        status = _run_worker(job_dir, args.verbose, args.quiet)
        _adopt_worker_outputs(outputs, job_dir)
        if "error" in status:
            raise RuntimeError(status["error"])
        for note in status.get("notes", []):
            print(note)
        if status.get("dry_run"):
            print(status["summary"])
            return 0
        committed = _commit(outputs)
        print(status["summary"])
        return EXIT_TIME_LIMIT if status.get("time_limited") else 0
    except Cancelled as cancel:
        print(f"radiosity bake cancelled ({signal.Signals(cancel.signum).name}); nothing was written", file=sys.stderr)
        return 128 + cancel.signum
    except (Refused, OutputError, RuntimeError, OSError) as error:
        print(f"radiosity bake failed: {one_line(error)}", file=sys.stderr)
        return EXIT_FAILED
    except Exception as error:  # noqa: BLE001 - a bug of this script: still one line, still nothing written
        print(f"radiosity bake failed: unexpected {type(error).__name__}: {one_line(error)}", file=sys.stderr)
        return EXIT_FAILED
    finally:
        if not committed:
            _adopt_worker_outputs(outputs, job_dir)
            outputs.discard()
            previews.discard()
        shutil.rmtree(job_dir, ignore_errors=True)
        for signum, handler in previous.items():
            signal.signal(signum, handler)


class PreviewDir:
    """--preview-dir's folder, absolute: made now if new; refused (one line) if it holds anything or
    cannot be made, so a bake never writes among the user's files. `discard` removes what a failed or
    cancelled bake wrote there, and the folder too if the bake made it."""

    def __init__(self, path: str | None) -> None:
        self.folder, self.made = None, False
        if not path:
            return
        folder = os.path.abspath(path)
        if os.path.exists(folder) and not os.path.isdir(folder):
            raise Refused(f"--preview-dir {path}: not a folder")
        if os.path.isdir(folder) and os.listdir(folder):
            raise Refused(f"--preview-dir {path}: the folder is not empty (previews go into a new or empty folder)")
        self.made = not os.path.isdir(folder)
        try:
            os.makedirs(folder, exist_ok=True)
        except OSError as error:
            raise Refused(f"--preview-dir {path}: cannot make the folder ({error.strerror})") from None
        self.folder = folder

    def discard(self) -> None:
        if self.folder is None or not os.path.isdir(self.folder):
            return
        for name in os.listdir(self.folder):
            target = os.path.join(self.folder, name)
            if os.path.isdir(target):
                shutil.rmtree(target, ignore_errors=True)
            else:
                os.unlink(target)
        if self.made:
            os.rmdir(self.folder)


def _adopt_worker_outputs(outputs: OutputSet, job_dir: str) -> None:
    """Take over the outputs the child planned itself (Save EXR's file, known only once the .blend
    is open), once."""
    path = os.path.join(job_dir, WORKER_OUTPUTS)
    extra = _read_json(path)
    if extra is not None:
        outputs.extend(OutputSet.from_dict(extra))
        os.unlink(path)


def _commit(outputs: OutputSet) -> bool:
    """Rename the outputs into place with SIGINT/SIGTERM held; a signal that came meanwhile undoes it."""
    held = {signal.SIGINT, signal.SIGTERM}
    can_hold = hasattr(signal, "pthread_sigmask")
    if can_hold:
        signal.pthread_sigmask(signal.SIG_BLOCK, held)
    try:
        _check_cancel()
        outputs.commit()
        pending = (signal.sigpending() & held) if can_hold else set()
        if pending or _signals:
            outputs.undo()
            raise Cancelled(_signals[0] if _signals else min(pending))
        outputs.finish()
        return True
    finally:
        if can_hold:
            signal.pthread_sigmask(signal.SIG_UNBLOCK, held)  # a held signal is delivered (and recorded) here


def main() -> int:
    return supervise(script_args())


if __name__ == "__main__":
    code = main()
    sys.stdout.flush()
    if code:
        sys.exit(code)
