"""What a submitted file changes outside its solution regions, by comparing syntax trees.

The handout's starter and the submitted file are parsed; formatting, comments and docstrings do
not count. Each top-level statement of the starter is matched to the submission's (functions and
classes by name, other statements by their syntax tree), and a matched function or class must be
the same tree, except that each region's stub, ``raise NotImplementedError("...")``, stands for
any statements (the student's solution). The result lists every top-level statement that was
changed, removed or added, with its lines in the submission.

Additions of functions, classes, imports and module-level names (``_RNG = np.random.default_rng()``)
are helpers a solution may use; changed or removed given statements, other added statements (a
call, an assignment to an attribute: they change what runs at import) and anything that rebinds a
given name are *changes to given code*: the grader runs the handout's given code instead, and the
instructor may want to look.
"""

from __future__ import annotations

import ast
import difflib
from dataclasses import dataclass

from course.build.markers import parse_python

DEFINITIONS = (ast.FunctionDef, ast.AsyncFunctionDef, ast.ClassDef)
BLOCKS = ("body", "orelse", "finalbody", "handlers", "cases")  # fields holding statement lists


@dataclass(frozen=True)
class Change:
    kind: str  # "changed", "removed" or "added"
    what: str  # e.g. "train()", "class HERType", "import bit_flip_env"
    lines: tuple[int, int] | None  # first and last line in the submission; None when removed
    given: bool  # True when it changes given code (not a helper added for the solution)

    def __str__(self) -> str:
        where = ""
        if self.lines:
            first, last = self.lines
            where = f" (line {first})" if first == last else f" (lines {first}-{last})"
        return f"{self.what} {self.kind}{where}"


def _strip_docstrings(tree: ast.AST) -> None:
    for node in ast.walk(tree):
        if isinstance(node, ast.Module | ast.FunctionDef | ast.AsyncFunctionDef | ast.ClassDef):
            body = node.body
            if body and isinstance(body[0], ast.Expr) and isinstance(body[0].value, ast.Constant) \
                    and isinstance(body[0].value.value, str):
                node.body = body[1:]


def _is_stub(node: ast.AST) -> bool:
    """A region's stub in the starter: ``raise NotImplementedError("<function>: <todo>")``."""
    return (isinstance(node, ast.Raise) and isinstance(node.exc, ast.Call)
            and isinstance(node.exc.func, ast.Name) and node.exc.func.id == "NotImplementedError")


def _match_block(given: list[ast.AST], submitted: list[ast.AST]) -> bool:
    """Do the statements match, each stub of ``given`` standing for any run of statements?"""
    if not given:
        return not submitted
    if _is_stub(given[0]):
        return any(_match_block(given[1:], submitted[k:]) for k in range(len(submitted) + 1))
    return bool(submitted) and _same(given[0], submitted[0]) \
        and _match_block(given[1:], submitted[1:])


def _same(given: ast.AST, submitted: ast.AST) -> bool:
    if type(given) is not type(submitted):
        return False
    for name, value in ast.iter_fields(given):
        other = getattr(submitted, name, None)
        if name in BLOCKS and isinstance(value, list):
            if not isinstance(other, list) or not _match_block(value, other):
                return False
        elif isinstance(value, list):
            if not isinstance(other, list) or len(value) != len(other) or not all(
                    _same(a, b) if isinstance(a, ast.AST) else a == b
                    for a, b in zip(value, other, strict=True)):
                return False
        elif isinstance(value, ast.AST):
            if not isinstance(other, ast.AST) or not _same(value, other):
                return False
        elif value != other:
            return False
    return True


def _key(node: ast.stmt) -> str:
    if isinstance(node, DEFINITIONS):
        return f"{type(node).__name__}:{node.name}"
    return ast.dump(node)


def _what(node: ast.stmt) -> str:
    if isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef):
        return f"{node.name}()"
    if isinstance(node, ast.ClassDef):
        return f"class {node.name}"
    text = ast.unparse(node).splitlines()[0]
    text = text if len(text) <= 60 else text[:57] + "..."
    # A bare call reads like a function's name: say it is one that runs at import.
    return f"the call {text}" if isinstance(node, ast.Expr) else text


def _lines(node: ast.stmt) -> tuple[int, int]:
    first = min([node.lineno, *(d.lineno for d in getattr(node, "decorator_list", []))])
    return first, node.end_lineno or node.lineno


def _bound_names(node: ast.stmt) -> set[str] | None:
    """The names a top-level statement binds, or None if it does anything else (a call, an
    assignment to an attribute or an item, a loop...)."""
    if isinstance(node, DEFINITIONS):
        return {node.name}
    if isinstance(node, ast.Import | ast.ImportFrom):
        return {(alias.asname or alias.name).split(".")[0] for alias in node.names}
    targets = node.targets if isinstance(node, ast.Assign) else \
        [node.target] if isinstance(node, ast.AnnAssign) else None
    if targets is None:
        return None
    names: set[str] = set()
    for target in targets:
        for part in (target.elts if isinstance(target, ast.Tuple | ast.List) else [target]):
            if not isinstance(part, ast.Name):
                return None
            names.add(part.id)
    return names


def changes_outside_regions(starter: str, submitted: str) -> list[Change] | None:
    """Every top-level statement that differs from the starter outside its solution regions, or
    None when the submission is not valid Python."""
    try:
        given_tree, submitted_tree = parse_python(starter), parse_python(submitted)
    except (SyntaxError, ValueError):
        return None
    _strip_docstrings(given_tree)
    _strip_docstrings(submitted_tree)
    given, ours = given_tree.body, submitted_tree.body
    given_names = set().union(*(_bound_names(node) or set() for node in given))
    found: list[Change] = []
    matcher = difflib.SequenceMatcher(None, [_key(n) for n in given], [_key(n) for n in ours],
                                      autojunk=False)
    for tag, g1, g2, s1, s2 in matcher.get_opcodes():
        if tag == "equal":
            for node, other in zip(given[g1:g2], ours[s1:s2], strict=True):
                if isinstance(node, DEFINITIONS) and not _same(node, other):
                    found.append(Change("changed", _what(other), _lines(other), True))
            continue
        by_key = {_key(n): n for n in ours[s1:s2]}
        for node in given[g1:g2]:
            other = by_key.pop(_key(node), None) if isinstance(node, DEFINITIONS) else None
            if other is None:
                found.append(Change("removed", _what(node), None, True))
            elif not _same(node, other):
                found.append(Change("changed", _what(other), _lines(other), True))
        for node in ours[s1:s2]:
            if node in by_key.values():
                names = _bound_names(node)
                # An import is a helper even of a name the starter imports too (the same module
                # again); anything else must bind new names only.
                helper = isinstance(node, ast.Import | ast.ImportFrom) or (
                    names is not None and not names & given_names)
                found.append(Change("added", _what(node), _lines(node), not helper))
    found.sort(key=lambda change: change.lines or (0, 0))
    return found


def given_code_changes(changes: list[Change] | None) -> list[Change]:
    return [change for change in changes or [] if change.given]


def unified_diff(starter: str, submitted: bytes, name: str) -> str:
    """The whole unified diff of a submitted file against the handout's starter, every line
    ending in a newline (undecodable bytes replaced)."""
    lines = difflib.unified_diff(starter.splitlines(keepends=True),
                                 submitted.decode("utf-8", errors="replace")
                                 .splitlines(keepends=True),
                                 f"handout/{name}", f"submission/{name}")
    return "".join(line if line.endswith("\n") else line + "\n" for line in lines)
