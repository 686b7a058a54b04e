"""What a fresh machine needs is what pyproject.toml declares: every package the tests import
is in the core dependencies or the [test] extra, and CI installs exactly that (a venv without
the system's site-packages) before running the README's test command."""

from __future__ import annotations

import ast
import importlib.metadata
import re
import sys
import tomllib

from conftest import REPO


def _name(requirement: str) -> tuple[str, set[str]]:
    """'dask[distributed]>=2023.1' -> ('dask', {'distributed'}), names normalised."""
    match = re.match(r"\s*([A-Za-z0-9_.-]+)\s*(?:\[([^\]]*)\])?", requirement)
    normal = lambda text: re.sub(r"[-_.]+", "-", text).lower()      # noqa: E731 (PEP 503)
    extras = {normal(e) for e in (match.group(2) or "").split(",") if e.strip()}
    return normal(match.group(1)), extras


def _declared(*extras: str) -> set[str]:
    project = tomllib.loads((REPO / "pyproject.toml").read_text())["project"]
    requirements = list(project["dependencies"])
    for extra in extras:
        requirements += project["optional-dependencies"][extra]
    names = set()
    for requirement in requirements:
        name, with_extras = _name(requirement)
        names |= {name} | with_extras     # dask[distributed] brings the distributed package
    return names


def _imported_modules(paths) -> set[str]:
    modules = set()
    for path in paths:
        for node in ast.walk(ast.parse(path.read_text(), str(path))):
            if isinstance(node, ast.Import):
                modules |= {alias.name.split(".")[0] for alias in node.names}
            elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
                modules.add(node.module.split(".")[0])
            elif (isinstance(node, ast.Call) and getattr(node.func, "attr", None) == "importorskip"
                  and node.args and isinstance(node.args[0], ast.Constant)):
                modules.add(str(node.args[0].value).split(".")[0])
    return modules


# Modules whose distribution the metadata does not name: `pin` installs pinocchio through cmeel
# into a prefix of its own.
DISTRIBUTION_OF = {"pinocchio": "pin"}


def test_every_package_the_tests_import_is_declared_for_test():
    tests = sorted((REPO / "tests").glob("*.py"))
    local = ({"medportd", "conftest"} | {path.stem for path in tests} |
             {path.stem for path in (REPO / "benchmarks").glob("*.py")})
    third_party = {m for m in _imported_modules(tests)
                   if m not in sys.stdlib_module_names and m not in local}
    distributions = importlib.metadata.packages_distributions()
    declared = _declared("test")
    missing = {}
    for module in sorted(third_party):
        names = {_name(d)[0] for d in distributions.get(module, [DISTRIBUTION_OF.get(module,
                                                                                   module)])}
        if not names & declared:
            missing[module] = sorted(names)
    assert not missing, f"imported by tests/, not in pyproject's dependencies or [test]: {missing}"


def test_plot_and_cluster_extras_are_in_test():
    assert _declared("plot") <= _declared("test")        # the tests draw the plots
    assert _declared("cluster") <= _declared("test")     # and run a Dask LocalCluster


def test_ci_installs_only_what_is_declared_and_runs_the_readme_test_command():
    ci = (REPO / ".ci" / "run").read_text()
    readme = (REPO / "README.md").read_text()
    assert "pip install '.[test]' && python -m pytest" in readme
    assert "--system-site-packages" not in ci
    assert "python3 -m venv " in ci
    assert "pip install --quiet '.[test]'" in ci and "\npython -m pytest || status=$?" in ci
    assert 'if [ "$status" = 5 ]' in ci                  # no tests collected is a failure
