"""The README's picture: the built-in demo box as scripts/demo.sh bakes it, rendered by Cycles from
the baked textures.

    .venv/bin/python -m bench.demo_picture    # about a minute; writes docs/demo.png, bench/results/demo.json

Runs scripts/demo.sh with this Python's virtual environment, then copies its out/demo.png into docs/
and keeps its report's figures beside the stamp.
"""
from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

from bench import results
from bench.results import DOCS, RESULTS, ROOT

REPORT_FIELDS = ("vpl_count", "texel_count", "residual", "stop_reason", "seconds")


def main() -> int:
    venv = Path(sys.executable).parent.parent
    subprocess.run(["bash", str(ROOT / "scripts" / "demo.sh")], cwd=ROOT, check=True, env={**os.environ, "VENV": str(venv)})
    picture = DOCS / "demo.png"
    shutil.copyfile(ROOT / "out" / "demo.png", picture)
    report = json.loads((ROOT / "out" / "demo_report.json").read_text())
    data = {"report": {key: report[key] for key in REPORT_FIELDS if key in report}}
    results.write(RESULTS / "demo.json", data, "bash scripts/demo.sh (then out/demo.png copied to docs/demo.png)",
                  pictures=[picture])
    print(f"wrote {picture} and {RESULTS / 'demo.json'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
