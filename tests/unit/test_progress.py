"""Staged progress (objm.runs.progress): counts, rates, ETAs, plain lines off a terminal, the run.log summary."""

from __future__ import annotations

import io
import logging
import re

import numpy as np
import pytest
from rich.console import Console

from objm.errors import ConfigError
from objm.runs import progress
from objm.runs.progress import PlainSink, RecordingSink, RichSink, Stages, StageState, choose_sink, reported_batches
from objm.runs.runlog import FILE_ONLY, ConsoleFilter, FileFilter

CONTROL = re.compile(r"[\x1b\r\x08]")  # escape sequences, carriage returns, backspaces: garbage in a log


def test_a_stage_reads_as_counts_percentage_rate_counters_and_eta():
    # 25 of 100 crops in 10 s of wall clock (2.5 s inside the model): 75 left at 2.5 crops/s of wall = 30 s.
    s = StageState("embedding", unit="crops", total=100, done=25, counts={"cache_hits": 5}, started=100.0,
                   busy_seconds=2.5, busy_done=25)
    assert s.rate() == 10.0  # the model's own pace: 25 crops / 2.5 s
    assert s.eta(now=110.0) == 30.0
    assert s.describe(now=110.0) == "25/100 crops (25%), 10.0 crops/s, cache hits 5, eta 30s"
    s.ended = 112.5
    assert s.eta() is None  # ended: nothing left to wait for
    assert s.summary() == "25/100 crops in 12.5 s, 10.0 crops/s, cache hits 5"
    s.setup["model_load"] = 4.25
    assert s.summary() == "25/100 crops in 12.5 s, 10.0 crops/s, cache hits 5, model load 4.2s"


def test_a_resumed_stage_counts_only_this_runs_work_in_its_rate():
    s = StageState("matching", unit="problems", total=20, done=15, first_done=10, started=0.0, ended=10.0)
    assert s.rate() == 0.5  # 5 problems this run in 10 s, not 15
    assert s.count_text() == "15/20 problems"
    assert StageState("classifying", unit="crops", done=7).count_text() == "7 crops"  # no total known


def test_stages_report_in_order_with_their_totals():
    rec = RecordingSink()
    with Stages(sink=rec) as stages:
        problems = stages.stage("problems", total=3, unit="problems")
        matching = stages.stage("matching", total=3, unit="problems", done=1)  # made first, starts last
        problems.start()
        for _ in range(3):
            problems.advance(1)
        progress.stage("embedding", unit="crops").add_total(16)  # a helper reports to the open Stages
        progress.stage("embedding").advance(16, cache_hits=4)
        matching.advance(2)
    assert rec.order() == ["problems", "embedding", "matching"]
    assert rec.last("problems") == ("finished", "problems", 3, 3, {})
    assert rec.last("embedding") == ("finished", "embedding", 16, 16, {"cache_hits": 4})
    assert rec.last("matching") == ("finished", "matching", 3, 3, {})
    assert (rec.opened, rec.closed) == (1, 1)
    assert [e for e in rec.events if e[1] == "embedding"][0] == ("started", "embedding", 0, 16, {})


def test_a_stages_opened_inside_another_joins_it_and_outside_any_a_stage_goes_nowhere():
    rec = RecordingSink()
    with Stages(sink=rec) as outer:
        with Stages(show=True) as inner:
            assert inner is outer
            inner.stage("crops").advance(2)
        assert progress.current() is outer  # the inner one closed nothing
    assert progress.current() is None
    assert rec.last("crops")[:3] == ("finished", "crops", 2)
    lost = progress.stage("rendering", unit="scenes")
    lost.advance(5)  # no Stages open: counted on a stage nobody draws
    assert not lost.watched and lost.state.done == 5


def test_sink_override_reaches_every_stages_opened_inside_it():
    rec = RecordingSink()
    with progress.sink_override(rec):
        with Stages(show=False):  # even one that would draw nothing
            progress.stage("episodes", total=2).advance(2)
    assert rec.last("episodes") == ("finished", "episodes", 2, 2, {})


def test_plain_lines_when_a_stage_starts_every_interval_and_when_it_ends():
    buf = io.StringIO()
    with Stages(sink=PlainSink(buf, interval=3600)) as stages:
        st = stages.stage("matching", total=3, unit="problems")
        for _ in range(3):
            st.advance(1)
    lines = buf.getvalue().splitlines()
    assert lines[0] == "matching: 0/3 problems (0%)"
    assert len(lines) == 2  # an hour's interval: no line between start and end
    assert re.fullmatch(r"matching: finished, 3/3 problems in \d+\.\d s, [\d.]+ problems/s", lines[1]), lines[1]
    buf = io.StringIO()
    with Stages(sink=PlainSink(buf, interval=0)) as stages:
        st = stages.stage("rendering", total=2, unit="scenes")
        st.advance(1, from_cache=1)
        st.advance(1, from_cache=0)
    lines = buf.getvalue().splitlines()
    assert len(lines) == 4 and lines[1].startswith("rendering: 1/2 scenes (50%), ") and "from cache 1" in lines[1]
    assert not CONTROL.search(buf.getvalue())


def test_bars_on_a_terminal_plain_lines_elsewhere_and_objm_progress_overrides(monkeypatch):
    monkeypatch.delenv("OBJM_PROGRESS", raising=False)
    pipe, tty = Console(file=io.StringIO()), Console(file=io.StringIO(), force_terminal=True)
    assert isinstance(choose_sink(pipe), PlainSink)
    assert isinstance(choose_sink(tty), RichSink)
    monkeypatch.setenv("OBJM_PROGRESS", "plain")
    assert isinstance(choose_sink(tty), PlainSink)
    monkeypatch.setenv("OBJM_PROGRESS", "off")
    assert choose_sink(tty) is None
    monkeypatch.setenv("OBJM_PROGRESS", "bars")
    with pytest.raises(ConfigError, match=r"OBJM_PROGRESS='bars' is not one of auto, bar, plain, off"):
        choose_sink(pipe)


def test_a_stage_summary_goes_to_run_log_only_in_the_order_the_stages_started(caplog):
    with caplog.at_level(logging.INFO, logger="objm.stages"):
        with Stages(show=False) as stages:
            stages.stage("b", total=1, unit="scenes").advance(1)
            stages.stage("a", total=2, unit="crops").advance(2)
            stages.stage("never")  # made, never started: not summarised
    records = [r for r in caplog.records if r.name == "objm.stages"]
    assert [r.getMessage().split(":")[0] for r in records] == ["stage b", "stage a"]
    assert records[1].getMessage().startswith("stage a: 2/2 crops in ")
    assert all(getattr(r, "objm_file_only", False) for r in records)


def test_run_log_filters():
    def record(name: str, level: int, **extra) -> logging.LogRecord:
        r = logging.LogRecord(name, level, __file__, 1, "m", None, None)
        r.__dict__.update(extra)
        return r

    file, console = FileFilter(), ConsoleFilter()
    assert file.filter(record("objm.run", logging.INFO)) and file.filter(record("objm", logging.INFO))
    assert not file.filter(record("urllib3", logging.INFO))  # another library's chatter
    assert file.filter(record("urllib3", logging.WARNING))
    assert not console.filter(record("objm.job", logging.INFO, **FILE_ONLY))
    assert console.filter(record("objm.run", logging.WARNING))


def test_watched_work_goes_in_slices_of_multiples_of_the_step_and_model_loading_is_kept_apart():
    sizes: list[int] = []
    model = {"load_seconds": 0.0}

    def encode(items):
        sizes.append(len(items))
        if len(sizes) == 1:
            model["load_seconds"] += 5.0  # the first call loads the model
        return np.asarray(items, dtype=np.float32)[:, None] * [1.0, 2.0]

    items = list(range(200))
    rec = RecordingSink()
    with Stages(sink=rec) as stages:
        st = stages.stage("embedding", unit="crops")
        st.add_total(200)
        out = reported_batches(encode, items, st, setup=lambda: model["load_seconds"], step=64)
    assert sizes[0] == 64 and sum(sizes) == 200 and all(n % 64 == 0 for n in sizes[:-1])
    np.testing.assert_array_equal(out, np.asarray(items, dtype=np.float32)[:, None] * [1.0, 2.0])
    assert st.state.done == 200 and st.state.setup == {"model_load": 5.0}
    assert st.state.busy_seconds < 5.0  # the load is not part of the crops' rate
    sizes.clear()
    with Stages(show=False) as stages:  # nobody watching: one call, as before
        reported_batches(encode, items, stages.stage("embedding"), step=64)
    assert sizes == [200]


def test_the_embedding_cache_reports_crops_and_cache_hits(tmp_path):
    from objm.embedding.cache import CachedEmbedder, EmbeddingCache

    cache = EmbeddingCache({"test": "progress"}, root=tmp_path)
    emb = CachedEmbedder(lambda xs: np.ones((len(xs), 3), dtype=np.float32), cache, key=str, digest=str,
                         stage="embedding", unit="crops")
    rec = RecordingSink()
    with Stages(sink=rec):
        emb(["a", "b", "c", "a"])  # "a" twice in one call: embedded once, the second a hit
        emb(["a", "b", "c"])  # all three from the cache now
    assert rec.last("embedding") == ("finished", "embedding", 7, 7, {"cache_hits": 4})
    assert (emb.embedded, emb.hits) == (3, 4)


def test_a_stage_cut_short_by_an_error_says_it_stopped(caplog):
    buf = io.StringIO()
    with caplog.at_level(logging.INFO, logger="objm.stages"), pytest.raises(KeyboardInterrupt):
        with Stages(sink=PlainSink(buf, interval=3600)) as stages:
            done = stages.stage("problems", total=3, unit="problems")
            done.advance(3)
            done.finish()  # ended before the interrupt: finished
            stages.stage("matching", total=3, unit="problems").advance(1)
            raise KeyboardInterrupt
    lines = buf.getvalue().splitlines()
    assert lines[1].startswith("problems: finished, 3/3 problems in ")
    assert lines[-1].startswith("matching: stopped, 1/3 problems in ")
    messages = [r.getMessage() for r in caplog.records if r.name == "objm.stages"]
    assert messages[0].startswith("stage problems: 3/3") and messages[1].startswith("stage matching (stopped): 1/3")
