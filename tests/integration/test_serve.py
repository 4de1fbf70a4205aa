"""`objm serve` over real HTTP on 127.0.0.1 (uvicorn in a thread, a free port): a good request answers
what the Python API answers, bad input gets 4xx JSON with the API's one-line messages, bodies over the
limit get 413, files only inside --allow-paths, and a few hundred concurrent requests all come back right."""

from __future__ import annotations

import base64
import json
import threading
import time
import urllib.error
import urllib.request
from concurrent.futures import ThreadPoolExecutor

import numpy as np
import pytest

from objm.deploy import client
from objm.deploy.service import ServiceThread, create_app

LIMIT = 1 << 20  # 1 MiB bodies in these tests


@pytest.fixture(scope="module")
def scenes(tmp_path_factory) -> dict:
    """Two small scenes as arrays and as files (the folder fixture's goal_01 / current_01)."""
    from folder_fixture import build_folder

    from objm.io.images import read_masks, read_rgb

    root = build_folder(tmp_path_factory.mktemp("serve") / "pairs")
    goal, current = root / "scenes" / "goal_01", root / "scenes" / "current_01"
    g_names, g_masks = read_masks(goal / "masks")
    c_names, c_masks = read_masks(current / "instances.png")
    return {"root": root, "goal_dir": goal, "current_dir": current,
            "goal": read_rgb(goal / "rgb.png"), "goal_masks": g_masks, "goal_names": g_names,
            "current": read_rgb(current / "rgb.png"), "current_masks": c_masks, "current_names": c_names}


@pytest.fixture(scope="module")
def matcher():
    import objm

    return objm.Matcher.from_config(["matcher=colour_hist"])


@pytest.fixture(scope="module")
def service(matcher, scenes):
    with ServiceThread(create_app(matcher, max_body_bytes=LIMIT, paths_root=scenes["root"])) as running:
        yield running


def _post(url: str, body: bytes, headers: dict | None = None) -> tuple[int, dict]:
    req = urllib.request.Request(url + "/match", data=body, method="POST",
                                 headers={"Content-Type": "application/json", **(headers or {})})
    try:
        with urllib.request.urlopen(req, timeout=60) as resp:
            return resp.status, json.loads(resp.read())
    except urllib.error.HTTPError as exc:
        return exc.code, json.loads(exc.read())


def _body(scenes: dict, **changes) -> dict:
    body = {"goal": {"image": base64.b64encode(client.encode_png(scenes["goal"])).decode(),
                     "masks": [base64.b64encode(client.encode_png(m)).decode() for m in scenes["goal_masks"]]},
            "current": {"image": base64.b64encode(client.encode_png(scenes["current"])).decode(),
                        "masks": [base64.b64encode(client.encode_png(m)).decode() for m in scenes["current_masks"]]}}
    body.update(changes)
    return body


def test_a_good_request_answers_what_the_api_answers(service, matcher, scenes):
    answer = client.match(service.url, scenes["goal"], scenes["goal_masks"], scenes["current"], scenes["current_masks"])
    expected = matcher.match(scenes["goal"], scenes["goal_masks"], scenes["current"], scenes["current_masks"])
    record = expected.to_record()
    assert answer["matcher"] == "colour_hist"
    assert answer["pairs"] == record["pairs"] and answer["similarity"] == record["similarity"]
    assert [(p["goal"], p["current"]) for p in answer["pairs"]] == [(0, 0), (1, 2), (2, 1)]  # banana, bowl, mug
    assert answer["unmatched_goal"] == answer["unmatched_current"] == []
    assert answer["objects"] == record["objects"]
    # an N×H×W array, one instance-label PNG, or no similarity: the same pairs
    stacked = client.match(service.url, scenes["goal"], np.stack(scenes["goal_masks"]), scenes["current"],
                           scenes["current_masks"], similarity=False)
    assert stacked["pairs"] == answer["pairs"] and "similarity" not in stacked
    label = (scenes["current_dir"] / "instances.png").read_bytes()
    body = _body(scenes, current={"image": base64.b64encode(client.encode_png(scenes["current"])).decode(),
                                  "instances": base64.b64encode(label).decode()})
    status, by_label = _post(service.url, json.dumps(body).encode())
    assert status == 200 and [{k: p[k] for k in ("goal", "current", "score")} for p in by_label["pairs"]] \
        == answer["pairs"]
    assert [p["current_name"] for p in by_label["pairs"]] == ["1", "3", "2"]  # the label image's ids
    assert [o["name"] for o in by_label["objects"]["current"]] == ["1", "2", "3"]


def test_health_and_config(service, matcher):
    health = client.health(service.url)
    assert health["status"] == "ok" and health["matcher"] == "colour_hist" and health["matches"] == matcher.calls
    config = client.config(service.url)
    assert config["names"]["matcher"] == "colour_hist" and config["max_body_bytes"] == LIMIT
    assert config["crops"]["min_area"] == 64 and config["config"]["matcher"]["hue_bins"] == 30
    with pytest.raises(client.ServiceError, match=r"^objm serve \(404\): Not Found$"):
        client._request(service.url, "/nothing", None, 10)


@pytest.mark.parametrize("body, status, message", [
    (b'{"goal": ', 400, r"^malformed JSON body: "),
    (b"[1, 2]", 400, r"^the body must be a JSON object with goal and current$"),
    (b'{"goal": {}, "current": {}, "colour": 1}', 400, r"^'colour' is not a field"),
    (json.dumps({"goal": {"image": "not base64!", "masks": []}, "current": {}}).encode(), 400,
     r"^goal.image is not valid base64$"),
    (json.dumps({"goal": {"image": base64.b64encode(b"no png here").decode(), "masks": []},
                 "current": {}}).encode(), 400, r"^cannot decode image goal.image \(empty, truncated or not an image\)"),
])
def test_malformed_requests_get_400_with_one_line(service, body, status, message):
    got, answer = _post(service.url, body)
    assert got == status and answer["status"] == status
    assert __import__("re").search(message, answer["error"]), answer["error"]
    assert "\n" not in answer["error"]


def test_input_errors_are_the_apis_messages(service, scenes):
    wrong = np.zeros((10, 10), bool)
    wrong[2:5, 2:5] = True
    with pytest.raises(client.ServiceError) as info:
        client.match(service.url, scenes["goal"], [wrong], scenes["current"], scenes["current_masks"])
    assert info.value.status == 400
    assert info.value.message == "goal_masks[0] is 10×10 (H×W) but goal_rgb is 60×80: a mask must have its image's size"
    empty = np.zeros((60, 80), bool)
    with pytest.raises(client.ServiceError, match=r"current_masks\[1\] is empty \(no True pixel\)"):
        client.match(service.url, scenes["goal"], scenes["goal_masks"], scenes["current"], [scenes["current_masks"][0],
                                                                                            empty])
    grey = base64.b64encode(client.encode_png(scenes["goal"][..., 0])).decode()
    status, answer = _post(service.url, json.dumps(_body(scenes, goal={"image": grey, "masks": []})).encode())
    assert status == 400 and answer["error"] == "goal.image is a greyscale image; objm needs colour: send 8-bit RGB"
    status, answer = _post(service.url, json.dumps(_body(scenes, labels="mug")).encode())
    assert status == 400 and answer["error"].startswith("labels must be a list of class names")


def test_bodies_over_the_limit_get_413(service, scenes):
    big = json.dumps(_body(scenes, labels=["x" * 100] * (LIMIT // 100))).encode()
    assert len(big) > LIMIT
    status, answer = _post(service.url, big)
    assert status == 413 and answer == {"status": 413, "error": f"the request body is larger than the limit of "
                                                                f"{LIMIT:,} bytes (objm serve --max-body-mb)"}

    def chunks():  # no Content-Length: the limit is applied while reading
        for start in range(0, len(big), 65536):
            yield big[start:start + 65536]

    req = urllib.request.Request(service.url + "/match", data=chunks(), method="POST",
                                 headers={"Content-Type": "application/json", "Transfer-Encoding": "chunked"})
    with pytest.raises(urllib.error.HTTPError) as info:
        urllib.request.urlopen(req, timeout=60)
    assert info.value.code == 413 and json.loads(info.value.read())["status"] == 413
    assert client.health(service.url)["status"] == "ok"  # and the service goes on


def test_files_only_inside_the_allowed_folder(service, matcher, scenes, tmp_path):
    goal, current = scenes["goal_dir"], scenes["current_dir"]
    answer = client.match_paths(service.url, "scenes/goal_01/rgb.png", "scenes/goal_01/masks",
                                str(current / "rgb.png"), str(current / "instances.png"))
    expected = client.match(service.url, scenes["goal"], scenes["goal_masks"], scenes["current"],
                            scenes["current_masks"])
    assert answer["pairs"] == [{**p, "goal_name": g, "current_name": c} for p, g, c in zip(
        expected["pairs"], ["banana", "bowl", "mug_a"], ["1", "3", "2"])]
    outside = tmp_path / "secret.png"
    outside.write_bytes((goal / "rgb.png").read_bytes())
    (scenes["root"] / "link.png").symlink_to(outside)
    for path in ("../secret.png", str(outside), "link.png", "scenes/../../secret.png"):
        with pytest.raises(client.ServiceError) as info:
            client.match_paths(service.url, path, "scenes/goal_01/masks", "scenes/current_01/rgb.png",
                               "scenes/current_01/instances.png")
        assert info.value.status == 403 and "lies outside the folder this service may read" in info.value.message
    with ServiceThread(create_app(matcher)) as closed:  # no --allow-paths: no files at all
        with pytest.raises(client.ServiceError) as info:
            client.match_paths(closed.url, str(goal / "rgb.png"), str(goal / "masks"), str(current / "rgb.png"),
                               str(current / "instances.png"))
        assert info.value.status == 403 and info.value.message == (
            "goal.image_path: this service reads no files — send base64 PNGs, or start objm serve with "
            "--allow-paths DIR")


def test_a_semantic_matcher_without_labels_is_a_400(scenes):
    from objm.deploy.api import Matcher
    from objm.registry import create_plugin

    class Semantic:  # the SemanticMatcher capability, nothing more
        extractor = object()

        def features(self, crops):
            return np.ones((len(crops), 2))

        def label_features(self, labels):
            return np.eye(len(labels))

        def similarity(self, source, target, labels):
            return np.ones((len(target), len(source)))

    m = Matcher(Semantic(), create_plugin("assigner", "hungarian"), names={"matcher": "semantic", "assigner": "h"})
    with ServiceThread(create_app(m)) as running:
        with pytest.raises(client.ServiceError) as info:
            client.match(running.url, scenes["goal"], scenes["goal_masks"], scenes["current"], scenes["current_masks"])
        assert info.value.status == 400 and "pass labels" in info.value.message
        answer = client.match(running.url, scenes["goal"], scenes["goal_masks"], scenes["current"],
                              scenes["current_masks"], labels=["mug", "bowl", "banana"])
        assert len(answer["pairs"]) == 3


def test_an_unreachable_service_is_one_error():
    import socket

    with socket.socket() as sock:  # a port nothing listens on once it is closed
        sock.bind(("127.0.0.1", 0))
        port = sock.getsockname()[1]
    with pytest.raises(client.ServiceError, match=rf"^cannot reach objm serve at http://127.0.0.1:{port}: ") as info:
        client.health(f"http://127.0.0.1:{port}", timeout=5)
    assert info.value.status == 0


class _Counting:
    """colour_hist behind a gate that records how many calls run inside the model at once."""

    def __init__(self, inner) -> None:
        self.inner, self.active, self.most, self.guard = inner, 0, 0, threading.Lock()

    def similarity(self, source, target, labels):
        with self.guard:
            self.active += 1
            self.most = max(self.most, self.active)
        try:
            time.sleep(0.001)
            return self.inner.similarity(source, target, labels)
        finally:
            with self.guard:
                self.active -= 1


@pytest.mark.slow
def test_a_few_hundred_concurrent_requests_all_come_back_right(scenes, capsys):
    from objm.deploy.api import Matcher
    from objm.registry import create_plugin

    model = _Counting(create_plugin("matcher", "colour_hist"))
    m = Matcher(model, create_plugin("assigner", "hungarian"), names={"matcher": "colour_hist", "assigner": "h"})
    expected = m.match(scenes["goal"], scenes["goal_masks"], scenes["current"], scenes["current_masks"])
    # Goal and current swapped on odd requests, so an answer mixed up between requests would show.
    swapped = m.match(scenes["current"], scenes["current_masks"], scenes["goal"], scenes["goal_masks"])
    n, workers = 300, 16
    with ServiceThread(create_app(m)) as running:
        def one(k: int) -> bool:
            if k % 2:
                answer = client.match(running.url, scenes["current"], scenes["current_masks"], scenes["goal"],
                                      scenes["goal_masks"], timeout=120)
                return [(p["goal"], p["current"]) for p in answer["pairs"]] == [tuple(p[:2]) for p in swapped.pairs]
            answer = client.match(running.url, scenes["goal"], scenes["goal_masks"], scenes["current"],
                                  scenes["current_masks"], timeout=120)
            return [(p["goal"], p["current"]) for p in answer["pairs"]] == [tuple(p[:2]) for p in expected.pairs]

        started = time.perf_counter()
        with ThreadPoolExecutor(workers) as pool:
            answers = list(pool.map(one, range(n)))
        seconds = time.perf_counter() - started
        served = client.health(running.url)["matches"]
    assert answers == [True] * n  # every request answered, each with its own pairs
    assert served == n + 2  # none lost, none counted twice (the two direct calls above)
    assert model.most == 1  # never two forward passes in the model at once
    with capsys.disabled():
        print(f"\n{n} requests from {workers} threads in {seconds:.2f} s: {n / seconds:.0f} requests/s")


@pytest.mark.slow
def test_the_readme_client_example_prints_what_the_readme_shows(matcher, tmp_path, monkeypatch):
    import contextlib
    import io

    from conftest import REPO
    from deploy_fixture import export_robot_demo, readme_robot_blocks

    blocks = readme_robot_blocks((REPO / "README.md").read_text(encoding="utf-8"))
    index = next(i for i, (lang, text) in enumerate(blocks) if lang == "python" and "deploy.client import match" in text)
    monkeypatch.chdir(export_robot_demo(tmp_path / "demo"))
    with ServiceThread(create_app(matcher)) as running:
        code = blocks[index][1].replace("http://127.0.0.1:8765", running.url)
        printed = io.StringIO()
        with contextlib.redirect_stdout(printed):
            exec(compile(code, "README.md", "exec"), {"__name__": "readme"})
    assert printed.getvalue() == blocks[index + 1][1]
