"""run.log and the staged progress of in-process commands: run (ColourHist; an embedding matcher), a sweep,
classify, prompts tune and rearrange.

The embedding matcher is ``matcher=visual matcher.extractor=colour_hist``: the core's EmbeddingMatcher
(embedding cache, ``prepare`` per chunk) over a weight-free extractor.
"""

from __future__ import annotations

import json
import logging
import re

import pytest
import yaml

from conftest import read_jsonl
from objm.runs.progress import RecordingSink, sink_override
from tiny_models import TINY_CLIP_OVERRIDES

SIM = ["dataset=sim", "n_way=3", "n_problems=4", "dataset.image_size=[160,120]"]
EMBEDDING = ["matcher=visual", "matcher.extractor=colour_hist"]
CONTROL = re.compile(r"[\x1b\r\x08]")


def _messages(run) -> list[str]:
    """run.log's records as ``LEVEL message`` (the ``[time][logger]`` prefix dropped)."""
    out = []
    for line in (run / "run.log").read_text().splitlines():
        head, _, message = line.partition("] ")
        out.append(f"{head.rsplit('[', 1)[1]} {message}")
    return out


def _stage_lines(messages: list[str]) -> list[str]:
    return [m for m in messages if m.startswith("INFO stage ")]


def test_run_log_holds_the_command_the_stages_with_counts_warnings_and_the_end(cli, tmp_path):
    run = tmp_path / "run"
    rec = RecordingSink()
    with sink_override(rec):
        code, _, err = cli("run", "matcher=colour_hist", *SIM, "plot_problem=sim:000099", f"hydra.run.dir={run}")
    assert code == 0, err
    # Progress: the stages in the order they started, each with its total.
    assert rec.order() == ["problems", "rendering", "matching"]
    assert rec.last("problems")[2:4] == (4, 4)
    _, _, done, total, counts = rec.last("rendering")
    assert (done, total) == (8, 8) and 0 <= counts["from_cache"] <= 8  # two scenes a problem
    assert rec.last("matching")[2:4] == (4, 4)
    # run.log, read back.
    messages = _messages(run)
    assert messages[:3] == [
        f"INFO command: objm run matcher=colour_hist dataset=sim n_way=3 n_problems=4 "
        f"'dataset.image_size=[160,120]' plot_problem=sim:000099 hydra.run.dir={run}",
        f"INFO run directory: {run}",
        "INFO choices: assigner=hungarian dataset=sim matcher=colour_hist prompts=template",
    ]
    assert "WARNING plot_problem=sim:000099 is not a problem of this run: no plot for it" in messages
    stages = _stage_lines(messages)
    assert [s.split(":")[0] for s in stages] == ["INFO stage problems", "INFO stage rendering", "INFO stage matching"]
    assert re.fullmatch(r"INFO stage problems: 4/4 problems in \d+\.\d s, [\d.]+ problems/s", stages[0]), stages[0]
    assert re.fullmatch(r"INFO stage rendering: 8/8 scenes in \d+\.\d s, [\d.]+ scenes/s, from cache \d", stages[1])
    assert stages[2].startswith("INFO stage matching: 4/4 problems in ")
    assert re.fullmatch(r"INFO finished in \d+\.\d s", messages[-1]), messages[-1]
    assert not (run / "run.log").read_text().count("\x1b")
    # The command and the stage summary are run.log's alone: the console has its own progress.
    assert "command: objm run" not in err and "stage problems" not in err
    # The command closed run.log: nothing logged later in this process lands in it.
    assert not [h for h in logging.getLogger().handlers if isinstance(h, logging.FileHandler)]
    logging.getLogger("objm.run").warning("after the command")
    assert "after the command" not in (run / "run.log").read_text()


def test_off_a_terminal_progress_is_plain_lines_on_stderr(cli, tmp_path):
    code, out, err = cli("run", "matcher=colour_hist", *SIM, f"hydra.run.dir={tmp_path / 'a'}")
    assert code == 0, err
    code, out, err = cli("run", "matcher=colour_hist", *SIM, f"hydra.run.dir={tmp_path / 'b'}")  # scenes cached now
    assert code == 0, err
    lines = err.splitlines()
    assert "problems: 0/4 problems (0%)" in lines and "rendering: 0/8 scenes (0%)" in lines
    assert any(re.fullmatch(r"rendering: finished, 8/8 scenes in \d+\.\d s, [\d.]+ scenes/s, from cache 8", line)
               for line in lines), err
    assert any(line.startswith("matching: finished, 4/4 problems in ") for line in lines), err
    assert not CONTROL.search(err)
    assert "problems:" not in out  # results on stdout, progress on stderr


def test_an_embedding_matcher_shows_its_crops_and_cache_hits(cli, tmp_path):
    args = ["run", *EMBEDDING, *SIM, "seed=1414"]  # a seed no other test uses: crops not yet cached
    rec = RecordingSink()
    with sink_override(rec):
        code, _, err = cli(*args, f"hydra.run.dir={tmp_path / 'cold'}")
    assert code == 0, err
    assert rec.order() == ["problems", "rendering", "embedding", "matching"]
    crops = sum(len(r["source"]) + len(r["target"]) for r in read_jsonl(tmp_path / "cold" / "problems.jsonl"))
    assert crops > 0 and rec.last("embedding")[2:] == (crops, crops, {"cache_hits": 0})
    results = json.loads((tmp_path / "cold" / "results.json").read_text())
    assert (results["crops_embedded"], results["cache_hits"]) == (crops, 0)
    rec = RecordingSink()
    with sink_override(rec):
        code, _, err = cli(*args, f"hydra.run.dir={tmp_path / 'warm'}")
    assert code == 0, err
    assert rec.last("embedding")[2:] == (crops, crops, {"cache_hits": crops})
    assert rec.last("rendering")[4] == {"from_cache": 8}
    stage = [m for m in _stage_lines(_messages(tmp_path / "warm")) if m.startswith("INFO stage embedding")]
    assert re.fullmatch(rf"INFO stage embedding: {crops}/{crops} crops in \d+\.\d s(, [\d.]+ crops/s)?, "
                        rf"cache hits {crops}", stage[0]), stage


def test_a_failed_run_ends_its_log_with_the_error(cli, tmp_path):
    run = tmp_path / "run"
    code, _, err = cli("run", "matcher=colour_hist", "dataset=sim", "n_way=30", f"hydra.run.dir={run}")
    assert code == 2 and "n_way=30" in err
    last = _messages(run)[-1]
    assert re.match(r"ERROR failed after \d+\.\d s: n_way=30 ", last), last


def test_each_job_of_a_sweep_logs_the_sweep_and_its_own_command(cli, toy_plugins, tmp_path):
    sweep = tmp_path / "sweep"
    code, _, err = cli("run", "-m", "matcher=random,colour_hist", "dataset=toy", "n_problems=2", "--fail-fast",
                       f"hydra.sweep.dir={sweep}")
    assert code == 0, err
    for num, matcher in enumerate(["random", "colour_hist"]):
        messages = _messages(sweep / str(num))
        assert messages[:2] == [
            f"INFO command: objm run -m --fail-fast matcher=random,colour_hist dataset=toy n_problems=2 "
            f"hydra.sweep.dir={sweep}",
            f"INFO job: objm run matcher={matcher} dataset=toy n_problems=2 hydra.run.dir={sweep / str(num)}",
        ]
        assert any(m.startswith("INFO stage matching: 2/2 problems in ") for m in messages)


def test_classify_logs_into_run_log_with_its_stages(cli, toy_plugins, tiny_clip, tmp_path):
    run = tmp_path / "run"
    rec = RecordingSink()
    with sink_override(rec):
        code, _, err = cli("classify", "dataset=toy", "n_problems=2", *TINY_CLIP_OVERRIDES, f"hydra.run.dir={run}")
    assert code == 0, err
    n = json.loads((run / "results.json").read_text())["metrics"]["n_crops"]
    assert n == 2 * 16  # toy: 8 sources and 8 targets a problem, each crop once
    assert rec.order() == ["problems", "embedding", "classifying"]
    assert rec.last("problems")[2:4] == (2, 2) and rec.last("embedding")[2:4] == (n, n)
    assert rec.last("classifying")[2:4] == (n, None)
    messages = _messages(run)
    assert messages[0] == ("INFO command: objm classify dataset=toy n_problems=2 matcher.model=objm-tiny-clip "
                           f"matcher.pretrained=null matcher.allow_random_weights=true device=cpu hydra.run.dir={run}")
    stages = _stage_lines(messages)
    names = [s.split(":")[0].removeprefix("INFO stage ") for s in stages]
    assert names == ["problems", "embedding", "classifying"]
    assert stages[1].startswith(f"INFO stage embedding: {n}/{n} crops in ") and "cache hits " in stages[1]
    assert stages[2].startswith(f"INFO stage classifying: {n} crops in ")
    assert not list(run.glob("classify.log"))


def test_prompts_tune_shows_its_stages_with_counts(cli, toy_plugins, tiny_clip, tmp_path):
    cands = tmp_path / "cands.yaml"
    cands.write_text(yaml.safe_dump({"red": ["a red square", "a tomato"], "blue": ["a blue square"]}))
    out = tmp_path / "tuned.yaml"
    rec = RecordingSink()
    with sink_override(rec):
        code, _, err = cli("prompts", "tune", "dataset=toy", "n_problems=2", *TINY_CLIP_OVERRIDES, "--shots", "1",
                           "--candidates", str(cands), "--out", str(out))
    assert code == 0, err
    report = json.loads(out.with_suffix(".report.json").read_text())
    crops = report["n_tune"] + report["n_held_out"]
    assert rec.order() == ["problems", "embedding", "embedding prompts", "selecting"]
    assert rec.last("embedding")[2:4] == (crops, crops)
    _, _, done, total, _ = rec.last("embedding prompts")
    assert done == total and total >= 8 + 3  # the 8 classes' prompts (before), the 3 candidates, …
    candidates = sum(len(row["candidates"]) for row in report["per_class"].values())
    assert rec.last("selecting")[2:] == (8, 8, {"candidates": candidates})


@pytest.mark.slow
def test_rearrange_logs_into_run_log_with_its_episodes(cli, tmp_path):
    run = tmp_path / "run"
    code, _, err = cli("rearrange", "scene.n_objects=2", "episodes=1", "pictures=false", f"hydra.run.dir={run}")
    assert code == 0, err
    results = json.loads((run / "results.json").read_text())
    messages = _messages(run)
    assert messages[0] == ("INFO command: objm rearrange scene.n_objects=2 episodes=1 pictures=false "
                           f"hydra.run.dir={run}")
    stages = _stage_lines(messages)
    assert stages[0].startswith("INFO stage episodes: 1/1 episodes in ")
    assert f"objects in place {results['metrics']['objects_in_place']}" in stages[0]
    assert re.fullmatch(r"INFO finished in \d+\.\d s", messages[-1])
    assert not list(run.glob("rearrange.log"))
