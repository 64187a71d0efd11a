"""Course tooling: the sub-packages' layering. Grading one submission (course/grade/, and
course/sandbox/ where its code runs) loads nothing of a term's tools, the staff pages, the
measurements or the release; those import grading, never the other way round. And the limits a
child keeps itself, in files that import nothing of course/, equal their one home's."""

import ast
import os
import subprocess
import sys
from pathlib import Path

from course.sandbox import limits

REPO = Path(__file__).resolve().parents[2]
GRADING_PACKAGES = ("course/grade", "course/sandbox")
# What grading must not load when it imports: only a branch of the command line that is not
# grading one submission (--batch, --list) may import one, inside its function.
NOT_GRADING = ("course.term", "course.docs", "course.measure", "course.build.release")


def _module_level_imports(path: Path, package: str) -> list[tuple[int, str]]:
    """(line, module) of every import run when ``path`` (a module of ``package``) is imported:
    at its top, in a class body, under an ``if`` or ``try``; not inside a function, which runs
    only when called."""
    found = []
    pending = list(ast.parse(path.read_text(encoding="utf-8"), str(path)).body)
    while pending:
        node = pending.pop()
        if isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef | ast.Lambda):
            continue
        if isinstance(node, ast.Import):
            found.extend((node.lineno, alias.name) for alias in node.names)
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                parent = package.rsplit(".", node.level - 1)[0] if node.level > 1 else package
                base = f"{parent}.{base}" if base else parent
            # ``from course import term`` imports course.term as much as ``import course.term``
            found.extend((node.lineno, f"{base}.{alias.name}") for alias in node.names)
        else:
            pending.extend(ast.iter_child_nodes(node))
    return found


def _is_under(module: str, package: str) -> bool:
    return module == package or module.startswith(package + ".")


def test_grading_and_the_sandbox_import_no_term_docs_measure_or_release_module_at_their_top():
    offending = [f"{path.relative_to(REPO)}:{line}: {module}"
                 for folder in GRADING_PACKAGES for path in sorted((REPO / folder).rglob("*.py"))
                 for line, module in _module_level_imports(
                     path, ".".join(path.relative_to(REPO).parent.parts))
                 if any(_is_under(module, package) for package in NOT_GRADING)]
    assert offending == []


def test_the_layering_check_sees_imports_at_the_top_and_not_in_a_function(tmp_path):
    path = tmp_path / "module.py"
    path.write_text("import os\n"
                    "from . import term\n"
                    "try:\n    from course.docs import listing\nexcept ImportError:\n    pass\n"
                    "class A:\n    import course.measure\n"
                    "def f():\n    from course.build import release\n", encoding="utf-8")
    assert sorted(module for _, module in _module_level_imports(path, "course")) == \
        ["course.docs.listing", "course.measure", "course.term", "os"]


def test_importing_the_grader_loads_nothing_of_a_terms_tools():
    """In a fresh interpreter, as Gradescope's run starts: import the grader, grade nothing."""
    code = ("import sys\n"
            "import course.grade.grade\n"
            f"packages = {NOT_GRADING!r}\n"
            "print(sorted(name for name in sys.modules\n"
            "             if any(name == p or name.startswith(p + '.') for p in packages)))\n")
    done = subprocess.run([sys.executable, "-c", code], cwd=REPO, capture_output=True,
                          text=True, timeout=120, env={**os.environ, "PYTHONPATH": str(REPO)})
    assert done.returncode == 0, done.stderr
    assert done.stdout.strip() == "[]"


def _constants(path: Path) -> dict[str, object]:
    """The module-level ``NAME = literal`` assignments of ``path``, read without importing it
    (launcher.py and probe.py run in the child, by path)."""
    found = {}
    for node in ast.parse(path.read_text(encoding="utf-8"), str(path)).body:
        if isinstance(node, ast.Assign) and len(node.targets) == 1 and \
                isinstance(node.targets[0], ast.Name):
            try:
                found[node.targets[0].id] = ast.literal_eval(node.value)
            except ValueError:
                pass
    return found


def test_the_limits_the_child_keeps_itself_are_those_of_the_one_home():
    for name, expected in limits.CHILD_OWN_LIMITS.items():
        constants = _constants(REPO / name)
        assert {key: constants.get(key) for key in expected} == expected, name
