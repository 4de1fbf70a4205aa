"""Conventions users know from Typer and Hydra: ``-h``, ``--cfg``/``--package``/``--resolve``/``--info``,
did-you-mean for unknown keys, and ``config show`` printing each key's documented comment."""

from __future__ import annotations

import re
from pathlib import Path

import pytest
import yaml

from conftest import REPO


@pytest.fixture(autouse=True)
def _wide_console_and_scratch_cwd(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    from objm import console

    monkeypatch.setattr(console.out, "_width", 200)
    monkeypatch.setattr(console.err, "_width", 200)
    monkeypatch.chdir(tmp_path)


@pytest.mark.parametrize("args", [[], ["run"], ["classify"], ["rearrange"], ["report"], ["config"],
                                  ["config", "show"], ["prompts", "tune"], ["models", "list"]])
def test_dash_h_is_help(cli, args: list[str]) -> None:
    code, out, err = cli(*args, "-h")
    assert code == 0, err
    assert "Usage:" in out and "--help" in out
    assert "invalid override" not in out + err


def test_cfg_job_equals_config_show(cli) -> None:
    code, shown, err = cli("config", "show", "matcher=colour_hist", "n_way=5")
    assert code == 0, err
    code, job, err = cli("run", "--cfg", "job", "matcher=colour_hist", "n_way=5")
    assert code == 0, err
    assert job == shown
    data = yaml.safe_load(job)
    assert data["n_way"] == 5 and data["matcher"]["_name_"] == "colour_hist" and "hydra" not in data


def test_cfg_hydra_package_and_resolve(cli) -> None:
    code, out, err = cli("classify", "--cfg", "hydra")
    assert code == 0, err
    assert list(yaml.safe_load(out)) == ["hydra"]
    code, out, err = cli("run", "--cfg", "job", "--package", "dataset", "--resolve", "n_way=6")
    assert code == 0, err
    assert out.startswith("# @package dataset\n")
    node = yaml.safe_load(out)
    assert node["_name_"] == "sim" and node["n_way"] == 6  # ${n_way} resolved
    code, out, err = cli("run", "--cfg", "everything")
    assert code == 2 and "choose job, hydra or all" in err


def test_info_shows_defaults_and_choices(cli) -> None:
    code, out, err = cli("run", "--info", "matcher=colour_hist")
    assert code == 0, err
    assert "Defaults list" in out and "Config search path" in out
    assert "matcher/colour_hist" in out and "matcher=colour_hist" in out
    assert f"file://{REPO / 'conf'}" in out


def test_unknown_top_level_key_did_you_mean(cli) -> None:
    code, out, err = cli("run", "n_wya=8")
    assert code == 2
    lines = [line for line in err.splitlines() if line.strip()]
    assert len(lines) == 1
    assert "did you mean n_way" in lines[0] and "+n_wya" in lines[0]


def test_unknown_plugin_key_lists_parameters(cli) -> None:
    code, out, err = cli("run", "matcher=colour_hist", "matcher.powr=2")
    assert code == 2
    lines = [line for line in err.splitlines() if line.strip()]
    assert len(lines) == 1
    assert "has no parameter 'powr'" in lines[0]
    assert "its parameters are: hue_bins, pixels, saturation_bins" in lines[0]
    code, out, err = cli("run", "matcher=colour_hist", "matcher.hue_bin=2")
    assert code == 2 and "did you mean matcher.hue_bins" in err


def test_config_show_prints_the_documented_comments(cli) -> None:
    source = (REPO / "conf" / "matcher" / "colour_hist.yaml").read_text(encoding="utf-8")
    hue_line = next(line for line in source.splitlines() if line.startswith("hue_bins:"))
    comment = hue_line.split("#", 1)[1].strip()
    code, out, err = cli("config", "show", "matcher=colour_hist")
    assert code == 0, err
    assert any(line.strip().startswith("hue_bins: 30") and line.rstrip().endswith(f"# {comment}")
               for line in out.splitlines())
    # base.yaml's comment above a top-level knob
    assert "# Number of objects per problem (the paper's N-way)" in out
    assert yaml.safe_load(out)["matcher"]["hue_bins"] == 30


def test_config_show_lvis_class_rule_and_no_comments(cli) -> None:
    code, out, err = cli("config", "show", "dataset=lvis")
    assert code == 0, err
    assert "# Rule: rank the 1203 LVIS v1 categories by image_count" in out
    # each class keeps its train rank, the comment at the end of its list item
    assert re.search(r"^  - plate +# 14$", out, re.M) and re.search(r"^  - bowl +# 26$", out, re.M)
    # a flow list's comment stays on its key, not copied onto its items (sim's image_size: [320, 240])
    code, sim, err = cli("config", "show", "dataset=sim")
    assert code == 0, err
    assert re.search(r"^  image_size: +# rendered image", sim, re.M) and not re.search(r"^  - 320 +#", sim, re.M)
    commented = yaml.safe_load(out)
    code, plain, err = cli("config", "show", "dataset=lvis", "--no-comments")
    assert code == 0, err
    assert "#" not in plain
    assert yaml.safe_load(plain) == commented


def test_prompts_tune_cfg_and_info_print_and_run_nothing(cli, tmp_path) -> None:
    out_file = tmp_path / "tuned.yaml"
    code, job, err = cli("prompts", "tune", "--cfg", "job", "dataset=sim", "n_problems=3", "--out", str(out_file))
    assert code == 0, err
    data = yaml.safe_load(job)
    assert data["n_problems"] == 3 and data["dataset"]["_name_"] == "sim" and "hydra" not in data
    code, shown, err = cli("config", "show", "--command", "prompts_tune", "dataset=sim", "n_problems=3")
    assert code == 0 and job == shown
    code, out, err = cli("prompts", "tune", "--info", "dataset=sim")
    assert code == 0 and "Defaults list" in out and "dataset/sim" in out
    assert not out_file.exists()  # nothing was tuned
