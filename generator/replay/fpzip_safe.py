"""Decompress untrusted fpzip streams without letting them crash or exhaust the process.

The fpzip C library reads from a buffer with no length and trusts the header: in our fuzzing a
third of byte-mutated XROR streams segfaulted it, others asked for absurd shapes. So streams are
decoded in a forked child (POSIX; a ``python -c`` subprocess elsewhere) with an address-space
limit and a wall-clock timeout; a crash, limit or timeout in the child becomes a ReplayError.
The fork costs a few milliseconds; all streams of one file go through one child.
"""

from __future__ import annotations

import io
import os
import pickle
import select
import signal
import struct
import subprocess
import sys
import time

import numpy as np

from generator.errors import ReplayError

TIMEOUT_S = 30.0
MIN_BUDGET = 256 << 20  # bytes of extra address space the child may allocate
RATIO = 64  # ... or RATIO × compressed size, whichever is larger
MAX_BUDGET = 2 << 30  # ... but never more: a header claiming billions of floats fails in the child


def _decode_all(streams: list[bytes], out) -> None:
    import fpzip  # noqa: PLC0415  (imported in the child on the subprocess path)

    for s in streams:
        try:
            a = np.ascontiguousarray(fpzip.decompress(s))
            buf = io.BytesIO()
            np.save(buf, a, allow_pickle=False)
            payload, tag = buf.getvalue(), b"A"
        except BaseException as e:  # noqa: BLE001 - everything the library raises is "corrupted"
            payload, tag = f"{type(e).__name__}: {e}".encode()[:500], b"E"
        out.write(tag + struct.pack("<Q", len(payload)) + payload)
    out.flush()


def _limit_memory(budget: int) -> None:
    try:
        import resource  # noqa: PLC0415

        with open("/proc/self/statm") as f:
            vm = int(f.read().split()[0]) * os.sysconf("SC_PAGE_SIZE")
        resource.setrlimit(resource.RLIMIT_AS, (vm + budget, vm + budget))
    except Exception:  # noqa: BLE001 - no limit available on this platform: timeout still applies
        pass


def _read_all(fd: int, deadline: float) -> bytes:
    chunks = []
    while True:
        left = deadline - time.monotonic()
        if left <= 0:
            raise TimeoutError
        r, _, _ = select.select([fd], [], [], left)
        if not r:
            raise TimeoutError
        b = os.read(fd, 1 << 20)
        if not b:
            return b"".join(chunks)
        chunks.append(b)


def _run_fork(streams: list[bytes], budget: int) -> tuple[bytes, str | None]:
    r, w = os.pipe()
    pid = os.fork()
    if pid == 0:  # child
        try:
            import faulthandler  # noqa: PLC0415 - a crash here is expected and reported by the parent

            faulthandler.disable()
            os.close(r)
            _limit_memory(budget)
            with os.fdopen(w, "wb") as out:
                _decode_all(streams, out)
        finally:
            os._exit(0)
    os.close(w)
    try:
        data = _read_all(r, time.monotonic() + TIMEOUT_S)
    except TimeoutError:
        os.kill(pid, signal.SIGKILL)
        os.waitpid(pid, 0)
        return b"", "fpzip decoding timed out"
    finally:
        os.close(r)
    _, status = os.waitpid(pid, 0)
    if os.WIFSIGNALED(status):
        return data, f"fpzip crashed on the stream (signal {os.WTERMSIG(status)})"
    return data, None


def _run_subprocess(streams: list[bytes], budget: int) -> tuple[bytes, str | None]:
    code = (
        "import sys,pickle; from generator.replay.fpzip_safe import _decode_all, _limit_memory;"
        f"_limit_memory({budget}); _decode_all(pickle.load(sys.stdin.buffer), sys.stdout.buffer)"
    )
    try:
        p = subprocess.run(
            [sys.executable, "-c", code], input=pickle.dumps(streams), capture_output=True, timeout=TIMEOUT_S
        )
    except subprocess.TimeoutExpired:
        return b"", "fpzip decoding timed out"
    return p.stdout, (None if p.returncode == 0 else f"fpzip decoder exited with {p.returncode}")


def decompress_many(streams: list[bytes], file: str | None, fields: list[str]) -> list[np.ndarray]:
    """Decompress each stream to its float array; any failure → ReplayError naming its field."""
    if not streams:
        return []
    budget = min(MAX_BUDGET, max(MIN_BUDGET, RATIO * sum(len(s) for s in streams)))
    runner = _run_fork if hasattr(os, "fork") else _run_subprocess
    data, crash = runner(list(streams), budget)
    out, pos = [], 0
    for fld in fields:
        if pos + 9 > len(data):
            raise ReplayError(crash or "fpzip decoder produced no output", file=file, field=fld)
        tag = data[pos : pos + 1]
        (n,) = struct.unpack_from("<Q", data, pos + 1)
        payload = data[pos + 9 : pos + 9 + n]
        pos += 9 + n
        if tag != b"A" or len(payload) != n:
            msg = payload.decode(errors="replace") if tag == b"E" else "truncated decoder output"
            raise ReplayError(f"corrupted fpzip stream ({msg})", file=file, field=fld)
        out.append(np.load(io.BytesIO(payload), allow_pickle=False))
    return out
