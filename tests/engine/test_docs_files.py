"""docs/ holds the prose and the pictures that it and the README cite, and nothing else; every
picture cited comes from a result under bench/results/, and every result there is stamped with the
commit, the date and the command that made it (bench/results.py writes them so)."""
from __future__ import annotations

import json
import re
from datetime import datetime
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
LINK = re.compile(r"\]\(([^)\s#]+)")  # the target of a Markdown link or image
PICTURES = (".png", ".jpg", ".jpeg", ".gif", ".svg")
STAMP = ("commit", "date", "command")


def cited(root: Path) -> dict[Path, list[str]]:
    """Every local file the README and docs/*.md link to -> the documents that link to it."""
    found: dict[Path, list[str]] = {}
    for document in [root / "README.md", *sorted((root / "docs").glob("*.md"))]:
        for target in LINK.findall(document.read_text(encoding="utf-8")):
            if "://" not in target:
                found.setdefault((document.parent / target).resolve(), []).append(document.name)
    return found


def unstamped(name: str, data) -> list[str]:
    if not isinstance(data, dict):
        return [f"bench/results/{name} is not a JSON object"]
    missing = [key for key in STAMP if not isinstance(data.get(key), str) or not data[key]]
    if missing:
        return [f"bench/results/{name} lacks {', '.join(missing)}"]
    problems = []
    if not re.fullmatch(r"[0-9a-f]{7,40}", data["commit"]):
        problems.append(f"bench/results/{name}: {data['commit']!r} is not a commit")
    try:
        datetime.fromisoformat(data["date"])
    except ValueError:
        problems.append(f"bench/results/{name}: {data['date']!r} is not an ISO date")
    return problems


def problems(root: Path) -> list[str]:
    """What breaks the rules of the module docstring in the tree at `root`."""
    docs, results = root / "docs", root / "bench" / "results"
    found: list[str] = []
    stamped = {path.name: json.loads(path.read_text(encoding="utf-8")) for path in sorted(results.glob("*.json"))}
    for name, data in stamped.items():
        found += unstamped(name, data)
    stamped = {name: data for name, data in stamped.items() if isinstance(data, dict)}
    tables = {table: name for name, data in stamped.items() for table in data.get("tables", [])}
    made = {picture: name for name, data in stamped.items() for picture in data.get("pictures", [])}
    for path in sorted(results.iterdir()):
        if path.suffix != ".json" and path.name not in tables:
            found.append(f"bench/results/{path.name} is named under no result's tables")
    found += [f"{name} names the table {table}, which is not in bench/results/" for table, name in tables.items()
              if not (results / table).is_file()]
    found += [f"{name} names the picture {picture}, which is not in docs/" for picture, name in made.items()
              if not (docs / picture).is_file()]
    links = cited(root)
    for path, documents in sorted(links.items()):
        if path.suffix.lower() not in PICTURES:
            continue
        where = ", ".join(sorted(set(documents)))
        if not path.is_file():
            found.append(f"{where} cites {path.name}, which does not exist")
        elif path.parent != docs.resolve():
            found.append(f"{where} cites {path.name} outside docs/")
        elif path.name not in made:
            found.append(f"{where} cites {path.name}, which no result under bench/results/ names as its picture")
    found += [f"docs/{path.name} is cited by neither the README nor docs/" for path in sorted(docs.iterdir())
              if path.resolve() not in links]
    return found


def test_docs_and_results_follow_the_rules():
    assert problems(ROOT) == []


def test_the_check_finds_each_kind_of_fault(tmp_path):
    """An uncited file, a cited picture no result names, an unstamped result and a stray table."""
    (tmp_path / "docs").mkdir()
    (tmp_path / "bench" / "results").mkdir(parents=True)
    (tmp_path / "README.md").write_text("![a](docs/a.png) ![b](docs/b.png) [more](docs/more.md)")
    (tmp_path / "docs" / "more.md").write_text("Prose.")
    for name in ("a.png", "b.png", "stray.png"):
        (tmp_path / "docs" / name).write_bytes(b"png")
    (tmp_path / "bench" / "results" / "made.json").write_text(json.dumps(
        {"commit": "0123abc", "date": "2026-01-02T03:04:05+00:00", "command": "python -m bench.made",
         "pictures": ["a.png"], "tables": ["made.csv"]}))
    (tmp_path / "bench" / "results" / "made.csv").write_text("x\n1\n")
    assert problems(tmp_path) == ["README.md cites b.png, which no result under bench/results/ names as its picture",
                                  "docs/stray.png is cited by neither the README nor docs/"]
    (tmp_path / "bench" / "results" / "old.json").write_text(json.dumps({"rows": []}))
    (tmp_path / "bench" / "results" / "loose.csv").write_text("x\n")
    assert problems(tmp_path)[:2] == ["bench/results/old.json lacks commit, date, command",
                                      "bench/results/loose.csv is named under no result's tables"]
