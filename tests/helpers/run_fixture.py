"""Run directories as objm commands write them, without running anything (for report tests)."""

from __future__ import annotations

import json
from pathlib import Path

import yaml


def fake_run(root: Path, name: str, *, command: str = "run", dataset: str = "lvis", setting: str | None = None,
             n_way: int | None = 8, matcher: str = "colour_hist", labels: str | None = None, correct: int = 3,
             valid: int = 10, weights: str = "none", metrics: dict | None = None, choices: dict | None = None,
             **extra) -> Path:
    """A run directory as any objm command writes it (config.yaml, overrides.yaml, results.json)."""
    run = root / name
    run.mkdir(parents=True)
    config = {"n_way": n_way, "seed": 0, "dataset": {"_name_": dataset, "setting": setting},
              "matcher": {"_name_": matcher, **({"labels": labels} if labels else {})}}
    (run / "config.yaml").write_text(yaml.safe_dump(config))
    (run / "overrides.yaml").write_text("[]\n")
    results = {"schema_version": 1, "command": command, "status": "complete",
               "metrics": metrics or {"accuracy": correct / valid, "correct": correct, "valid": valid},
               "n_problems": 10, "setting": setting, "n_way": n_way, "dataset": dataset, "matcher": matcher,
               "choices": choices or {"dataset": dataset, "matcher": matcher}, "weights": weights, "shard": None,
               **extra}
    (run / "results.json").write_text(json.dumps(results))
    return run
