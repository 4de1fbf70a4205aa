"""The test suite's own layout rules (issue 13): helpers and fakes in their folders, e2e marked slow."""

from __future__ import annotations

import ast
import importlib.metadata
import shlex
from pathlib import Path

from conftest import FAKES, REPO, TESTS

FOLDERS = ("unit", "integration", "e2e")
TEST_FILES = sorted(p for folder in FOLDERS for p in (TESTS / folder).glob("test_*.py"))


def _imported_modules(tree: ast.Module) -> set[str]:
    names: set[str] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            names.update(alias.name.split(".")[0] for alias in node.names)
        elif isinstance(node, ast.ImportFrom) and node.module and not node.level:
            names.add(node.module.split(".")[0])
    return names


def test_the_three_folders_hold_the_tests_and_names_are_unique():
    assert {p.parent.name for p in TEST_FILES} == set(FOLDERS)
    assert not list(TESTS.glob("test_*.py")), "tests belong in tests/unit, tests/integration or tests/e2e"
    stems = [p.stem for p in TEST_FILES]
    assert len(stems) == len(set(stems)), sorted(s for s in stems if stems.count(s) > 1)


def test_no_test_module_imports_another_test_module():
    stems = {p.stem for p in TEST_FILES}
    offenders = {str(p.relative_to(TESTS)): sorted(_imported_modules(ast.parse(p.read_text())) & stems)
                 for p in TEST_FILES}
    assert {f: m for f, m in offenders.items() if m} == {}, "move shared builders to tests/helpers/"


def test_no_stale_importorskip_guards():
    for path in TEST_FILES:
        if path == Path(__file__):
            continue
        text = path.read_text()
        assert "not written yet" not in text, path
        for module in ("torch", "submitit"):  # hard dependencies: a missing one must fail, not skip
            assert f'importorskip("{module}"' not in text, (path, module)


def _marks_module_slow(tree: ast.Module) -> bool:
    for node in tree.body:
        if isinstance(node, ast.Assign) and any(isinstance(t, ast.Name) and t.id == "pytestmark"
                                                for t in node.targets):
            return "pytest.mark.slow" in ast.unparse(node.value)
    return False


def test_every_e2e_module_is_marked_slow():
    unmarked = [p.name for p in TEST_FILES if p.parent.name == "e2e"
                and not _marks_module_slow(ast.parse(p.read_text()))]
    assert unmarked == []


def test_ci_runs_every_test_including_slow_ones():
    ci = (REPO / ".ci" / "run").read_text()
    pytest_lines = [shlex.split(line) for line in ci.splitlines() if "pytest" in line and not line.startswith("#")]
    assert pytest_lines, ".ci/run runs no pytest"
    for words in pytest_lines:
        options = words[words.index("pytest") + 1:]
        assert not {"-m", "-k", "--deselect"} & set(options), words


def test_the_toy_fake_is_a_real_distribution_with_its_entry_points():
    site = FAKES / "toy_plugins"
    (dist,) = importlib.metadata.distributions(path=[str(site)])
    assert (dist.metadata["Name"], dist.version) == ("objm-toy-plugins", "1.0")
    assert {(ep.group, ep.name, ep.value) for ep in dist.entry_points} == {
        ("objm.datasets", "toy", "objm_toy_plugins:ToyDataset"),
        ("objm.matchers", "flaky", "objm_toy_plugins:FlakyMatcher"),
    }
    assert (site / "objm_toy_plugins" / "__init__.py").is_file()
    assert not (TESTS / "conftest.py").read_text().count("class ToyDataset"), "the toy plugin is a file, not a string"


def test_toy_plugins_fixture_installs_the_fake(toy_plugins: Path):
    from objm.registry import list_plugins

    assert toy_plugins.is_dir() and FAKES not in toy_plugins.parents
    assert "toy" in list_plugins("dataset") and "flaky" in list_plugins("matcher")
    import objm_toy_plugins

    assert Path(objm_toy_plugins.__file__).parent == toy_plugins / "objm_toy_plugins"
    problem = objm_toy_plugins.ToyDataset(n_way=3, n_problems=1).problem(0, 0)
    assert problem.id == "toy:00000" and len(problem.source) == len(problem.target) == 3


SUBPROCESS_CALLS = {"run_objm", "subprocess.run", "subprocess.Popen", "subprocess.check_call", "subprocess.check_output"}


def _is_slow(decorators: list[ast.expr]) -> bool:
    return any("pytest.mark.slow" in ast.unparse(d) for d in decorators)


def test_tests_that_start_subprocesses_are_marked_slow():
    unmarked = []
    for path in TEST_FILES:
        tree = ast.parse(path.read_text())
        if _marks_module_slow(tree):
            continue
        for node in tree.body:
            if isinstance(node, ast.FunctionDef) and node.name.startswith("test_") and not _is_slow(node.decorator_list):
                calls = {ast.unparse(c.func) for c in ast.walk(node) if isinstance(c, ast.Call)}
                if calls & SUBPROCESS_CALLS:
                    unmarked.append(f"{path.relative_to(TESTS)}::{node.name}")
    assert unmarked == [], "mark these @pytest.mark.slow (they start subprocesses)"
