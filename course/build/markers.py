"""Solution regions: find them in a source file, turn them into the handout's TODO, put them back.

A solution region is fenced by two whole lines, indented like the code inside it. It starts with a
prompt block, whose comment lines are what the handout shows in place of the solution; the first
prompt line says what to implement, in one line:

    # BEGIN SOLUTION
    # BEGIN PROMPT
    # TODO: <what to implement, one line>
    # <optional hints, comment lines>
    # END PROMPT
    <the reference code>
    # END SOLUTION

In the handout the region becomes its prompt lines followed, at the region's indentation, by

    raise NotImplementedError("<function>: <what to implement>")

so the handout imports, and running it stops inside the function with a message naming it.
``fill_regions`` does what a student does: it replaces each stub by code, named by the region's
TODO, so the staff's tests build submissions without copying the reference's text.

Markdown files may fence instructor-only text between the whole lines ``<!-- BEGIN INSTRUCTOR -->``
and ``<!-- END INSTRUCTOR -->``; the handout leaves it out.

A marker must be a whole line: a marker word inside other text, an unknown ``# BEGIN SOMETHING``,
a nested or an unclosed region are errors naming the file and the line (``MarkerError``).
"""

from __future__ import annotations

import ast
import json
import re
import textwrap
import threading
from collections.abc import Mapping
from dataclasses import dataclass

# CPython 3.11 keeps the recursion depth of its syntax-tree conversion per interpreter, not per
# thread: two threads in ast.parse at once can raise "SystemError: AST constructor recursion
# depth mismatch". Graders that run in threads (the batch, the tests) parse under this lock.
AST_PARSE_LOCK = threading.Lock()


def parse_python(text: str, filename: str = "<unknown>") -> ast.Module:
    """``ast.parse``, one thread at a time (``AST_PARSE_LOCK``)."""
    with AST_PARSE_LOCK:
        return ast.parse(text, filename=filename)


BEGIN_SOLUTION = "# BEGIN SOLUTION"
END_SOLUTION = "# END SOLUTION"
BEGIN_PROMPT = "# BEGIN PROMPT"
END_PROMPT = "# END PROMPT"
PYTHON_MARKERS = (BEGIN_SOLUTION, END_SOLUTION, BEGIN_PROMPT, END_PROMPT)
BEGIN_INSTRUCTOR = "<!-- BEGIN INSTRUCTOR -->"
END_INSTRUCTOR = "<!-- END INSTRUCTOR -->"
TODO_PREFIX = "# TODO:"
MAX_LINE = 100  # the repository's line length (pyproject.toml)

# A comment line that looks like a marker but is none of ours, e.g. "# BEGIN SOLUTIONS",
# "#BEGIN SOLUTION" or "# begin solution": almost surely a typo, so it stops the generator.
_MARKER_LIKE = (
    re.compile(r"^#+\s*(BEGIN|END)(\s+[A-Z][A-Z_ ]*)?$"),
    re.compile(r"^#+\s*(begin|end)\s+(solution|prompt)\b", re.IGNORECASE),
)
_MARKER_WORDS = re.compile(r"\b(BEGIN|END)\s+(SOLUTION|PROMPT|INSTRUCTOR)\b")


@dataclass(frozen=True)
class MarkerError:
    """One problem with the markers of a file; ``line`` counts from 1."""

    path: str
    line: int
    message: str

    def __str__(self) -> str:
        return f"{self.path}:{self.line}: {self.message}"


class MarkerErrors(Exception):
    """Every marker problem found, so one run of the generator reports them all."""

    def __init__(self, errors: list[MarkerError]) -> None:
        super().__init__("\n".join(str(error) for error in errors))
        self.errors = errors


@dataclass(frozen=True)
class Region:
    """One solution region of a Python file. Line indices count from 0; ``end`` is inclusive."""

    begin: int  # index of the "# BEGIN SOLUTION" line
    end: int  # index of the "# END SOLUTION" line
    indent: str
    prompt: tuple[str, ...]  # the prompt's lines, as written (with their line endings)
    todo: str  # what to implement: the first prompt line after "# TODO:"
    function: str  # the function the region is in
    newline: str  # the line ending of the BEGIN line, reused for the generated raise


def _split(text: str) -> list[str]:
    """Lines with their endings, so joining them gives ``text`` back byte for byte."""
    return text.splitlines(keepends=True)


def _content(line: str) -> str:
    return line.rstrip("\r\n")


def _newline(line: str) -> str:
    return line[len(_content(line)):] or "\n"


def _classify(stripped: str, markers: tuple[str, ...]) -> str | None:
    """The marker on this (stripped) line, or None; raises ValueError for a malformed one."""
    if stripped in markers:
        return stripped
    if any(pattern.search(stripped) for pattern in _MARKER_LIKE):
        raise ValueError(f"unknown marker {stripped!r}; the markers are: " + ", ".join(markers))
    if _MARKER_WORDS.search(stripped):
        raise ValueError(f"marker text must be a whole line of its own, found {stripped!r}")
    return None


def find_regions(text: str, path: str) -> list[Region]:
    """The solution regions of a Python source, in order; raises ``MarkerErrors``."""
    lines = _split(text)
    errors: list[MarkerError] = []
    spans: list[tuple[int, int, str, list[int]]] = []  # begin, end, indent, prompt line indices
    open_begin: int | None = None  # index of the BEGIN SOLUTION line of the open region
    indent = ""
    prompt: list[int] = []
    in_prompt = False
    prompt_done = False

    def error(index: int, message: str) -> None:
        errors.append(MarkerError(path, index + 1, message))

    for index, line in enumerate(lines):
        content = _content(line)
        stripped = content.strip()
        try:
            marker = _classify(stripped, PYTHON_MARKERS)
        except ValueError as problem:
            error(index, str(problem))
            continue
        line_indent = content[: len(content) - len(content.lstrip())]
        if in_prompt and marker is None:
            if stripped and not stripped.startswith("#"):
                error(index, "a prompt line must be a comment (start with '#')")
            prompt.append(index)
            continue
        if marker is None:
            if open_begin is not None and not prompt_done and stripped:
                error(open_begin, f"the region must start with a '{BEGIN_PROMPT}' block")
                prompt_done = True  # report it once
            continue
        if marker == BEGIN_SOLUTION:
            if open_begin is not None:
                error(index, f"nested '{BEGIN_SOLUTION}': the region opened at line "
                             f"{open_begin + 1} is not closed")
                continue
            open_begin, indent, prompt, prompt_done = index, line_indent, [], False
        elif marker == END_SOLUTION:
            if open_begin is None:
                error(index, f"'{END_SOLUTION}' without a '{BEGIN_SOLUTION}' before it")
            elif in_prompt:
                error(index, f"'{END_SOLUTION}' inside the prompt block; close it with "
                             f"'{END_PROMPT}' first")
            else:
                if line_indent != indent:
                    error(index, f"'{END_SOLUTION}' must be indented like its '{BEGIN_SOLUTION}' "
                                 f"(line {open_begin + 1})")
                if not prompt_done:
                    error(open_begin, f"the region must start with a '{BEGIN_PROMPT}' block")
                spans.append((open_begin, index, indent, prompt))
            open_begin, in_prompt = None, False
        elif marker == BEGIN_PROMPT:
            if open_begin is None:
                error(index, f"'{BEGIN_PROMPT}' outside a solution region")
            elif prompt_done or index != open_begin + 1:
                error(index, f"'{BEGIN_PROMPT}' must be the line right after '{BEGIN_SOLUTION}'")
                prompt_done = True
            else:
                in_prompt = True
        else:  # END_PROMPT
            if not in_prompt:
                error(index, f"'{END_PROMPT}' without a '{BEGIN_PROMPT}' before it")
            else:
                in_prompt, prompt_done = False, True
    if open_begin is not None:
        error(open_begin, f"'{BEGIN_SOLUTION}' is never closed by '{END_SOLUTION}'")
    if errors:
        raise MarkerErrors(errors)
    if not spans:
        return []

    functions = _functions(text, path)
    regions = []
    for begin, end, region_indent, prompt_lines in spans:
        prompt_text = tuple(lines[i] for i in prompt_lines)
        first = prompt_text[0].strip() if prompt_text else ""
        if not first.startswith(TODO_PREFIX) or not first[len(TODO_PREFIX):].strip():
            errors.append(MarkerError(path, begin + 3, f"the prompt's first line must be "
                                                       f"'{TODO_PREFIX} <what to implement>'"))
            continue
        function = _enclosing_function(functions, begin + 1)
        if function is None:
            errors.append(MarkerError(path, begin + 1, "a solution region must be inside a "
                                                       "function, so the handout still imports"))
            continue
        regions.append(Region(begin, end, region_indent, prompt_text,
                              first[len(TODO_PREFIX):].strip(), function, _newline(lines[begin])))
    if errors:
        raise MarkerErrors(errors)
    return regions


def _functions(text: str, path: str) -> list[tuple[int, int, str]]:
    """(first line, last line, name) of every function, 1-based, from the source's syntax tree."""
    try:
        tree = parse_python(text, path)
    except SyntaxError as problem:
        raise MarkerErrors([MarkerError(path, problem.lineno or 1,
                                        f"not valid Python: {problem.msg}")]) from None
    return [
        (node.lineno, node.end_lineno or node.lineno, node.name)
        for node in ast.walk(tree)
        if isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef)
    ]


def _enclosing_function(functions: list[tuple[int, int, str]], line: int) -> str | None:
    inside = [(first, name) for first, last, name in functions if first < line <= last]
    return max(inside)[1] if inside else None


def stub(region: Region) -> str:
    """The handout's text for a region: its prompt, then the raise."""
    message = json.dumps(f"{region.function}: {region.todo}")  # a valid Python string literal
    raise_line = f"{region.indent}raise NotImplementedError({message})"
    if len(raise_line) > MAX_LINE:
        nl = region.newline
        raise_line = (f"{region.indent}raise NotImplementedError({nl}"
                      f"{region.indent}    {message}{nl}{region.indent})")
    return "".join(region.prompt) + raise_line + region.newline


def make_starter(text: str, path: str) -> str:
    """The handout version of a Python source: every solution region replaced by its stub."""
    lines = _split(text)
    regions = find_regions(text, path)
    pieces = []
    position = 0
    for region in regions:
        pieces.extend(lines[position:region.begin])
        pieces.append(stub(region))
        position = region.end + 1
    pieces.extend(lines[position:])
    starter = "".join(pieces)
    try:
        compile(starter, path, "exec")
    except SyntaxError as problem:
        raise MarkerErrors([MarkerError(path, problem.lineno or 1,
                                        f"the handout version is not valid Python: "
                                        f"{problem.msg}")]) from None
    return starter


def restore_regions(starter: str, source: str, path: str) -> str:
    """The inverse of ``make_starter``: put the regions of ``source`` back into ``starter``.

    ``restore_regions(make_starter(source), source) == source`` byte for byte, which shows the
    generator changed nothing outside the regions.
    """
    source_lines = _split(source)
    pieces = []
    position = 0
    for region in find_regions(source, path):
        text = stub(region)
        found = starter.find(text, position)
        if found < 0 or (found > 0 and starter[found - 1] not in "\r\n"):
            raise ValueError(f"{path}: the stub of the region at line {region.begin + 1} "
                             "is not in the starter")
        pieces.append(starter[position:found])
        pieces.append("".join(source_lines[region.begin:region.end + 1]))
        position = found + len(text)
    pieces.append(starter[position:])
    return "".join(pieces)


def region_code(text: str, region: Region) -> str:
    """The reference code of ``region`` (a region of ``text``), without the region's indentation:
    the lines between its ``# END PROMPT`` and its ``# END SOLUTION``."""
    lines = _split(text)
    first = region.begin + len(region.prompt) + 3  # after BEGIN SOLUTION, BEGIN PROMPT, END PROMPT
    return textwrap.dedent("".join(lines[first:region.end]))


def _indented(code: str, indent: str, newline: str) -> str:
    lines = textwrap.dedent(code).splitlines()
    return "".join((indent + line if line.strip() else "") + newline for line in lines)


def fill_regions(sources: Mapping[str, str], fills: Mapping[str, str]) -> dict[str, str]:
    """What a student who wrote ``fills`` hands in: each file's starter, every stub replaced.

    ``sources`` maps a path to a source with solution regions; ``fills`` maps a region's TODO
    (``Region.todo``) to the code a student wrote there, indented or not (it is re-indented to
    the region). A region that ``fills`` does not name gets its own reference code. The prompt's
    comments stay, as they do when a student writes under them. Raises ``ValueError`` for a TODO
    that names no region, or one that two regions share.
    """
    regions = {path: find_regions(text, path) for path, text in sources.items()}
    todos = [region.todo for found in regions.values() for region in found]
    shared = sorted({todo for todo in todos if todos.count(todo) > 1})
    if shared:
        raise ValueError(f"two solution regions share the TODO {shared[0]!r}")
    unknown = sorted(set(fills) - set(todos))
    if unknown:
        raise ValueError(f"no solution region has the TODO {unknown[0]!r}; the TODOs are: "
                         + "; ".join(repr(todo) for todo in todos))
    filled = {}
    for path, text in sources.items():
        lines = _split(text)
        pieces = []
        position = 0
        for region in regions[path]:
            code = fills.get(region.todo, region_code(text, region))
            pieces.extend(lines[position:region.begin])
            pieces.extend(region.prompt)
            pieces.append(_indented(code, region.indent, region.newline))
            position = region.end + 1
        pieces.extend(lines[position:])
        filled[path] = "".join(pieces)
    return filled


def strip_instructor_text(text: str, path: str) -> str:
    """A Markdown file without its instructor-only blocks; raises ``MarkerErrors``."""
    markers = (BEGIN_INSTRUCTOR, END_INSTRUCTOR)
    kept: list[str] = []
    errors: list[MarkerError] = []
    open_line: int | None = None
    for index, line in enumerate(_split(text)):
        stripped = _content(line).strip()
        if stripped in markers:
            if (stripped == BEGIN_INSTRUCTOR) == (open_line is not None):
                what = "nested" if open_line is not None else "unmatched"
                errors.append(MarkerError(path, index + 1, f"{what} {stripped!r}"))
            open_line = index if stripped == BEGIN_INSTRUCTOR else None
            continue
        if "BEGIN INSTRUCTOR" in stripped or "END INSTRUCTOR" in stripped:
            errors.append(MarkerError(path, index + 1, "instructor marker must be a whole line: "
                                                       + ", ".join(markers)))
        if open_line is None:
            kept.append(line)
    if open_line is not None:
        errors.append(MarkerError(path, open_line + 1, f"{BEGIN_INSTRUCTOR!r} is never closed"))
    if errors:
        raise MarkerErrors(errors)
    return "".join(kept)


def handout_text(text: str, path: str) -> str:
    """What the handout holds for a text file of the repository (Python or Markdown)."""
    if path.endswith(".py"):
        return make_starter(text, path)
    if path.endswith(".md"):
        return strip_instructor_text(text, path)
    return text
