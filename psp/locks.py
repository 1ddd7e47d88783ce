"""One writer at a time per workspace: the lock ``psp``'s writing commands take (issue 28).

``WS/.psp.lock`` is held with ``filelock`` (``fcntl.flock`` on POSIX): the kernel drops it when the holder dies,
so a crash (even ``kill -9``) never leaves the workspace locked. Beside it, ``WS/.psp.lock.json`` names the holder
(command line, pid, host, start time); it is written atomically once the lock is held and removed on release. A
second command waits up to ``--wait SECONDS`` (default 0: it refuses at once) and then refuses with a
WorkspaceError naming the running command and its pid. A sidecar left by a holder that died (its pid no longer
runs, or the lock was free) is stale: the next command reports it on stderr, removes the temporary files the dead
holder's atomic writes left (``.<name>.<random>.tmp``: a kill -9 skips their cleanup) and takes the lock.

The lock belongs to the process that took it: a worker it forks (``--workers N``) neither releases it nor keeps it
(filelock closes its descriptor in the child), so after a ``kill -9`` of the command the next one may start while
an orphaned worker finishes its job; executor jobs write their files atomically and are seed-keyed, so such a
late write holds the same bytes the rerun writes. A child process that runs ``psp`` itself on the same
workspace (``PSP_WORKSPACE_LOCK`` in its environment names the held lock) does not take it again, nor do the ranks
of a ``torchrun`` job but rank 0 (``train-generator --distributed``: rank 0 writes, the others follow it).

Which commands lock: ``world``, ``ingest`` and ``demo`` lock their ``--out`` (made if absent); ``train-generator``,
``generate``, ``fit``, ``report``, ``playtest`` and ``recommend --maps`` lock their ``--workspace`` when it is one
(it holds a ``manifest.json``; otherwise the command's own error says what is missing and nothing is written). Reading
commands (``simulate``, ``view``, ``recommend`` without ``--maps``) take no lock. On file systems without ``flock``
(some network mounts) filelock falls back to a lock file whose presence is the lock.
"""

from __future__ import annotations

import contextlib
import datetime as _dt
import json
import os
import re
import socket
import sys
from collections.abc import Iterator
from pathlib import Path

import filelock

from generator.errors import WorkspaceError
from generator.io import write_json_atomic
from psp.workspace import Workspace

ENV = "PSP_WORKSPACE_LOCK"
TEMP = re.compile(r"^\..+\.[a-z0-9_]{8}\.tmp$")  # generator.io.atomic_path's temporary files (tempfile.mkstemp)
# command → (attribute naming the workspace, whether the command creates the workspace)
WRITERS = {
    "world": ("out", True),
    "ingest": ("out", True),
    "demo": ("out", True),
    "train-generator": ("workspace", False),
    "generate": ("workspace", False),
    "fit": ("workspace", False),
    "report": ("workspace", False),
    "playtest": ("workspace", False),
    "recommend": ("workspace", False),
}


def lock_path(root: str | Path) -> Path:
    return Workspace.at(root).lock_file


def sidecar_path(lock: Path) -> Path:
    return lock.with_name(lock.name + ".json")


def workspace_to_lock(args) -> Path | None:
    """The workspace folder a parsed command line writes into, or None (a reading command, no workspace)."""
    command = getattr(args, "command", None)
    if command not in WRITERS:
        return None
    if os.environ.get("TORCHELASTIC_RUN_ID") is not None and os.environ.get("RANK", "0") != "0":
        return None  # a torchrun rank but the first: rank 0 holds the job's lock
    attr, creates = WRITERS[command]
    if command == "recommend" and getattr(args, "maps", None) is None:
        return None  # ranking only reads; --maps caches rollouts in WS
    root = getattr(args, attr, None)
    if root is None:
        return None  # e.g. psp fit --scores FILE --out DIR: no workspace
    root = Path(root)
    if creates:
        if root.exists() and not root.is_dir():
            return None  # the command reports it
        return root
    # a folder without a manifest is no workspace (yet): the command says so, and nothing is written into it
    return root if Workspace.at(root).manifest.is_file() else None


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    except (OSError, ValueError, OverflowError):
        return False
    return True


def read_holder(lock: Path) -> dict | None:
    """The sidecar's record of who holds (or held) ``lock``; None when absent or unreadable."""
    try:
        rec = json.loads(sidecar_path(lock).read_text())
    except (OSError, ValueError):
        return None
    return rec if isinstance(rec, dict) else None


def describe(rec: dict | None) -> str:
    if not rec:
        return "another psp command"
    return f"`{rec.get('command', 'psp')}` (pid {rec.get('pid')} on {rec.get('host')}, started {rec.get('started')})"


def _busy(lock: Path, wait: float) -> WorkspaceError:
    rec = read_holder(lock)
    who = describe(rec)
    pid = rec.get("pid") if rec else None
    if isinstance(pid, int) and rec.get("host") == socket.gethostname() and not _alive(pid):
        who += " (that pid is not running here: the holder runs in another process namespace)"
    waited = f" after waiting {wait:g} s" if wait > 0 else ""
    return WorkspaceError(
        f"workspace is in use by {who}{waited}",
        file=lock.parent,
        field="lock",
        hint="wait for it to finish, or rerun as `psp --wait SECONDS ...` to wait for it",
    )


def _recover_stale(lock: Path, out) -> None:
    """A sidecar left behind means its holder died: say so, and remove the temporary files of its atomic writes
    (generator.io names them ``.<name>.<8 random>.tmp``; a kill -9 skips their cleanup). Safe: we hold the lock."""
    rec = read_holder(lock)
    if rec is None:
        return
    left = [p for p in lock.parent.rglob(".*.tmp") if TEMP.match(p.name) and p.is_file()]
    for p in left:
        with contextlib.suppress(OSError):
            p.unlink()
    swept = f"; removed {len(left)} temporary file{'s' if len(left) != 1 else ''} it left" if left else ""
    print(f"note: recovered a stale workspace lock: {describe(rec)} did not finish{swept}", file=out)


@contextlib.contextmanager
def workspace_lock(
    root: str | Path, command: str, wait: float = 0.0, create: bool = False, out=None
) -> Iterator[Path | None]:
    """Hold ``root``'s lock for the block (yields the lock path; None when an enclosing psp holds it already).

    WorkspaceError when another process holds it past ``wait`` seconds, or the folder cannot hold a lock file."""
    out = sys.stderr if out is None else out
    root = Path(root)
    lock = lock_path(root)
    if os.environ.get(ENV) == str(lock.resolve()):
        yield None
        return
    try:
        if create:
            root.mkdir(parents=True, exist_ok=True)
        fl = filelock.FileLock(lock, timeout=max(0.0, float(wait)))
        fl.acquire()
    except filelock.Timeout:
        raise _busy(lock, wait) from None
    except OSError as exc:
        raise WorkspaceError(
            f"cannot lock the workspace ({exc.strerror or exc})",
            file=lock,
            field="lock",
            hint="a writing command needs a writable workspace folder",
        ) from None
    try:
        _recover_stale(lock, out)
        started = _dt.datetime.now(_dt.UTC).isoformat(timespec="seconds")
        write_json_atomic(
            sidecar_path(lock),
            {"command": command, "pid": os.getpid(), "host": socket.gethostname(), "started": started},
        )
        previous = os.environ.get(ENV)
        os.environ[ENV] = str(lock.resolve())
        try:
            yield lock
        finally:
            if previous is None:
                os.environ.pop(ENV, None)
            else:
                os.environ[ENV] = previous
            with contextlib.suppress(OSError):
                sidecar_path(lock).unlink()
    finally:
        fl.release()


def command_line(argv: list[str] | None) -> str:
    """The command as the user typed it, for the sidecar."""
    args = sys.argv[1:] if argv is None else list(argv)
    return " ".join(["psp", *map(str, args)])
