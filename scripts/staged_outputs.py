"""A bake's output files, written all together or not at all (standard library only).

Each output is first written as a hidden temporary file in its target's own directory: a .blend
saved there already has its relative paths (`//wood.png`, linked libraries) remapped for that
directory, and the final rename never crosses a file system or a mount (a bind mount makes
`st_dev` comparisons lie, so none is made). `commit` renames every staged file onto its target; if
one rename fails, the ones already done are undone, so the targets are as they were. A target that
already exists is kept aside until every rename has succeeded (`finish`, or `undo` to put it back); an existing .blend that is replaced
becomes its `.blend1` backup, as Blender's own save does.

Every name the set will create (staged files, missing directories) is fixed by `plan` before anything
is made, so a process that only knows the plan (`to_dict`) can remove what is left of it (`discard`)
whatever moment the writer was stopped at.
"""
from __future__ import annotations

import os
import secrets
import stat
from dataclasses import asdict, dataclass, field

STAGING_TAG = ".radiosity-"  # in every staged file's name, hidden by a leading dot


class OutputError(RuntimeError):
    """An output path that cannot be written; the message names the option and the path."""


@dataclass
class Output:
    option: str  # what the user set: "--output", "--report", "--render", "Save EXR"
    target: str  # absolute final path
    staged: str  # hidden temporary file beside the target
    backup: str | None = None  # where a replaced .blend's old bytes go (target + "1")


@dataclass
class OutputSet:
    outputs: list[Output] = field(default_factory=list)
    missing_dirs: list[str] = field(default_factory=list)  # directories `reserve` creates, parents first

    @classmethod
    def plan(cls, requested: list[tuple[str, str]], input_path: str | None = None) -> OutputSet:
        """Check the requested (option, path) pairs and name their staged files; nothing is written.
        Refuses a directory as a target, two outputs on one path, and overwriting the input with
        anything but the .blend (`--output`)."""
        outputs: list[Output] = []
        taken: dict[str, str] = {}
        source = _identity(input_path) if input_path else None
        for option, path in requested:
            target = os.path.abspath(os.path.expanduser(path))
            if os.path.isdir(target):
                raise OutputError(f"{option} {path} is a directory; give a file name")
            if source is not None and _identity(target) == source and option != "--output":
                raise OutputError(f"{option} {path} is the input file; it would be overwritten")
            backup = target + "1" if option == "--output" and target.endswith(".blend") else None
            for name, claimant in ((target, option), (backup, f"the backup of {option}")):
                if name is None:
                    continue
                key = _identity(name)
                if key in taken:
                    raise OutputError(f"{claimant} and {taken[key]} are the same file ({path}); give each its own path")
                taken[key] = claimant
            directory, name = os.path.split(target)
            suffix = os.path.splitext(name)[1]
            staged = os.path.join(directory, f".{name}{STAGING_TAG}{secrets.token_hex(4)}{suffix}")
            outputs.append(Output(option, target, staged, backup))
        missing: list[str] = []
        for output in outputs:
            directory = os.path.dirname(output.target)
            chain = []
            while directory and not os.path.exists(directory):
                chain.append(directory)
                directory = os.path.dirname(directory)
            for d in reversed(chain):
                if d not in missing:
                    missing.append(d)
        return cls(outputs, missing)

    def extend(self, other: OutputSet) -> None:
        self.outputs += other.outputs
        self.missing_dirs += [d for d in other.missing_dirs if d not in self.missing_dirs]

    def staged(self, option: str) -> str | None:
        return next((o.staged for o in self.outputs if o.option == option), None)

    def target(self, option: str) -> str | None:
        return next((o.target for o in self.outputs if o.option == option), None)

    def reserve(self) -> None:
        """Make the missing directories and an empty staged file per output: proof, before any work,
        that each target's directory takes a new file. On failure nothing is left."""
        try:
            for directory in self.missing_dirs:
                try:
                    os.mkdir(directory)
                except FileExistsError:
                    pass
                except OSError as error:
                    raise OutputError(f"cannot make the folder {directory}: {error.strerror}") from None
            for output in self.outputs:
                try:
                    os.close(os.open(output.staged, os.O_CREAT | os.O_EXCL | os.O_WRONLY, 0o666))
                except OSError as error:
                    folder = os.path.dirname(output.target)
                    raise OutputError(f"cannot write {output.option} {output.target}: "
                                      f"{error.strerror} (in {folder})") from None
        except OutputError:
            self.discard()
            raise

    def commit(self) -> None:
        """Rename every staged file onto its target, all or none: on a failure the renames already
        done are undone and OutputError names the output at fault. Replaced files stay aside until
        `finish` (or come back with `undo`)."""
        self._done: list[tuple[str, str]] = []  # renames made, in order
        self._aside: list[str] = []  # replaced files
        current = None
        try:
            for output in self.outputs:
                current = output
                keep_mode = None
                if os.path.lexists(output.target):
                    keep_mode = stat.S_IMODE(os.stat(output.target).st_mode)
                    if output.backup is not None:
                        if os.path.lexists(output.backup):
                            self._move(output.backup, _aside_name(output.backup), aside=True)
                        self._move(output.target, output.backup)
                    else:
                        self._move(output.target, _aside_name(output.target), aside=True)
                if keep_mode is not None:
                    os.chmod(output.staged, keep_mode)
                self._move(output.staged, output.target)
        except OSError as error:
            self.undo()
            raise OutputError(f"cannot write {current.option} {current.target}: {error.strerror}; "
                              "no output was written") from None

    def _move(self, source: str, destination: str, aside: bool = False) -> None:
        os.rename(source, destination)
        self._done.append((source, destination))
        if aside:
            self._aside.append(destination)

    def undo(self) -> None:
        """Put back what `commit` renamed (the targets as they were) and remove the staged files."""
        for source, destination in reversed(getattr(self, "_done", [])):
            try:
                os.rename(destination, source)
            except OSError:
                pass
        self._done, self._aside = [], []
        self.discard()

    def finish(self) -> None:
        """After a commit that stands: drop the replaced files kept aside."""
        for name in getattr(self, "_aside", []):
            _remove(name)
        self._done, self._aside = [], []
        self.missing_dirs = []  # they hold outputs now

    def discard(self) -> None:
        """Remove every staged file (and what a writer may have left beside one: Blender's `@` save
        file and `1` backup) and the directories `reserve` made, if they are empty."""
        for output in self.outputs:
            for name in (output.staged, output.staged + "@", output.staged + "1"):
                _remove(name)
        for directory in reversed(self.missing_dirs):
            try:
                os.rmdir(directory)
            except OSError:
                pass

    def to_dict(self) -> dict:
        return asdict(self)

    @classmethod
    def from_dict(cls, data: dict) -> OutputSet:
        return cls([Output(**o) for o in data["outputs"]], list(data["missing_dirs"]))


def _identity(path: str) -> tuple:
    """Equal for two names of one file: (device, inode) when it exists, else the resolved path."""
    try:
        info = os.stat(path)
        return ("inode", info.st_dev, info.st_ino)
    except OSError:
        return ("path", os.path.normcase(os.path.realpath(path)))


def _aside_name(path: str) -> str:
    directory, name = os.path.split(path)
    return os.path.join(directory, f".{name}{STAGING_TAG}{secrets.token_hex(4)}.old")


def _remove(path: str) -> None:
    try:
        os.unlink(path)
    except OSError:  # already gone, or never made
        pass
