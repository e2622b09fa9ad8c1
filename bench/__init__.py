"""The studies and benchmarks. Each runs as a module from the repository's root, so the engine
(radiosity_addon), these modules and scripts/ import by their package names:

    .venv/bin/python -m bench.NAME [options]

docs/benchmarks.md lists them, what each measures and what it writes.
"""
