"""``objm models``: pull reports every name and never advises itself; list imports no model library."""

from __future__ import annotations

import hashlib
import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from http_fixture import LocalServer
from objm.errors import ConfigError
from objm.io import reachability
from objm.weights.resolve import WeightsFile, WeightsSpec, weights_dir

ALEXNET = "torchvision:alexnet/IMAGENET1K_V1"


@pytest.fixture(autouse=True)
def isolated(isolated_caches, monkeypatch):
    for var in ("HF_HUB_OFFLINE", "OBJM_WEIGHTS_MIRROR", "HF_ENDPOINT", "HF_HOME", "OBJM_CONNECT_TIMEOUT"):
        monkeypatch.delenv(var, raising=False)
    reachability.forget()
    yield isolated_caches
    reachability.forget()


@pytest.fixture
def wide_console():
    """Tables wide enough that cells are not wrapped (the in-process console is 80 columns)."""
    from objm.console import out

    saved = out._width
    out.width = 400
    yield
    out._width = saved


@pytest.fixture
def served_alexnet(tmp_path, monkeypatch):
    """A small file served on 127.0.0.1 as alexnet's weights (its name carries its sha256 prefix)."""
    import objm.weights.sources as sources

    served = tmp_path / "served"
    served.mkdir()
    data = b"not really alexnet" * 100
    digest = hashlib.sha256(data).hexdigest()
    name = f"alexnet-tiny-{digest[:8]}.pth"
    (served / name).write_bytes(data)
    real = sources.torchvision_spec
    monkeypatch.setattr(sources, "torchvision_spec", lambda arch, tag: WeightsSpec(
        f"torchvision:{arch}/{tag}", "torchvision", arch, (WeightsFile(
            "checkpoint", name, url=f"https://example.invalid/{name}", sha256_prefix=digest[:8]),))
        if arch == "alexnet" else real(arch, tag))
    with LocalServer(served) as server:
        yield server, name


def _closed_port() -> int:
    import socket

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _rows(out: str) -> dict[str, str]:
    """Table rows by their first cell."""
    rows = {}
    for line in out.splitlines():
        if line.startswith("│"):
            cells = [c.strip() for c in line.strip("│").split("│")]
            rows[cells[0]] = line
    return rows


# --- pull ------------------------------------------------------------------------------------------


def test_pull_tries_every_name_and_reports_each(cli, served_alexnet, monkeypatch, wide_console):
    server, name = served_alexnet
    monkeypatch.delenv("OBJM_OFFLINE")
    monkeypatch.setenv("OBJM_WEIGHTS_MIRROR", server.url)
    monkeypatch.setenv("HF_ENDPOINT", f"http://127.0.0.1:{_closed_port()}")
    code, out, err = cli("models", "pull", "clip_semfaet", ALEXNET, "timm:hf-hub:org/missing")
    assert code == 2, err
    rows = _rows(out)
    assert list(rows) == ["clip_semfaet", ALEXNET, "timm:hf-hub:org/missing"]  # in the order given
    assert "│ failed " in rows["clip_semfaet"] and "did you mean clip_semfeat" in rows["clip_semfaet"]
    assert "│ ok " in rows[ALEXNET] and "downloaded, verified" in rows[ALEXNET]
    assert str(weights_dir("url") / name) in rows[ALEXNET]
    assert "│ failed " in rows["timm:hf-hub:org/missing"]
    assert "127.0.0.1 is unreachable (connection refused)" in rows["timm:hf-hub:org/missing"]
    assert (weights_dir("url") / name).read_bytes() == (server.state.root / name).read_bytes()
    # One line: how many failed and why; advice that is not "run objm models pull again".
    error = [line for line in err.splitlines() if line.startswith("error: ")]
    assert len(error) == 1
    assert error[0].startswith("error: 2 of 3 could not be pulled (clip_semfaet: 'clip_semfaet' is neither a "
                               "model-backed matcher/extractor nor a weights identity")
    assert "timm:hf-hub:org/missing: not in the local cache, and 127.0.0.1 is unreachable" in error[0]
    assert "this machine cannot reach the host: fetch the weights on a machine with internet" in error[0]
    assert "matcher.weights=/path/to/file" in error[0]
    assert "objm models pull" not in out + err
    assert "contacting 127.0.0.1 to fetch the weights timm:hf-hub:org/missing" in err


def test_pull_offline_says_the_variable_not_the_command(cli, served_alexnet, wide_console):
    code, out, err = cli("models", "pull", ALEXNET)  # OBJM_OFFLINE=1 (the test session's default)
    assert code == 2
    assert "│ failed " in _rows(out)[ALEXNET]
    assert "not in the local cache, and OBJM_OFFLINE=1 is set: no network was attempted" in out
    assert "OBJM_OFFLINE=1 is set, so nothing was downloaded: unset it where there is internet" in err
    assert "objm models pull" not in out + err and "contacting" not in err
    assert served_alexnet[0].state.requests == []


def test_pull_reports_an_already_cached_copy(cli, served_alexnet, monkeypatch, wide_console):
    server, name = served_alexnet
    monkeypatch.delenv("OBJM_OFFLINE")
    monkeypatch.setenv("OBJM_WEIGHTS_MIRROR", server.url)
    assert cli("models", "pull", ALEXNET)[0] == 0
    code, out, _ = cli("models", "pull", ALEXNET)
    assert code == 0 and "already cached, verified" in _rows(out)[ALEXNET]
    assert len(server.state.requests) == 1


# --- the spec memo behind `models list` ------------------------------------------------------------------


def test_library_answers_are_remembered_and_verified(caplog):
    from objm.weights.spec_memo import MEMO_FILE, remembered

    spec = WeightsSpec("open_clip:Tiny/test", "open_clip", "Tiny", (
        WeightsFile("checkpoint", "m.safetensors", hf_repo="org/m", hf_filenames=("m.safetensors", "m.bin")),
        WeightsFile("config", "c.json", url="https://example.invalid/c.json", sha256="a" * 64, required=False)),
        approx_size_mb=1.5)
    asked = []

    def ask() -> WeightsSpec:
        asked.append(1)
        return spec

    assert remembered(("test_spec", "Tiny"), "objm", ask) == spec
    assert remembered(("test_spec", "Tiny"), "objm", ask) == spec  # from the file: not asked again
    assert len(asked) == 1
    memo = weights_dir() / MEMO_FILE
    data = json.loads(memo.read_text())
    (key,) = [k for k in data["entries"] if k.startswith("test_spec|Tiny|objm==")]
    data["entries"][key]["value"]["spec"]["arch"] = "Edited"  # a damaged entry: its check fails
    memo.write_text(json.dumps(data))
    assert remembered(("test_spec", "Tiny"), "objm", ask) == spec
    assert len(asked) == 2 and "failed its check" in caplog.text
    assert json.loads(memo.read_text())["entries"][key]["value"]["spec"]["arch"] == "Tiny"  # replaced


def test_errors_are_not_remembered():
    from objm.weights.spec_memo import remembered

    asked = []

    def ask() -> str:
        asked.append(1)
        raise ConfigError("no such model")

    for _ in range(2):
        with pytest.raises(ConfigError):
            remembered(("test_name", "nope"), "objm", ask)
    assert len(asked) == 2


_LIST_AND_REPORT = (
    "import sys\n"
    "from objm.cli import main\n"
    "code = main(['models', 'list'])\n"
    "print('IMPORTED', sorted(m for m in ('torch', 'open_clip', 'timm', 'torchvision') if m in sys.modules))\n"
    "sys.exit(code)\n"
)


@pytest.mark.slow
def test_models_list_imports_no_model_library(tmp_path):
    """The second listing answers from the weights store's memo: no torch, open_clip, timm or torchvision."""
    env = {**os.environ, "OBJM_CACHE_DIR": str(tmp_path / "cache"), "HF_HUB_CACHE": str(tmp_path / "hf"),
           "TORCH_HOME": str(tmp_path / "torch"), "COLUMNS": "250"}
    runs = [subprocess.run([sys.executable, "-c", _LIST_AND_REPORT], capture_output=True, text=True, env=env,
                           timeout=300) for _ in range(2)]
    for proc in runs:
        assert proc.returncode == 0, proc.stderr
    first, second = (proc.stdout.rsplit("IMPORTED", 1) for proc in runs)
    assert second[1].strip() == "[]", second[1]
    assert first[0] == second[0]  # the same table, cold or warm
    for identity in ("open_clip:ViT-B-32/openai", ALEXNET, "torchvision:resnet50/IMAGENET1K_V1",
                     "timm:vit_small_patch14_dinov2.lvd142m"):
        assert identity in second[0]
    assert (Path(env["OBJM_CACHE_DIR"]) / "weights" / "specs.json").is_file()


@pytest.mark.slow  # composes every shipped option with Hydra (~0.3 s each)
def test_shipped_configs_read_as_hydra_composes_them():
    """`models list` reads option files and their `…@_here_` defaults itself: the same as Hydra's composition."""
    from omegaconf import OmegaConf

    from objm.cli.models_cmd import _yaml_with_defaults
    from objm.config.compose import option_config
    from objm.paths import config_dir

    compared = 0
    for kind in ("matcher", "extractor"):
        for path in sorted((config_dir() / kind).glob("*.yaml")):
            fast = _yaml_with_defaults(path)
            if fast is None:  # a defaults list of another form: models list asks Hydra for it
                continue
            assert fast == OmegaConf.to_container(option_config(kind, path.stem), resolve=False), path
            compared += 1
    assert compared >= 12
    assert _yaml_with_defaults(config_dir() / "matcher" / "clip_semfeat.yaml")["batch_size"] == 64  # a shared option
