"""Before a network wait: say who is contacted and why; with no route, fail fast in one line.

Hosts are local: a closed port on 127.0.0.1 (connection refused), a listening socket whose
accept queue is full (SYNs are dropped: a black hole, as an unrouted address behaves),
a ``.invalid`` name (never resolves), and 127.0.0.1 servers. Times are never asserted;
the timeout the probe used is.
"""

from __future__ import annotations

import socket
from pathlib import Path

import pytest

from http_fixture import LocalServer
from objm.errors import ConfigError
from objm.io import reachability
from objm.io.download import download_file
from objm.io.reachability import HostUnreachableError, probe
from objm.weights.network import requested_by
from objm.weights.resolve import WeightsFile, WeightsMissingError, WeightsSpec, resolve


@pytest.fixture(autouse=True)
def online(isolated_caches, monkeypatch):
    """Own caches, downloads allowed (each test points them at a local host), no remembered probes."""
    for var in ("OBJM_OFFLINE", "HF_HUB_OFFLINE", "OBJM_WEIGHTS_MIRROR", "HF_ENDPOINT", "OBJM_CONNECT_TIMEOUT",
                "https_proxy", "http_proxy", "HTTPS_PROXY", "HTTP_PROXY", "no_proxy", "NO_PROXY"):
        monkeypatch.delenv(var, raising=False)
    reachability.forget()
    yield isolated_caches
    reachability.forget()


@pytest.fixture
def closed_port() -> int:
    """A port on 127.0.0.1 that nothing listens on (connection refused)."""
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.fixture
def black_hole():
    """``(host, port)`` where a TCP handshake never completes: a listener whose backlog is full."""
    server = socket.socket()
    server.bind(("127.0.0.1", 0))
    server.listen(0)
    address = server.getsockname()
    fillers = []
    for _ in range(4):  # fill the accept queue; later SYNs are dropped
        c = socket.socket()
        c.setblocking(False)
        c.connect_ex(address)
        fillers.append(c)
    probe_sock = socket.socket()
    probe_sock.settimeout(0.2)
    try:
        probe_sock.connect(address)
        filled = False
    except (TimeoutError, socket.timeout):
        filled = True
    finally:
        probe_sock.close()
    if not filled:
        pytest.skip("this kernel accepts connections beyond the listen backlog: no local black hole")
    yield address
    for c in fillers:
        c.close()
    server.close()


@pytest.fixture
def connects(monkeypatch):
    """Every ``socket.create_connection`` call's (address, timeout), recorded (the call still happens)."""
    calls = []
    real = socket.create_connection

    def recording(address, timeout=None, *args, **kwargs):
        calls.append((tuple(address), timeout))
        return real(address, timeout, *args, **kwargs)

    monkeypatch.setattr(reachability.socket, "create_connection", recording)
    return calls


def _hf_spec(repo: str = "org/tiny") -> WeightsSpec:
    wf = WeightsFile(role="checkpoint", filename="model.safetensors", hf_repo=repo,
                     hf_filenames=("model.safetensors", "pytorch_model.bin"))
    return WeightsSpec(identity=f"timm:hf-hub:{repo}", family="timm", arch="tiny", files=(wf,))


def _url_spec(filename: str = "tiny-00000000.pth") -> WeightsSpec:
    wf = WeightsFile(role="checkpoint", filename=filename, url=f"https://example.invalid/{filename}",
                     sha256_prefix="00000000")
    return WeightsSpec(identity="torchvision:tiny/TEST", family="torchvision", arch="tiny", files=(wf,),
                       approx_size_mb=233.0)


# --- the probe ----------------------------------------------------------------------------------


def test_refused_connection_is_one_line_naming_the_host(closed_port, connects):
    with pytest.raises(HostUnreachableError) as info:
        probe(f"http://127.0.0.1:{closed_port}/x.bin")
    assert str(info.value).startswith("127.0.0.1 is unreachable (connection refused)")
    assert "\n" not in str(info.value) and info.value.port == closed_port
    assert connects == [(("127.0.0.1", closed_port), 3.0)]  # the default connect timeout


def test_black_hole_waits_only_the_connect_timeout(black_hole, connects, monkeypatch):
    monkeypatch.setenv("OBJM_CONNECT_TIMEOUT", "0.2")
    host, port = black_hole
    with pytest.raises(HostUnreachableError) as info:
        probe(f"http://{host}:{port}/weights.bin")
    assert connects == [((host, port), 0.2)]
    assert str(info.value).startswith(f"{host} is unreachable (no answer within 0.2 s; "
                                      "OBJM_CONNECT_TIMEOUT=SECONDS waits longer)")
    assert info.value.timeout == 0.2


def test_unresolvable_name(connects):
    with pytest.raises(HostUnreachableError, match=r"^objm-no-such-host\.invalid is unreachable "
                                                   r"\(cannot resolve the host"):
        probe("https://objm-no-such-host.invalid/x")
    assert connects == [(("objm-no-such-host.invalid", 443), 3.0)]


def test_answers_are_remembered_so_one_host_costs_one_probe(closed_port, connects):
    url = f"http://127.0.0.1:{closed_port}/a"
    for _ in range(3):
        with pytest.raises(HostUnreachableError, match="connection refused"):
            probe(url)
    assert len(connects) == 1
    with LocalServer(Path(".")) as server:
        probe(server.url + "/x")
        probe(server.url + "/y")
    assert len(connects) == 2
    reachability.forget()
    with pytest.raises(HostUnreachableError):
        probe(url)
    assert len(connects) == 3


def test_file_urls_need_no_probe(connects, tmp_path):
    probe((tmp_path / "x").as_uri())
    assert connects == []


@pytest.mark.parametrize("value", ["abc", "0", "-1", "nan", "inf"])
def test_connect_timeout_must_be_a_positive_number(monkeypatch, value):
    monkeypatch.setenv("OBJM_CONNECT_TIMEOUT", value)
    with pytest.raises(ConfigError, match=f"OBJM_CONNECT_TIMEOUT='{value}' is not a positive number of seconds"):
        probe("http://127.0.0.1:1/x")


def test_a_proxy_is_probed_instead_of_the_host(monkeypatch, closed_port, connects):
    monkeypatch.setenv("https_proxy", f"http://127.0.0.1:{closed_port}")
    with pytest.raises(HostUnreachableError) as info:
        probe("https://huggingface.co/org/repo")
    assert connects == [(("127.0.0.1", closed_port), 3.0)]
    assert str(info.value).startswith(f"huggingface.co is unreachable through the proxy 127.0.0.1:{closed_port} "
                                      "(connection refused)")
    monkeypatch.setenv("no_proxy", "huggingface.co")
    assert reachability.endpoint("https://huggingface.co/x") == ("huggingface.co", 443, None)


# --- downloads ------------------------------------------------------------------------------------


def test_download_file_fails_at_once_without_a_request(closed_port, tmp_path, connects):
    dest = tmp_path / "x.bin"
    url = f"http://127.0.0.1:{closed_port}/x.bin"
    with pytest.raises(HostUnreachableError) as info:
        download_file(url, dest, progress=False, retries=5, timeout=60)
    assert str(info.value).startswith(f"download of {url} to {dest} failed: 127.0.0.1 is unreachable "
                                      "(connection refused)")
    assert len(connects) == 1  # the probe only: no attempt, no retry
    assert not dest.exists() and not dest.with_name("x.bin.part").exists()


def test_download_file_announces_its_purpose(tmp_path, capsys):
    (tmp_path / "served").mkdir()
    (tmp_path / "served" / "a.bin").write_bytes(b"abc")
    with LocalServer(tmp_path / "served") as server:
        download_file(f"{server.url}/a.bin", tmp_path / "a.bin", progress=False, purpose="fetch a test file")
        download_file(f"{server.url}/a.bin", tmp_path / "b.bin", progress=False)  # no purpose: no line
    assert capsys.readouterr().err == "contacting 127.0.0.1 to fetch a test file…\n"
    assert (tmp_path / "a.bin").read_bytes() == b"abc"


# --- weights ------------------------------------------------------------------------------------


def test_unreachable_hugging_face_fails_before_the_hub_library_retries(monkeypatch, closed_port, capsys):
    import huggingface_hub

    called = []
    monkeypatch.setattr(huggingface_hub, "hf_hub_download", lambda *a, **k: called.append(a))
    monkeypatch.setenv("HF_ENDPOINT", f"http://127.0.0.1:{closed_port}")
    with requested_by("matcher tiny_matcher"), pytest.raises(WeightsMissingError) as info:
        resolve(_hf_spec(), progress=False)
    assert called == []  # huggingface_hub (5 retries, ~23 s with no route) was never asked
    err = info.value
    assert err.cause == "unreachable" and err.exit_code == 2
    text = str(err)
    assert "\n" not in text
    assert text.startswith("pretrained weights timm:hf-hub:org/tiny are not available (not in the local cache, "
                           "and 127.0.0.1 is unreachable (connection refused))")
    assert "matcher.weights=/path/to/file" in text and "on a machine with internet" in text
    assert capsys.readouterr().err == ("contacting 127.0.0.1 to fetch the weights timm:hf-hub:org/tiny for matcher "
                                       "tiny_matcher (repo org/tiny, file model.safetensors)…\n")


def test_unreachable_url_mirror_names_the_host_and_the_option(monkeypatch, closed_port, capsys):
    monkeypatch.setenv("OBJM_WEIGHTS_MIRROR", f"http://127.0.0.1:{closed_port}/mirror")
    with pytest.raises(WeightsMissingError) as info:
        resolve(_url_spec(), progress=False, option="extractor.weights")
    assert info.value.cause == "unreachable"
    assert "127.0.0.1 is unreachable (connection refused)" in str(info.value)
    assert "extractor.weights=/path/to/file" in str(info.value)
    assert capsys.readouterr().err == ("contacting 127.0.0.1 to fetch the weights torchvision:tiny/TEST "
                                       "(file tiny-00000000.pth, ~233 MB)…\n")


@pytest.mark.parametrize("env", ["OBJM_OFFLINE", "HF_HUB_OFFLINE"])
def test_offline_attempts_no_network_and_says_which_variable(monkeypatch, env, capsys):
    monkeypatch.setenv(env, "1")

    def no_socket(*args, **kwargs):
        raise AssertionError("offline: no connection may be opened")

    monkeypatch.setattr(reachability.socket, "create_connection", no_socket)
    for spec in (_hf_spec(), _url_spec()):
        with pytest.raises(WeightsMissingError) as info:
            resolve(spec, progress=False)
        assert info.value.cause == "offline"
        assert f"not in the local cache, and {env}=1 is set: no network was attempted" in str(info.value)
    assert "contacting" not in capsys.readouterr().err


# --- through the CLI: who asked, and the dataset first ---------------------------------------------


@pytest.mark.slow  # imports torchvision to work out alexnet's weights
def test_run_names_the_matcher_that_needs_the_weights(cli, toy_plugins, tmp_path, monkeypatch, closed_port):
    monkeypatch.setenv("OBJM_WEIGHTS_MIRROR", f"http://127.0.0.1:{closed_port}")
    code, _, err = cli("run", "matcher=alexnet_s", "dataset=toy", "n_problems=2", f"hydra.run.dir={tmp_path / 'r'}")
    lines = [line for line in err.splitlines() if line.strip() and not line.startswith("pybullet build")]
    assert code == 2, err
    assert len(lines) == 2, err
    assert lines[0].startswith("contacting 127.0.0.1 to fetch the weights torchvision:alexnet/IMAGENET1K_V1 "
                               "for matcher alexnet_s (file alexnet-owt-7be5be79.pth")
    assert lines[1].startswith("error: pretrained weights torchvision:alexnet/IMAGENET1K_V1 are not available "
                               "(not in the local cache, and 127.0.0.1 is unreachable (connection refused))")
    assert not (tmp_path / "r" / "results.json").exists()


@pytest.mark.parametrize("command", [["run"], ["classify"], ["prompts", "tune"]])
def test_a_missing_dataset_is_reported_before_absent_weights(cli, tmp_path, monkeypatch, closed_port, command):
    # Weights absent and their host unreachable: the dataset error must come first, with no contact.
    monkeypatch.setenv("HF_ENDPOINT", f"http://127.0.0.1:{closed_port}")
    monkeypatch.setenv("OBJM_WEIGHTS_MIRROR", f"http://127.0.0.1:{closed_port}")
    extra = [] if command == ["prompts", "tune"] else [f"hydra.run.dir={tmp_path / 'r'}"]
    code, _, err = cli(*command, "dataset=lvis", "matcher=clip_semfeat", *extra)
    assert code != 0
    assert "error: dataset.root is not set: it must name the LVIS data folder" in err, err
    assert "pretrained weights" not in err and "contacting" not in err
