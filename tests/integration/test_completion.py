"""Shell completion through click's machinery, in-process: commands, config groups, their options and keys."""

from __future__ import annotations

import sys
from importlib import metadata
from pathlib import Path

import pytest

from conftest import REPO

MATCHERS = sorted({p.stem for p in (REPO / "conf" / "matcher").glob("*.yaml")}
                  | {ep.name for ep in metadata.entry_points(group="objm.matchers")})


@pytest.fixture
def complete(monkeypatch, capsys):
    """``complete(shell, *words)``: what objm answers the shell for the command line ``words`` (the last, partial)."""
    from objm.cli import main

    def run(shell: str, *words: str) -> list[str]:
        monkeypatch.setenv("_OBJM_COMPLETE", f"complete_{shell}")
        if shell == "bash":  # bash splits at "=" and hands over its words, one per line
            monkeypatch.setenv("COMP_WORDS", "\n".join(words))
            monkeypatch.setenv("COMP_CWORD", str(len(words) - 1))
        else:
            monkeypatch.setenv("_TYPER_COMPLETE_ARGS", " ".join(words))
        capsys.readouterr()
        assert main([]) == 0
        return capsys.readouterr().out.splitlines()

    return run


def test_matcher_completes_to_every_matcher_without_importing_a_plugin(complete, monkeypatch):
    for name in [m for m in sys.modules if m == "objm_plugins" or m.startswith(("objm_plugins.", "torch"))]:
        monkeypatch.delitem(sys.modules, name)
    monkeypatch.setitem(sys.modules, "objm_plugins", None)  # importing any plugin now fails
    monkeypatch.setitem(sys.modules, "torch", None)
    # bash: "matcher=" arrives as "matcher", "="; the answers are what follows "=".
    assert complete("bash", "objm", "run", "matcher", "=") == MATCHERS
    assert complete("bash", "objm", "run", "matcher", "=", "clip_") == ["clip_discrete", "clip_semfeat", "clip_visual"]
    assert complete("bash", "objm", "run", "-m", "matcher", "=", "random,clip_s") == ["random,clip_semfeat"]


def test_a_groups_node_completes_to_its_keys_and_a_key_to_its_value(complete):
    from objm.config.compose import compose

    sim = compose("run", ["dataset=sim"]).dataset
    keys = [f"dataset.{k}." if hasattr(sim[k], "keys") else f"dataset.{k}=" for k in sim if not k.startswith("_")]
    assert complete("bash", "objm", "run", "dataset.") == keys
    assert "dataset.setting=" in keys and "dataset.difficulty=" in keys
    assert complete("bash", "objm", "run", "dataset.setting", "=") == ["same_instance"]  # its current value
    assert complete("bash", "objm", "run", "dataset.square", "=") == ["false", "true"]
    # An earlier override's choice applies: the visual matcher's extractor is a node.
    assert complete("bash", "objm", "run", "matcher", "=", "visual", "matcher.ex") == ["matcher.extractor."]


def test_a_bare_word_completes_to_the_groups_and_the_top_level_knobs(complete):
    found = complete("bash", "objm", "run", "")
    assert {"dataset=", "matcher=", "assigner=", "prompts=", "experiment=", "hydra/launcher="} <= set(found)
    assert {"n_way=", "n_problems=", "seed=", "device=", "matcher.", "hydra.run.dir="} <= set(found)
    assert "local=" not in found and "paths=" not in found
    assert complete("bash", "objm", "run", "n_") == ["n_way=", "n_problems="]
    assert complete("bash", "objm", "rearrange", "episodes", "=") == ["5"]
    assert "crops=" in complete("bash", "objm", "classify", "cr")
    assert complete("bash", "objm", "prompts", "tune", "matcher", "=", "clip_s") == ["clip_semfeat"]


def test_commands_and_options_complete_as_typer_completes_them(complete):
    assert {"run", "classify", "rearrange", "prompts", "report", "runs", "config"} <= set(complete("bash", "objm", ""))
    assert {"--multirun", "--format", "--fail-fast"} <= set(complete("bash", "objm", "run", "--"))
    assert complete("bash", "objm", "run", "--format", "m") == ["markdown"]


def test_zsh_gets_whole_overrides(complete):
    (line,) = complete("zsh", "objm", "run", "matcher=colour")
    assert line == """_arguments '*: :(("matcher=colour_hist"))'"""


def test_show_completion_prints_a_script_and_install_completion_installs_it(cli, monkeypatch, tmp_path):
    monkeypatch.setenv("_TYPER_COMPLETE_TEST_DISABLE_SHELL_DETECTION", "1")  # name the shell instead of detecting it
    code, out, err = cli("--show-completion", "bash")
    assert code == 0, err
    assert "_OBJM_COMPLETE=complete_bash" in out and "complete -o default -F _objm_completion objm" in out
    monkeypatch.setenv("HOME", str(tmp_path))
    code, out, err = cli("--install-completion", "bash")
    assert code == 0, err
    script = Path(tmp_path / ".bash_completions" / "objm.sh")
    assert "_OBJM_COMPLETE=complete_bash" in script.read_text()
    assert f"source '{script}'" in (tmp_path / ".bashrc").read_text()
