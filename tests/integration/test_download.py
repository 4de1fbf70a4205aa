"""objm.io.download: resumable, verified downloads against a local HTTP server, and safe unzip."""

from __future__ import annotations

import hashlib
import os
import subprocess
import sys
import time
import zipfile
from pathlib import Path

import pytest
from http_fixture import LocalServer

from objm.io.download import download_file, extract_zip, file_digest, verify_file
from objm.errors import DataError

PAYLOAD = bytes(range(256)) * 12_000  # ~3 MB: several 1 MiB chunks


@pytest.fixture
def served(tmp_path: Path):
    root = tmp_path / "www"
    (root / "data").mkdir(parents=True)
    (root / "data" / "blob.bin").write_bytes(PAYLOAD)
    with LocalServer(root) as server:
        yield server


def _sha(data: bytes) -> str:
    return hashlib.sha256(data).hexdigest()


def test_download_verifies_and_renames_atomically(served: LocalServer, tmp_path: Path) -> None:
    dest = tmp_path / "out" / "blob.bin"
    got = download_file(f"{served.url}/data/blob.bin", dest, sha256=_sha(PAYLOAD), progress=False)
    assert got == dest and dest.read_bytes() == PAYLOAD
    assert not dest.with_name("blob.bin.part").exists()
    assert file_digest(dest, "md5") == hashlib.md5(PAYLOAD).hexdigest()
    assert verify_file(dest, expected_size=len(PAYLOAD)) and not verify_file(dest, expected_size=1)


def test_existing_verified_file_is_not_downloaded_again(served: LocalServer, tmp_path: Path) -> None:
    dest = tmp_path / "blob.bin"
    download_file(f"{served.url}/data/blob.bin", dest, md5=hashlib.md5(PAYLOAD).hexdigest(), progress=False)
    n = len(served.state.requests)
    download_file(f"{served.url}/data/blob.bin", dest, md5=hashlib.md5(PAYLOAD).hexdigest(), progress=False)
    assert len(served.state.requests) == n


def test_corrupt_existing_file_is_replaced(served: LocalServer, tmp_path: Path) -> None:
    dest = tmp_path / "blob.bin"
    dest.write_bytes(b"not it")
    download_file(f"{served.url}/data/blob.bin", dest, expected_size=len(PAYLOAD), progress=False)
    assert dest.read_bytes() == PAYLOAD


def test_dropped_connection_is_resumed_with_a_range_request(served: LocalServer, tmp_path: Path) -> None:
    served.state.drop_after["data/blob.bin"] = 1_500_000
    dest = tmp_path / "blob.bin"
    download_file(f"{served.url}/data/blob.bin", dest, sha256=_sha(PAYLOAD), progress=True, retries=2)
    assert dest.read_bytes() == PAYLOAD
    assert served.state.requests[-1] == ("data/blob.bin", "bytes=1500000-")


def test_leftover_part_file_is_continued(served: LocalServer, tmp_path: Path) -> None:
    dest = tmp_path / "blob.bin"
    dest.with_name("blob.bin.part").write_bytes(PAYLOAD[:1000])
    download_file(f"{served.url}/data/blob.bin", dest, sha256=_sha(PAYLOAD), progress=False)
    assert dest.read_bytes() == PAYLOAD
    assert served.state.requests == [("data/blob.bin", "bytes=1000-")]


def test_complete_part_file_is_just_verified_and_renamed(served: LocalServer, tmp_path: Path) -> None:
    dest = tmp_path / "blob.bin"
    dest.with_name("blob.bin.part").write_bytes(PAYLOAD)
    download_file(f"{served.url}/data/blob.bin", dest, sha256=_sha(PAYLOAD), progress=False)  # server says 416
    assert dest.read_bytes() == PAYLOAD


def test_server_without_ranges_restarts_from_zero(served: LocalServer, tmp_path: Path) -> None:
    served.state.ranges = False
    dest = tmp_path / "blob.bin"
    dest.with_name("blob.bin.part").write_bytes(PAYLOAD[:1000])
    download_file(f"{served.url}/data/blob.bin", dest, expected_size=len(PAYLOAD), progress=False)
    assert dest.read_bytes() == PAYLOAD


def test_resume_false_discards_the_part_file(served: LocalServer, tmp_path: Path) -> None:
    dest = tmp_path / "blob.bin"
    dest.with_name("blob.bin.part").write_bytes(b"x" * 1000)
    download_file(f"{served.url}/data/blob.bin", dest, resume=False, progress=False)
    assert dest.read_bytes() == PAYLOAD and served.state.requests == [("data/blob.bin", None)]


def test_server_error_is_retried(served: LocalServer, tmp_path: Path) -> None:
    served.state.fail_status["data/blob.bin"] = 503
    dest = download_file(f"{served.url}/data/blob.bin", tmp_path / "b", progress=False, retries=1)
    assert dest.read_bytes() == PAYLOAD


def test_http_404_is_one_line_naming_url_and_file(served: LocalServer, tmp_path: Path) -> None:
    dest = tmp_path / "missing.bin"
    with pytest.raises(DataError) as err:
        download_file(f"{served.url}/data/missing.bin", dest, progress=False)
    msg = str(err.value)
    assert "HTTP 404" in msg and "/data/missing.bin" in msg and str(dest) in msg and "\n" not in msg
    assert not dest.exists()


def test_checksum_mismatch_removes_part_and_names_file(served: LocalServer, tmp_path: Path) -> None:
    dest = tmp_path / "blob.bin"
    with pytest.raises(DataError, match="integrity check failed") as err:
        download_file(f"{served.url}/data/blob.bin", dest, sha256="0" * 64, progress=False)
    assert str(dest) in str(err.value) and "sha256" in str(err.value)
    assert not dest.exists() and not dest.with_name("blob.bin.part").exists()


def test_unreachable_server_fails_at_once(tmp_path: Path) -> None:
    # The connect probe answers before any attempt (and retry) is made.
    with pytest.raises(DataError, match=r"127\.0\.0\.1 is unreachable \(connection refused\)"):
        download_file("http://127.0.0.1:9/x.bin", tmp_path / "x.bin", progress=False, retries=1, timeout=2)


def test_unresolvable_host_fails_at_once_without_retrying(tmp_path: Path) -> None:
    with pytest.raises(DataError, match="cannot resolve the host") as err:
        download_file("http://objm-no-such-host.invalid/x.bin", tmp_path / "x.bin", progress=False, retries=5)
    assert "objm-no-such-host.invalid" in str(err.value) and "\n" not in str(err.value)


@pytest.mark.slow
def test_killed_process_download_resumes(served: LocalServer, tmp_path: Path) -> None:
    """A download process killed mid-file leaves a .part that the next call completes."""
    big = os.urandom(6 << 20)
    (served.state.root / "data" / "big.bin").write_bytes(big)
    dest = tmp_path / "big.bin"
    part = dest.with_name("big.bin.part")
    script = (
        "import sys, objm.io.download as d\n"
        "d._CHUNK = 4096\n"  # small reads, so the kill lands mid-file
        "d.download_file(sys.argv[1], sys.argv[2], progress=False)\n"
    )
    proc = subprocess.Popen([sys.executable, "-c", script, f"{served.url}/data/big.bin", str(dest)])
    deadline = time.monotonic() + 30
    while time.monotonic() < deadline and not (part.exists() and part.stat().st_size > 0) and proc.poll() is None:
        time.sleep(0.002)
    proc.kill()
    proc.wait()
    if dest.exists():  # pragma: no cover - the machine was fast enough to finish first
        pytest.skip("the download finished before it could be interrupted")
    assert part.exists() and 0 < part.stat().st_size < len(big)
    download_file(f"{served.url}/data/big.bin", dest, sha256=_sha(big), progress=False)
    assert dest.read_bytes() == big
    assert served.state.requests[-1][1] is not None  # the second call asked for a range


def _zip(path: Path, members: dict[str, bytes]) -> Path:
    with zipfile.ZipFile(path, "w") as zf:
        for name, data in members.items():
            zf.writestr(name, data)
    return path


def test_extract_zip_writes_members(tmp_path: Path) -> None:
    archive = _zip(tmp_path / "a.zip", {"lvis_v1_val.json": b"{}", "sub/x.txt": b"x"})
    files = extract_zip(archive, tmp_path / "out")
    assert [f.relative_to(tmp_path / "out").as_posix() for f in files] == ["lvis_v1_val.json", "sub/x.txt"]
    assert (tmp_path / "out" / "sub" / "x.txt").read_bytes() == b"x"


@pytest.mark.parametrize("name", ["../evil.txt", "/abs/evil.txt", "sub/../../evil.txt"])
def test_extract_zip_refuses_path_traversal(tmp_path: Path, name: str) -> None:
    archive = _zip(tmp_path / "a.zip", {name: b"evil"})
    with pytest.raises(DataError, match="unsafe member"):
        extract_zip(archive, tmp_path / "out" / "inner")
    assert not (tmp_path / "evil.txt").exists() and not (tmp_path / "out" / "evil.txt").exists()


def test_extract_zip_refuses_symlinks(tmp_path: Path) -> None:
    path = tmp_path / "a.zip"
    with zipfile.ZipFile(path, "w") as zf:
        info = zipfile.ZipInfo("link")
        info.external_attr = (0o120777 << 16)
        zf.writestr(info, "/etc/passwd")
    with pytest.raises(DataError, match="symbolic link"):
        extract_zip(path, tmp_path / "out")


def test_extract_zip_corrupt_archive_is_one_line(tmp_path: Path) -> None:
    bad = tmp_path / "bad.zip"
    bad.write_bytes(b"PK\x03\x04 garbage")
    with pytest.raises(DataError, match="bad.zip"):
        extract_zip(bad, tmp_path / "out")
