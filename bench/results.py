"""Where the benchmarks put what they measure. A result is bench/results/NAME.json (with the CSV
tables it names under "tables" beside it), stamped with the commit that made it, the date (UTC)
and the command that ran; a picture that the README or docs/ cites goes into docs/ and is named
under its result's "pictures" (tests/engine/test_docs_files.py checks both)."""
from __future__ import annotations

import json
import subprocess
import sys
from datetime import UTC, datetime
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
RESULTS = ROOT / "bench" / "results"
DOCS = ROOT / "docs"


def commit() -> str:
    """This checkout's short commit ("unknown" outside git)."""
    try:
        return subprocess.run(["git", "-C", str(ROOT), "rev-parse", "--short", "HEAD"], capture_output=True,
                              text=True, check=True).stdout.strip()
    except (OSError, subprocess.CalledProcessError):
        return "unknown"


def command_line(module: str, argv: list[str] | None = None) -> str:
    """The command line that runs `module` (bench.NAME) with `argv` (default: this process's)."""
    return " ".join(["python -m", module, *(sys.argv[1:] if argv is None else argv)]).strip()


def stamped(data: dict, command: str, pictures: list[str] = (), tables: list[str] = ()) -> dict:
    """`data` with the stamp first: commit, date, command, then the names of its pictures (in
    docs/) and tables (beside the JSON), if any."""
    head = {"commit": commit(), "date": datetime.now(UTC).isoformat(timespec="seconds"), "command": command}
    if pictures:
        head["pictures"] = [Path(p).name for p in pictures]
    if tables:
        head["tables"] = [Path(t).name for t in tables]
    return {**head, **{k: v for k, v in data.items() if k not in head}}


def write(path: Path, data: dict, command: str, pictures: list[str] = (), tables: list[str] = (),
          **dumps) -> dict:
    """Write `data` stamped to `path` (JSON; `dumps` as json.dumps takes them); returns what it wrote."""
    out = stamped(data, command, pictures, tables)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(out, **{"indent": 1, **dumps}) + "\n")
    return out
