"""One error family for every input psp reads.

Each error names the file, the field and the problem so the CLI can print
``error: <file>: <field>: <problem>`` without a traceback.
"""

from __future__ import annotations

import errno
from pathlib import Path


class PspError(Exception):
    """Base of all user-facing psp errors (bad input, bad parameters)."""

    def __init__(
        self, problem: str, *, file: str | Path | None = None, field: str | None = None, hint: str | None = None
    ):
        self.problem = problem
        self.file = str(file) if file is not None else None
        self.field = field
        self.hint = hint
        super().__init__(self.message())

    def message(self) -> str:
        parts = [p for p in (self.file, self.field) if p]
        parts.append(self.problem)
        return ": ".join(parts)


class MapError(PspError):
    """A map folder, Info.dat or difficulty file is missing, malformed or unsupported."""


class ReplayError(PspError):
    """A BSOR/XROR replay is truncated, corrupted or holds invalid values."""


class SimulationError(PspError):
    """TorchSaber was given inputs it cannot score (shapes, NaN poses, empty maps)."""


class WorldError(PspError):
    """Bad parameters for building the synthetic world."""


class TableError(PspError):
    """A score table is malformed (missing column, NaN, out-of-range score, ...)."""


class WorkspaceError(PspError):
    """A workspace lacks files a command needs, or holds inconsistent ones."""


class ModelError(PspError):
    """Bad player-model or training parameters, or a checkpoint that does not fit this code or workspace."""


class ExecutorError(PspError):
    """A job backend cannot run: its extra is not installed, its cluster cannot be reached, or a worker died."""


class PhysicsError(SimulationError):
    """Physics tracking was given motion it cannot follow (NaN poses, no frames, not 60 Hz)."""


class OutputError(PspError):
    """The storage refuses: a read-only folder, a full disk, a quota, a file-size limit (issue 28).

    Raised by generator.io's atomic writers (naming the final path; the temporary file is removed, the final
    path keeps what it held) and by the CLI for any other such OSError, so it prints one line, not a traceback.
    """


# errno values that mean "the storage refuses", not a bug or a bad input
STORAGE_ERRNOS = frozenset({errno.EPERM, errno.EACCES, errno.EFBIG, errno.ENOSPC, errno.EROFS, errno.EDQUOT})
FULL_ERRNOS = frozenset({errno.ENOSPC, errno.EDQUOT, errno.EFBIG})  # only ever a write


def output_error(exc: OSError, path: str | Path | None = None) -> OutputError:
    """The OutputError for storage failure ``exc``: of a write of ``path`` when given, else of whatever the OSError
    names (which may be a read: permission denied then says only that)."""
    target = path if path is not None else (exc.filename or None)
    reason = exc.strerror or str(exc)
    writing = path is not None or exc.errno in FULL_ERRNOS or exc.errno == errno.EROFS
    if exc.errno in FULL_ERRNOS:
        hint = "free some disk space (or raise the quota or file-size limit) and run the command again"
    elif writing:
        hint = "make the folder writable (or write elsewhere) and run the command again"
    else:
        hint = "check the path's permissions (a writing command needs a writable workspace) and run it again"
    return OutputError(
        f"cannot write ({reason})" if writing else reason, file=target, hint=hint + "; finished parts are kept"
    )
