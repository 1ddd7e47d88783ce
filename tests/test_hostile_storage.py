"""Read-only workspace and full disk (issue 28): a clear one-line error naming the path, a non-zero exit, no
traceback, and never a half-written final file; plus a grep of the source tree for writes to final paths that
bypass the atomic helpers (generator/io.py: temp file + rename)."""

from __future__ import annotations

import contextlib
import ctypes
import errno
import os
import re
import resource
import shutil
import signal
import subprocess
import sys
from pathlib import Path

import pytest

import generator.io as gio
from generator.errors import OutputError
from psp.cli import main
from tests.conftest import copy_world

REPO = Path(__file__).resolve().parents[1]
ENV = {**{k: v for k, v in os.environ.items() if k != "PSP_WORKSPACE_LOCK"}, "PYTHONPATH": str(REPO)}
PR_CAPBSET_DROP, CAP_DAC_OVERRIDE, CAP_DAC_READ_SEARCH = 24, 1, 2


def tree(root: Path) -> dict[str, bytes]:
    return {str(p.relative_to(root)): p.read_bytes() for p in sorted(root.rglob("*")) if p.is_file()}


def temporaries(root: Path) -> list[str]:
    return [str(p) for p in root.rglob(".*") if p.name != ".psp.lock"]


def one_line_error(err: str, path: Path) -> str:
    """The ``error: ...`` line of a CLI's stderr; it must name a path under ``path``, and no traceback."""
    assert "Traceback" not in err and "internal error" not in err, err[-3000:]
    lines = [ln for ln in err.splitlines() if ln.startswith("error: ")]
    assert len(lines) == 1, err[-3000:]
    assert f"error: {path}" in lines[0], lines[0]
    return lines[0]


@pytest.fixture(scope="module")
def fitted(mini_world, tmp_path_factory) -> Path:
    """The mini world with a finished ``psp fit`` (what ``psp report`` reads). Read-only: tests copy it."""
    ws = copy_world(mini_world, tmp_path_factory.mktemp("storage") / "ws")
    assert main(["fit", "--workspace", str(ws), "--seeds", "1"]) == 0
    return ws


# --- read-only ------------------------------------------------------------------------------------------
def _drop_dac_override() -> None:
    """preexec_fn for root: drop the capabilities that let root write through a folder's mode bits, so chmod
    has its effect on the child (uid 0 keeps reading the venv under /root)."""
    libc = ctypes.CDLL(None, use_errno=True)
    for cap in (CAP_DAC_OVERRIDE, CAP_DAC_READ_SEARCH):
        if libc.prctl(PR_CAPBSET_DROP, cap, 0, 0, 0) != 0:
            raise OSError(ctypes.get_errno(), "prctl(PR_CAPBSET_DROP)")


def _as_unprivileged() -> dict:
    return {"preexec_fn": _drop_dac_override} if os.geteuid() == 0 else {}


def psp(*argv: str, **kw) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "psp", *argv], capture_output=True, text=True, env=ENV, cwd=REPO, timeout=600, **kw
    )


@pytest.fixture
def readonly(tmp_path):
    """``make(folder)`` makes ``folder`` (and every folder under it) read-only; skips where chmod has no effect
    on the commands this test starts (root that cannot drop CAP_DAC_OVERRIDE). Restores the modes after."""
    made = []

    def make(folder: Path) -> Path:
        folder.mkdir(parents=True, exist_ok=True)
        dirs = [folder, *(p for p in folder.rglob("*") if p.is_dir())]
        for d in dirs:
            d.chmod(0o555)
            made.append(d)
        probe = subprocess.run(
            [sys.executable, "-c", "import sys, tempfile; tempfile.mkstemp(dir=sys.argv[1])", str(folder)],
            capture_output=True,
            **_as_unprivileged(),
        )
        if probe.returncode == 0:
            pytest.skip("chmod has no effect here: the test's processes can write into a 0555 folder")
        return folder

    yield make
    for d in made:
        with contextlib.suppress(OSError):
            d.chmod(0o755)


@pytest.mark.parametrize(
    ("argv", "folder"),
    [
        (["fit", "--seeds", "1"], "fit"),
        (["generate", "--synthetic", "P", "--from", "human", "--quiet"], "synthetic"),
        (["report", "--format", "html", "--bootstrap", "20"], "report"),
    ],
    ids=["fit", "generate-P", "report"],
)
def test_a_read_only_output_folder_is_a_clear_error(fitted, tmp_path, readonly, argv, folder):
    ws = shutil.copytree(fitted, tmp_path / "ws")
    ro = readonly(ws / folder)
    before = tree(ro)
    r = psp(argv[0], "--workspace", str(ws), *argv[1:], **_as_unprivileged())
    assert r.returncode == 1, r.stderr[-3000:]
    line = one_line_error(r.stderr, ro)
    assert "Permission denied" in line or "Read-only" in line, line
    assert tree(ro) == before  # nothing replaced, nothing half-written
    assert temporaries(ro) == []
    assert not (ws / ".psp.lock.json").exists()  # the lock was released


def test_a_read_only_workspace_root_refuses_before_writing(fitted, tmp_path, readonly):
    ws = shutil.copytree(fitted, tmp_path / "ws")
    (ws / ".psp.lock").unlink(missing_ok=True)  # a workspace never written by a locking command
    before = tree(ws)
    readonly(ws)
    r = psp("fit", "--workspace", str(ws), "--seeds", "1", **_as_unprivileged())
    assert r.returncode == 1, r.stderr[-3000:]
    one_line_error(r.stderr, ws)
    assert tree(ws) == before


# --- disk full ------------------------------------------------------------------------------------------
def _fill_disk_on(monkeypatch, victim: str) -> list[Path]:
    """From now on, the atomic write of any final path whose name is ``victim`` fails as a full disk does:
    half the bytes reach the temporary file, then ENOSPC. Patches every module's reference to atomic_path."""
    real = gio.atomic_path
    hits: list[Path] = []

    @contextlib.contextmanager
    def full(path):
        with real(path) as tmp:
            yield tmp
            if Path(path).name == victim:
                hits.append(Path(path))
                if tmp.exists():
                    os.truncate(tmp, tmp.stat().st_size // 2)
                raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))

    for mod in list(sys.modules.values()):
        if getattr(mod, "atomic_path", None) is real:
            monkeypatch.setattr(mod, "atomic_path", full)
    return hits


def test_write_helpers_turn_a_full_disk_into_an_output_error(tmp_path, monkeypatch):
    target = tmp_path / "out" / "table.csv"
    gio.write_text_atomic(target, "old,whole\n")
    hits = _fill_disk_on(monkeypatch, "table.csv")
    with pytest.raises(OutputError) as info:
        gio.write_text_atomic(target, "new,rows\n" * 1000)
    assert hits == [target]
    assert info.value.file == str(target) and "No space left" in info.value.problem
    assert target.read_text() == "old,whole\n"
    assert temporaries(tmp_path) == []


def test_write_helpers_leave_other_os_errors_alone(tmp_path):
    with pytest.raises(FileNotFoundError), gio.atomic_path(tmp_path / "x.txt"):
        (tmp_path / "absent.txt").read_text()  # a read inside the block is no storage failure of the output
    assert temporaries(tmp_path) == [] and not (tmp_path / "x.txt").exists()


@pytest.mark.parametrize("victim", ["predictions.csv", "metrics.json"])
def test_fit_on_a_full_disk_says_so_and_keeps_the_old_results(fitted, tmp_path, monkeypatch, capsys, victim):
    ws = shutil.copytree(fitted, tmp_path / "ws")
    before = tree(ws / "fit")
    hits = _fill_disk_on(monkeypatch, victim)
    assert main(["fit", "--workspace", str(ws), "--seeds", "1"]) == 1
    assert hits, f"psp fit never wrote {victim}"
    line = one_line_error(capsys.readouterr().err, ws / "fit" / victim)
    assert "No space left on device" in line
    assert (ws / "fit" / victim).read_bytes() == before[victim]  # the previous whole file, not half a new one
    assert temporaries(ws) == []


def _file_size_limit(limit: int):
    def preexec():
        signal.signal(signal.SIGXFSZ, signal.SIG_IGN)  # a write past the limit fails with EFBIG instead
        resource.setrlimit(resource.RLIMIT_FSIZE, (limit, limit))

    return preexec


def test_report_past_a_file_size_limit_is_a_clear_error(fitted, tmp_path):
    """A real kernel-refused write (RLIMIT_FSIZE: EFBIG, as a disk filling up refuses with ENOSPC) in the middle
    of writing report.html: one line naming report.html, exit 1, no report.html and no temporary file."""
    ws = shutil.copytree(fitted, tmp_path / "ws")
    r = psp(
        "report", "--workspace", str(ws), "--format", "html", "--bootstrap", "20", preexec_fn=_file_size_limit(16 << 10)
    )
    assert r.returncode == 1, r.stderr[-3000:]
    line = one_line_error(r.stderr, ws / "report")
    assert "File too large" in line, line
    assert not (ws / "report" / "report.html").exists()
    assert temporaries(ws) == []


# --- no direct writes to final paths ----------------------------------------------------------------------
WRITE = re.compile(
    r"""\bopen\([^)]*["'][wax]b?\+?["']"""  # open(..., "w"/"wb"/"a"/"x"...)
    r"""|\.write_(text|bytes)\(|\.to_(csv|parquet|json|pickle|feather)\(|\.savefig\(|\bPdfPages\("""
    r"""|\bnp\.save(z|z_compressed|txt)?\(|\btorch\.save\(|\b(json|pickle|joblib)\.dump\("""
    r"""|\bshutil\.(copy|copyfile|copy2|copytree|move)\(|\bos\.rename\(|\.rename\(|\.tofile\("""
    r"""|\bZipFile\([^)]*["'][wax]["']"""
)
# a write is fine when its target is a temporary: atomic_path's temp file (tmp), a staged folder that one rename
# puts in place (tmp / stage: tempfile.mkdtemp beside the final path), an in-memory buffer, or stdout
TEMP_TARGET = re.compile(r"\b(tmp|tmp_path|stage|buf|sys\.stdout)\b")
ALLOW = {  # (file, text on the line): why this write to a non-temporary name is legitimate
    ("generator/world/mapfiles.py", "os.rename(tmp, folder)"): "the staged map folder renamed into place",
    ("generator/ingest/maps.py", 'open(out, "xb")'): "extract_zip writes into a scratch folder (tempfile)",
    ("psp/ingest.py", "tmp.rename(dest)"): "the staged replay folder renamed into place",
    ("psp/leaderboard/ingest.py", "shutil.copyfile(src, dest / name)"): "dest is under the staged workspace",
    ("reports/render/pdf.py", "self.pdf.savefig"): "pages into PdfPages(path), which write_tree opens on a temp",
    ("reports/render/pdf.py", "with PdfPages("): "render_pdf's path is atomic_path's temp (reports/build.py)",
}
# pandas renames of columns or a Series, tables serialised to an in-memory string, JSON to stdout
NOT_A_WRITE = re.compile(
    r"""\.rename\(columns=|\.rename\(f?["']|\.to_csv\(index=False\)|\.to_json\(\)|json\.dump\(.*stdout"""
)


def direct_write(rel: str, code: str, used: set) -> bool:
    """Whether source line ``code`` of file ``rel`` writes to a final path, bypassing the atomic helpers."""
    code = code.split("#", 1)[0]
    if not WRITE.search(code) or NOT_A_WRITE.search(code) or rel == "generator/io.py":
        return False  # generator/io.py is the atomic helper itself
    allowed = [k for k in ALLOW if k[0] == rel and k[1] in code]
    used.update(allowed)
    return not allowed and not TEMP_TARGET.search(code)


def test_the_grep_flags_direct_writes():
    bad = [
        'path.write_text(text, encoding="utf-8")',
        'frame.to_csv(out / "predictions.csv", index=False)',
        "torch.save(state, ws.root / 'model.pt')",
        'with open(final, "w") as f:',
        "np.save(path, arr)",
        "np.savez_compressed(final, **arrays)",
        "json.dump(obj, f)",
        'zipfile.ZipFile(out, "w")',
    ]
    good = ["tmp.write_text(html)", "torch.save(state, buf)", "df.rename(columns={'a': 'b'})", 'open(p, "rb")']
    assert [c for c in bad if not direct_write("psp/x.py", c, set())] == []
    assert [c for c in good if direct_write("psp/x.py", c, set())] == []


def test_no_direct_writes_to_final_paths():
    offenders, used = [], set()
    for top in ("generator", "psp", "reports"):
        for f in sorted((REPO / top).rglob("*.py")):
            rel = str(f.relative_to(REPO))
            for n, line in enumerate(f.read_text(encoding="utf-8").splitlines(), 1):
                if direct_write(rel, line, used):
                    offenders.append(f"{rel}:{n}: {line.strip()}")
    assert offenders == [], "write through generator.io's atomic helpers:\n" + "\n".join(offenders)
    assert used == set(ALLOW), f"stale allowlist entries: {set(ALLOW) - used}"
