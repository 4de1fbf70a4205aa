"""Fault injection, issue 11 case 4: hostile zip archives never write outside their destination.

Each archive is built here with :mod:`zipfile`; every refusal must be one line naming the
archive and the member, leave the destination as it was, and leave a victim file planted
outside it byte-for-byte unchanged.
"""

from __future__ import annotations

import os
import struct
import warnings
import zipfile
from pathlib import Path

import pytest

from objm.io.archive import DEFAULT_MAX_EXTRACT_BYTES, MAX_EXTRACT_ENV, max_extract_bytes, parse_byte_size
from objm.io.download import extract_zip
from objm.errors import ConfigError, DataError

VICTIM_BYTES = b"precious user data\n"


def _zip(path: Path, members: list[tuple[str | zipfile.ZipInfo, bytes]],
         compression: int = zipfile.ZIP_DEFLATED) -> Path:
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # zipfile warns on duplicate names, which one test wants
        with zipfile.ZipFile(path, "w", compression) as zf:
            for name, data in members:
                zf.writestr(name, data)
    return path


@pytest.fixture
def victim(tmp_path: Path) -> Path:
    path = tmp_path / "outside" / "victim.txt"
    path.parent.mkdir()
    path.write_bytes(VICTIM_BYTES)
    return path


def _listing(root: Path) -> list[str]:
    return sorted(p.relative_to(root).as_posix() for p in root.rglob("*")) if root.exists() else []


def _refused(archive: Path, dest: Path, member: str, match: str, **kwargs) -> str:
    with pytest.raises(DataError, match=match) as err:
        extract_zip(archive, dest, **kwargs)
    msg = str(err.value)
    assert "\n" not in msg and str(archive) in msg and repr(member) in msg, msg
    return msg


def test_member_dot_cannot_write_through_a_symlink_at_the_old_temp_path(tmp_path: Path, victim: Path) -> None:
    dest = tmp_path / "out"
    # The old code wrote member '.' to <parent>/.<dest>.extract and renamed it onto dest.
    (tmp_path / ".out.extract").symlink_to(victim)
    archive = _zip(tmp_path / "dot.zip", [(".", b"overwritten!")])
    _refused(archive, dest, ".", "resolves to the destination folder itself")
    assert victim.read_bytes() == VICTIM_BYTES
    assert dest.is_dir() and _listing(dest) == []


@pytest.mark.parametrize("name, why", [
    ("./", "destination folder itself"),
    ("../x", r"'\.\.'"),
    ("sub/../../x", r"'\.\.'"),
    ("/abs/x", "absolute"),
    ("C:/x", "absolute"),
    ("..\\x", "backslash"),
])
def test_unsafe_names_are_refused_and_nothing_is_written(tmp_path: Path, victim: Path, name: str, why: str) -> None:
    dest = tmp_path / "out" / "inner"
    archive = _zip(tmp_path / "a.zip", [("good.txt", b"fine"), (name, b"evil")])
    msg = _refused(archive, dest, name, why)
    assert "unsafe member" in msg
    assert _listing(dest) == []  # checked before anything was written: not even good.txt
    assert not (tmp_path / "out" / "x").exists() and not (tmp_path / "x").exists()
    assert victim.read_bytes() == VICTIM_BYTES


def test_symlink_member_is_refused(tmp_path: Path, victim: Path) -> None:
    info = zipfile.ZipInfo("link")
    info.external_attr = 0o120777 << 16
    archive = _zip(tmp_path / "a.zip", [(info, str(victim).encode()), ("link/../x", b"")])
    _refused(archive, tmp_path / "out", "link", "symbolic link")
    assert not (tmp_path / "out" / "link").exists() and not os.path.islink(tmp_path / "out" / "link")
    assert victim.read_bytes() == VICTIM_BYTES


def test_planted_symlinks_in_the_destination_are_never_followed(tmp_path: Path, victim: Path) -> None:
    dest = tmp_path / "out"
    dest.mkdir()
    # The old per-file temp name, a file target and a folder target, all pointing outside.
    (dest / ".a.txt.extract").symlink_to(victim)
    (dest / "b.txt").symlink_to(victim)
    archive = _zip(tmp_path / "a.zip", [("a.txt", b"A"), ("b.txt", b"B")])
    files = extract_zip(archive, dest)
    assert [f.name for f in files] == ["a.txt", "b.txt"]
    assert (dest / "a.txt").read_bytes() == b"A"
    assert not (dest / "b.txt").is_symlink() and (dest / "b.txt").read_bytes() == b"B"  # the link was replaced
    assert victim.read_bytes() == VICTIM_BYTES

    (dest / "sub").symlink_to(victim.parent, target_is_directory=True)
    archive = _zip(tmp_path / "b.zip", [("sub/victim.txt", b"overwritten!"), ("sub/new.txt", b"x")])
    msg = _refused(archive, dest, "sub/victim.txt", "is a symbolic link")
    assert str(dest / "sub") in msg
    assert victim.read_bytes() == VICTIM_BYTES and sorted(os.listdir(victim.parent)) == ["victim.txt"]


def test_zip_bomb_is_refused_against_the_cap_before_writing(tmp_path: Path) -> None:
    archive = _zip(tmp_path / "bomb.zip", [("zeros.bin", bytes(50_000_000))])
    assert archive.stat().st_size < 200_000  # ~50 KB holding 50 MB
    msg = _refused(archive, tmp_path / "out", "zeros.bin", "possible zip bomb", max_bytes="1MiB")
    assert "max_extract_bytes" in msg and MAX_EXTRACT_ENV in msg
    assert _listing(tmp_path / "out") == []
    # Raising the cap lets a genuine big archive through, exactly.
    files = extract_zip(archive, tmp_path / "out", max_bytes=50_000_000)
    assert files == [(tmp_path / "out" / "zeros.bin").resolve()] and files[0].stat().st_size == 50_000_000


def test_by_default_a_high_ratio_bomb_is_refused(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """The issue's case: ~120 MB of zeros from ~120 KB extracted with no cap given."""
    monkeypatch.delenv(MAX_EXTRACT_ENV, raising=False)
    archive = tmp_path / "bomb.zip"
    with zipfile.ZipFile(archive, "w", zipfile.ZIP_DEFLATED) as zf, zf.open("zeros.bin", "w") as out:
        for _ in range(120):
            out.write(bytes(1_000_000))
    size = archive.stat().st_size
    assert size < 300_000
    assert max_extract_bytes(None, size) == 100 << 20  # the 100 MiB floor (100 × size is less)
    msg = _refused(archive, tmp_path / "out", "zeros.bin", r"more than 100\.0 MiB")
    assert "possible zip bomb" in msg
    assert _listing(tmp_path / "out") == []
    # The default, by hand: 64 GiB, lowered to max(100 MiB, 100 × the archive's size).
    assert max_extract_bytes(None, 400 << 20) == 40_000 << 20  # LVIS-train-sized zip: 40000 MiB
    assert max_extract_bytes(None, 1 << 30) == 64 << 30 and max_extract_bytes() == 64 << 30
    assert max_extract_bytes("1G", 10) == 1 << 30  # an explicit cap replaces the default rule


def test_the_cap_counts_the_whole_archive_and_reads_the_environment(tmp_path: Path,
                                                                   monkeypatch: pytest.MonkeyPatch) -> None:
    archive = _zip(tmp_path / "a.zip", [("a", bytes(600)), ("b", bytes(600))])  # 1200 bytes in all
    _refused(archive, tmp_path / "out", "b", "more than 1.0 KiB", max_bytes=1024)
    monkeypatch.setenv(MAX_EXTRACT_ENV, "1K")
    _refused(archive, tmp_path / "out", "b", "zip bomb")
    monkeypatch.setenv(MAX_EXTRACT_ENV, "2K")
    assert [f.name for f in extract_zip(archive, tmp_path / "out")] == ["a", "b"]
    monkeypatch.setenv(MAX_EXTRACT_ENV, "lots")
    with pytest.raises(ConfigError, match=f"{MAX_EXTRACT_ENV}='lots' must be a byte count"):
        extract_zip(archive, tmp_path / "out")
    assert DEFAULT_MAX_EXTRACT_BYTES == 64 * 1024 ** 3
    assert parse_byte_size("64GiB") == parse_byte_size("64g") == DEFAULT_MAX_EXTRACT_BYTES
    with pytest.raises(ConfigError, match="max_extract_bytes=-1"):
        extract_zip(archive, tmp_path / "out", max_bytes=-1)


def _lie_about_size(archive: Path, member_index: int, size: int) -> None:
    """Rewrite a member's uncompressed size in its local and central headers."""
    data = bytearray(archive.read_bytes())
    for signature, offset in ((b"PK\x03\x04", 22), (b"PK\x01\x02", 24)):
        pos = -1
        for _ in range(member_index + 1):
            pos = data.index(signature, pos + 1)
        data[pos + offset:pos + offset + 4] = struct.pack("<I", size)
    archive.write_bytes(bytes(data))


def test_a_header_that_lies_about_the_size_is_caught_and_nothing_is_left(tmp_path: Path) -> None:
    archive = _zip(tmp_path / "liar.zip", [("good.txt", b"fine"), ("zeros.bin", bytes(5_000_000))])
    _lie_about_size(archive, 1, 100)  # says 100 bytes, holds 5 MB
    with zipfile.ZipFile(archive) as zf:
        assert zf.getinfo("zeros.bin").file_size == 100
    dest = tmp_path / "out"
    _refused(archive, dest, "zeros.bin", "cannot extract|more than", max_bytes=1000)
    assert _listing(dest) == []  # all or nothing: good.txt was not moved in, no temp folder left


@pytest.mark.parametrize("members, member", [
    ([("f", b"1"), ("f/g.txt", b"2")], "f/g.txt"),
    ([("f/g.txt", b"2"), ("f", b"1")], "f"),
    ([("f/", b""), ("f", b"1")], "f"),
    ([("f", b"1"), ("f/", b"")], "f/"),
    ([("f", b"1"), ("f", b"2")], "f"),
])
def test_file_folder_collisions_and_duplicates_are_one_line_errors(tmp_path: Path, members: list, member: str) -> None:
    archive = _zip(tmp_path / "c.zip", members)
    _refused(archive, tmp_path / "out", member, "is a file|is a folder|needs a folder|appears twice")
    assert _listing(tmp_path / "out") == []


def test_a_member_that_would_replace_an_existing_folder_is_refused(tmp_path: Path) -> None:
    dest = tmp_path / "out"
    (dest / "f").mkdir(parents=True)
    (dest / "f" / "keep.txt").write_bytes(b"k")
    (dest / "g").write_bytes(b"file")
    for name in ("f", "g/h.txt"):
        archive = _zip(tmp_path / "c.zip", [("ok.txt", b"ok"), (name, b"x")])
        _refused(archive, dest, name, "is a folder|is not a folder")
        assert _listing(dest) == ["f", "f/keep.txt", "g"]


def test_legitimate_archive_extracts_exactly_and_reruns(tmp_path: Path) -> None:
    members = [("benchmark/", b""), ("benchmark/scene-1/cam.info.txt", b"camera\n"),
               ("benchmark/scene-1/frame-000000.color.png", os.urandom(70_000)),
               ("benchmark/empty/", b""), ("top.json", b"{}"), ("benchmark/.hidden", b"h")]
    archive = _zip(tmp_path / "ok.zip", members)
    dest = tmp_path / "data"
    # A folder left by an extraction killed earlier (its process is gone) is cleaned up.
    stale = dest / ".objm-extract-99999999-abc" / "benchmark" / "scene-9"
    stale.mkdir(parents=True)
    (stale / "cam.info.txt").write_bytes(b"stale")
    for _ in range(2):  # a rerun rewrites the same files
        files = extract_zip(archive, dest)
        want = {name: data for name, data in members if not name.endswith("/")}
        assert [f.relative_to(dest.resolve()).as_posix() for f in files] == list(want)
        assert {p: (dest / p).read_bytes() for p in want} == want
        assert _listing(dest) == sorted({*want, "benchmark", "benchmark/scene-1", "benchmark/empty"})
    (dest / "top.json").write_bytes(b"edited")
    extract_zip(archive, dest)
    assert (dest / "top.json").read_bytes() == b"{}"


def test_bytes_written_are_counted_even_if_the_reader_returns_more_than_the_header(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    import io

    archive = _zip(tmp_path / "a.zip", [("small.bin", bytes(10))])
    real_open = zipfile.ZipFile.open

    def generous_open(self, name, *args, **kwargs):  # a reader that trusts a lying stream
        if getattr(name, "filename", name) == "small.bin":
            return io.BytesIO(bytes(5_000_000))
        return real_open(self, name, *args, **kwargs)

    monkeypatch.setattr(zipfile.ZipFile, "open", generous_open)
    _refused(archive, tmp_path / "out", "small.bin", "more than the 10 bytes its header says")
    assert _listing(tmp_path / "out") == []
