"""Fault injection, issue 11 case 8: ``objm data fetch`` checksums and sizes are text/ints, validated first.

``sha256=000…0`` used to become the number 0 (and the check was skipped); an all-digit
sha256 crashed after the download and left ``.part``; ``expected_size=abc`` crashed.
Served from a 127.0.0.1 server made here, which counts the requests it gets.
"""

from __future__ import annotations

import hashlib
import json
import zipfile
from pathlib import Path

import pytest
from http_fixture import LocalServer
from apc_fixture import shelf_poses, write_cam_info

from objm.cli.data_cmd import parse_options
from objm.io.download import check_expectations, download_file, validate_fetch_options
from objm.errors import ConfigError, DataError

PAYLOAD = bytes(range(256)) * 400


@pytest.fixture
def served(tmp_path: Path):
    """benchmark.zip (one APC scene) and blob.bin, on 127.0.0.1."""
    www = tmp_path / "www"
    scene = tmp_path / "src" / "benchmark" / "office" / "test" / "shelf" / "scene-0001"
    scene.mkdir(parents=True)
    write_cam_info(scene, "shelf", "A", ["crayola_24_ct"], shelf_poses())
    www.mkdir()
    with zipfile.ZipFile(www / "benchmark.zip", "w") as zf:
        zf.write(scene / "cam.info.txt", "benchmark/office/test/shelf/scene-0001/cam.info.txt")
    (www / "blob.bin").write_bytes(PAYLOAD)
    with LocalServer(www) as server:
        yield server


def _sha(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def _fetch_apc(cli, server: LocalServer, root: Path, *options: str) -> tuple[int, str, str]:
    return cli("data", "fetch", "apc", "--root", str(root), f"url={server.url}/benchmark.zip", "progress=false",
               *options)


@pytest.mark.parametrize("digest", ["0" * 64, "1" * 64])
def test_all_digit_sha256_is_checked_not_skipped(cli, served: LocalServer, tmp_path: Path, digest: str) -> None:
    root = tmp_path / "data"
    code, out, err = _fetch_apc(cli, served, root, f"sha256={digest}")
    real = _sha(served.state.root / "benchmark.zip")
    assert code != 0 and err.count("\n") == 1, err
    assert "integrity check failed" in err and str(root / "benchmark.zip") in err
    assert f"sha256 {real}, expected {digest}" in err  # both digests, the expected one as typed
    assert "Traceback" not in err
    assert sorted(p.name for p in root.iterdir()) == []  # no .part, no .part.json, nothing extracted


def test_a_correct_sha256_and_md5_fetch_the_archive(cli, served: LocalServer, tmp_path: Path) -> None:
    zip_path = served.state.root / "benchmark.zip"
    md5 = hashlib.md5(zip_path.read_bytes()).hexdigest()
    code, out, err = _fetch_apc(cli, served, tmp_path / "data", f"sha256={_sha(zip_path).upper()}", f"md5={md5}",
                                f"expected_size={zip_path.stat().st_size}")
    assert code == 0, err
    assert "scenes: 1" in out


@pytest.mark.parametrize("option, named, form", [
    ("expected_size=abc", "expected_size='abc'", "non-negative integer"),
    ("expected_size=-5", "expected_size='-5'", "non-negative integer"),
    ("expected_size=1.5", "expected_size='1.5'", "non-negative integer"),
    ("sha256=0", "sha256='0'", "64 hexadecimal digits"),
    ("sha256=" + "0" * 65, "sha256='" + "0" * 65 + "'", "64 hexadecimal digits"),
    ("sha256=" + "g" * 64, "sha256='" + "g" * 64 + "'", "64 hexadecimal digits"),
    ("sha256=", "sha256=''", "64 hexadecimal digits"),
    ("md5=" + "a" * 64, "md5='" + "a" * 64 + "'", "32 hexadecimal digits"),
    ("max_extract_bytes=lots", "max_extract_bytes='lots'", "byte count"),
])
def test_malformed_checks_are_one_line_errors_before_any_request(cli, served: LocalServer, tmp_path: Path,
                                                                  option: str, named: str, form: str) -> None:
    root = tmp_path / "data"
    code, out, err = _fetch_apc(cli, served, root, option)
    assert code == 2 and err.count("\n") == 1 and named in err and form in err, err
    assert served.state.requests == []  # validated before anything was downloaded
    assert not root.exists()


def test_lvis_annotations_sha256_is_validated_before_any_request(cli, served: LocalServer, tmp_path: Path) -> None:
    code, out, err = cli("data", "fetch", "lvis", "--root", str(tmp_path / "lvis"), "annotations_sha256=1234",
                         f"annotations_url={served.url}/LVIS/lvis_v1_{{split}}.json.zip", f"images_url={served.url}")
    assert code == 2 and "annotations_sha256='1234'" in err and "64 hexadecimal digits" in err, err
    assert served.state.requests == [] and not (tmp_path / "lvis").exists()


def test_the_extraction_cap_is_an_option_of_the_fetch(cli, served: LocalServer, tmp_path: Path) -> None:
    root = tmp_path / "data"
    code, out, err = _fetch_apc(cli, served, root, "max_extract_bytes=16", "keep_archive=true")
    assert code != 0 and err.count("\n") == 1 and "possible zip bomb" in err and "benchmark.zip" in err, err
    assert sorted(p.name for p in root.iterdir()) == ["benchmark.zip"]  # nothing extracted
    code, out, err = _fetch_apc(cli, served, root, "max_extract_bytes=1MiB")
    assert code == 0 and "scenes: 1" in out, err


def test_option_parsing_keeps_checksums_as_text() -> None:
    got = parse_options(["sha256=" + "0" * 64, "annotations_sha256=" + "9" * 64, "md5=" + "1" * 32,
                         "expected_size=0123", "workers=4"])
    assert got == {"sha256": "0" * 64, "annotations_sha256": "9" * 64, "md5": "1" * 32,
                   "expected_size": "0123", "workers": 4}
    assert validate_fetch_options(got) == {**got, "expected_size": 123}
    assert check_expectations(" " + "AB" * 32 + " ", None, "7") == ("ab" * 32, None, 7)
    for bad in ({"sha256": 0}, {"expected_size": True}, {"md5": 12345678901234567890123456789012}):
        with pytest.raises(ConfigError):
            validate_fetch_options(bad)


def test_download_file_validates_before_any_request(served: LocalServer, tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match=r"sha256=0 is not a sha256 checksum"):
        download_file(f"{served.url}/blob.bin", tmp_path / "b", sha256=0, progress=False)  # type: ignore[arg-type]
    with pytest.raises(ConfigError, match=r"expected_size='abc'"):
        download_file(f"{served.url}/blob.bin", tmp_path / "b", expected_size="abc", progress=False)  # type: ignore
    assert served.state.requests == [] and not (tmp_path / "b.part").exists()


def test_a_part_file_from_another_url_or_unverifiable_is_not_resumed(served: LocalServer, tmp_path: Path) -> None:
    dest = tmp_path / "blob.bin"
    part = dest.with_name("blob.bin.part")
    url = f"{served.url}/blob.bin"
    for record in ({"url": f"{served.url}/other.bin"}, None):  # another URL's bytes; bytes of unknown origin
        part.write_bytes(b"junk" * 100)
        if record is not None:
            part.with_name("blob.bin.part.json").write_text(json.dumps(record))
        served.state.requests.clear()
        download_file(url, dest, expected_size=len(PAYLOAD), progress=False)  # a size alone cannot vouch for them
        assert dest.read_bytes() == PAYLOAD and served.state.requests == [("blob.bin", None)]
        assert not part.exists() and not part.with_name("blob.bin.part.json").exists()
        dest.unlink()


def test_an_interrupted_download_records_its_origin_and_resumes_only_that(served: LocalServer,
                                                                        tmp_path: Path) -> None:
    dest = tmp_path / "blob.bin"
    served.state.drop_after["blob.bin"] = 1000
    with pytest.raises(DataError, match="failed after 1 attempt"):
        download_file(f"{served.url}/blob.bin", dest, retries=0, progress=False)
    record = json.loads(dest.with_name("blob.bin.part.json").read_text())
    assert record["url"] == f"{served.url}/blob.bin" and dest.with_name("blob.bin.part").stat().st_size == 1000
    download_file(f"{served.url}/blob.bin", dest, progress=False)  # same URL: resumed, length verified
    assert dest.read_bytes() == PAYLOAD and served.state.requests[-1] == ("blob.bin", "bytes=1000-")
    assert not dest.with_name("blob.bin.part.json").exists()


def test_a_wrong_checksum_removes_the_part_so_it_is_never_trusted_later(served: LocalServer,
                                                                       tmp_path: Path) -> None:
    dest = tmp_path / "blob.bin"
    with pytest.raises(DataError, match=f"sha256 {hashlib.sha256(PAYLOAD).hexdigest()}, expected {'1' * 64}"):
        download_file(f"{served.url}/blob.bin", dest, sha256="1" * 64, progress=False)
    assert not any(p.name.startswith("blob.bin") for p in tmp_path.iterdir())  # no .part, no .part.json
    served.state.requests.clear()
    download_file(f"{served.url}/blob.bin", dest, sha256=hashlib.sha256(PAYLOAD).hexdigest(), progress=False)
    assert dest.read_bytes() == PAYLOAD and served.state.requests == [("blob.bin", None)]  # from byte 0
