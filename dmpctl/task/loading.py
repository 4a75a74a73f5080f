"""Read a task file and report every mistake as ``file:line: key.path: what is wrong``.

PyYAML's composer keeps each node's position; we validate the constructed data with pydantic and
walk each error's ``loc`` down the node tree to find its line. PyYAML accepts duplicate keys
(the last one wins), which hides typos: we refuse them.
"""

from __future__ import annotations

import difflib
import types
import typing
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import yaml
from pydantic import BaseModel, ValidationError

from dmpctl.errors import DmpctlError
from dmpctl.task.schema import SIDES, Task, TaskConsistencyError

Loc = tuple[str | int, ...]
MAX_REPORTED = 12
_STR_TAG = "tag:yaml.org,2002:str"


@dataclass
class TaskFile:
    """A validated task and where it came from (paths next to it are relative to it)."""

    path: Path
    task: Task
    root: yaml.Node

    @property
    def directory(self) -> Path:
        """Where recordings and primitives of this task live: ``<task dir>/<task name>/``."""
        return self.path.parent / self.task.name

    def recording_path(self, arm: str, step: str) -> Path:
        return self.directory / "recordings" / f"{arm}-{step}.npz"

    def scene_model_path(self) -> Path | None:
        """The task's MuJoCo scene, or None for the Darias scene that dmpctl ships."""
        model = self.task.scene.model
        return None if model is None else (self.path.parent / model).resolve()

    def line_of(self, loc: Loc) -> int:
        """The line (1-based) of a key path, so later stages can point at the task file too."""
        return _locate(self.root, loc)[0]

    def where(self, loc: Loc) -> str:
        """``path:line: key.path`` for messages about a key of this file."""
        return f"{self.path}:{self.line_of(loc)}: {format_loc(loc)}"


def load_task(path: str | Path) -> TaskFile:
    """Parse and validate a task file; any mistake raises a :class:`DmpctlError` naming its line."""
    path = Path(path)
    root = _compose(path)
    data = _construct(root, path)
    try:
        task = Task.model_validate(data)
    except ValidationError as error:
        problems = list(dict.fromkeys(_problem(e) for e in error.errors(include_url=False)))
        raise DmpctlError(_report(path, root, problems)) from None
    except TaskConsistencyError as error:
        raise DmpctlError(_report(path, root, error.problems)) from None
    task_file = TaskFile(path=path, task=task, root=root)
    model = task_file.scene_model_path()
    if model is not None and not model.is_file():
        raise DmpctlError(f"{task_file.where(('scene', 'model'))}: no such scene file {str(model)!r}")
    return task_file


def format_loc(loc: Loc) -> str:
    """``('arms', 'left', 2, 'goal')`` -> ``arms.left[2].goal``."""
    text = ""
    for part in loc:
        if isinstance(part, int):
            text += f"[{part}]"
        elif part != "[key]":
            text += f".{part}" if text else str(part)
    return text or "(top level)"


# --------------------------------------------------------------------------------------------
# YAML


def _compose(path: Path) -> yaml.Node:
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise DmpctlError(f"{path}: no such task file") from None
    except IsADirectoryError:
        raise DmpctlError(f"{path}: is a directory, not a task file") from None
    except UnicodeDecodeError as error:
        raise DmpctlError(f"{path}: not a text file (UTF-8): {error.reason} at byte {error.start}") from None
    except OSError as error:
        raise DmpctlError(f"{path}: cannot read: {error.strerror}") from None
    try:
        root = yaml.compose(text, Loader=yaml.SafeLoader)
    except yaml.MarkedYAMLError as error:
        mark = error.problem_mark or error.context_mark
        line = f"{mark.line + 1}:" if mark is not None else ""
        detail = error.problem or "malformed YAML"
        if error.context and error.context_mark is not None:
            detail += f" ({error.context} at line {error.context_mark.line + 1})"
        raise DmpctlError(f"{path}:{line} YAML syntax error: {detail}") from None
    except yaml.YAMLError as error:
        raise DmpctlError(f"{path}: YAML error: {error}") from None
    if root is None:
        raise DmpctlError(f"{path}:1: the file is empty (expected a task: version, name, scene, arms)")
    if not isinstance(root, yaml.MappingNode):
        raise DmpctlError(f"{path}:{root.start_mark.line + 1}: expected a mapping of keys (version, name, scene, arms) at the top")
    problems = _key_problems(root, ())
    if problems:
        raise DmpctlError(_report(path, root, problems))
    return root


def _key_problems(node: yaml.Node, loc: Loc, seen: set[int] | None = None) -> list[tuple[Loc, str]]:
    """Duplicate keys and keys that YAML does not read as text (``on:``, ``1:``), recursively."""
    seen = set() if seen is None else seen
    if id(node) in seen:  # aliases share nodes
        return []
    seen.add(id(node))
    problems: list[tuple[Loc, str]] = []
    if isinstance(node, yaml.MappingNode):
        first_line: dict[str, int] = {}
        for key, value in node.value:
            if key.tag == "tag:yaml.org,2002:merge":
                continue
            if not isinstance(key, yaml.ScalarNode) or key.tag != _STR_TAG:
                kind = key.tag.rsplit(":", 1)[-1] if isinstance(key, yaml.ScalarNode) else "complex key"
                problems.append(
                    (loc + (_KeyLine(key.start_mark.line + 1),), f"key {getattr(key, 'value', '?')!r} is read by YAML as a {kind}: quote it or rename it")
                )
                continue
            if key.value in first_line:
                problems.append(
                    (loc + (_KeyLine(key.start_mark.line + 1), key.value), f"duplicate key {key.value!r} (first given at line {first_line[key.value]})")
                )
            else:
                first_line[key.value] = key.start_mark.line + 1
            problems += _key_problems(value, loc + (key.value,), seen)
    elif isinstance(node, yaml.SequenceNode):
        for i, item in enumerate(node.value):
            problems += _key_problems(item, loc + (i,), seen)
    return problems


class _KeyLine(int):
    """A known line in a loc (for problems found on the node tree itself); not shown in paths."""


def _construct(root: yaml.Node, path: Path) -> Any:
    loader = yaml.SafeLoader("")
    try:
        return loader.construct_document(root)
    except yaml.MarkedYAMLError as error:
        mark = error.problem_mark or error.context_mark
        line = f"{mark.line + 1}:" if mark is not None else ""
        raise DmpctlError(f"{path}:{line} YAML error: {error.problem}") from None
    finally:
        loader.dispose()


def _locate(root: yaml.Node, loc: Loc) -> tuple[int, int]:
    """(line, how many loc parts were found) of the deepest node a loc reaches."""
    node, line, found = root, root.start_mark.line + 1, 0
    for part in loc:
        if isinstance(part, _KeyLine):
            return int(part), found
        if part == "[key]":  # pydantic's marker for an error in a mapping's key: line stays the key's
            found += 1
            continue
        if isinstance(node, yaml.MappingNode) and isinstance(part, str):
            pair = _find_key(node, part)
            if pair is None:
                return line, found
            key, node = pair
            line = key.start_mark.line + 1
        elif isinstance(node, yaml.SequenceNode) and isinstance(part, int) and 0 <= part < len(node.value):
            node = node.value[part]
            line = node.start_mark.line + 1
        else:
            return line, found
        found += 1
    return line, found


def _find_key(node: yaml.MappingNode, name: str) -> tuple[yaml.Node, yaml.Node] | None:
    found = None
    for key, value in node.value:
        if key.tag == "tag:yaml.org,2002:merge":
            merged = value.value if isinstance(value, yaml.SequenceNode) else [value]
            for mapping in merged:
                if isinstance(mapping, yaml.MappingNode) and found is None:
                    found = _find_key(mapping, name)
        elif isinstance(key, yaml.ScalarNode) and key.value == name:
            found = (key, value)  # explicit keys win over merged ones
    return found


# --------------------------------------------------------------------------------------------
# Messages


def _report(path: Path, root: yaml.Node, problems: list[tuple[Loc, str]]) -> str:
    """One line per problem, sorted by line: ``path:line: key.path: message``."""
    lines = []
    for loc, message in problems:
        line, _ = _locate(root, loc)
        shown = tuple(p for p in loc if not isinstance(p, _KeyLine))
        lines.append((line, f"{path}:{line}: {format_loc(shown)}: {message}"))
    lines.sort(key=lambda item: item[0])
    text = [entry for _, entry in lines[:MAX_REPORTED]]
    if len(lines) > MAX_REPORTED:
        text.append(f"... and {len(lines) - MAX_REPORTED} more problems")
    return "\n".join(text)


def _problem(error: dict) -> tuple[Loc, str]:
    """(where, what) of a pydantic error; a missing key is reported at its parent, which exists."""
    loc = tuple(error["loc"])
    if error["type"] == "missing" and isinstance(loc[-1], int):  # a fixed-length list that is too short
        annotation = _annotation_at(loc[:-1])
        size = len(typing.get_args(annotation)) if typing.get_origin(annotation) is tuple else "more"
        return loc[:-1], f"expected {size} numbers, got {loc[-1]}"
    if error["type"] == "missing":
        return loc[:-1], f"missing required key {loc[-1]!r}"
    return loc, _describe(error)


def _describe(error: dict) -> str:
    """A pydantic error in words a user of a task file understands."""
    kind, ctx, value, loc = error["type"], error.get("ctx") or {}, error.get("input"), tuple(error["loc"])
    got = _got(value)
    if kind == "extra_forbidden":
        expected = _fields_at(loc[:-1])
        close = difflib.get_close_matches(str(loc[-1]), expected, n=1)
        hint = f"; did you mean {close[0]!r}?" if close else ""
        listing = f" (expected: {', '.join(expected)})" if expected else ""
        return f"unknown key {loc[-1]!r}{listing}{hint}"
    if kind == "literal_error":
        return f"expected {ctx.get('expected')}, got {got}"
    if kind in ("float_type", "float_parsing"):
        return f"expected a number, got {got}{_bool_hint(value)}"
    if kind in ("int_type", "int_parsing", "int_from_float"):
        return f"expected a whole number, got {got}{_bool_hint(value)}"
    if kind == "string_type":
        return f"expected text, got {got}{_bool_hint(value)}"
    if kind in ("bool_type", "bool_parsing"):
        return f"expected true or false, got {got}"
    if kind in ("list_type", "tuple_type"):
        return f"expected a list [..], got {got}"
    if kind in ("dict_type", "model_type", "model_attributes_type"):
        return f"expected a mapping (key: value), got {got}"
    if kind in ("too_short", "too_long"):
        if "field_type" in ctx and ctx["field_type"] == "Tuple":
            return f"expected {ctx.get('max_length', ctx.get('min_length'))} numbers, got {ctx.get('actual_length')}"
        return f"expected at least {ctx.get('min_length')} item(s), got {ctx.get('actual_length')}" if kind == "too_short" else (
            f"expected at most {ctx.get('max_length')} item(s), got {ctx.get('actual_length')}"
        )
    if kind == "string_pattern_mismatch":
        return f"expected a lower-case name (letters, digits, _; starting with a letter), got {got}"
    if kind == "string_too_long":
        return f"too long (at most {ctx.get('max_length')} characters)"
    if kind == "finite_number":
        return "must be a finite number"
    bounds = {"greater_than": ">", "greater_than_equal": ">=", "less_than": "<", "less_than_equal": "<="}
    if kind in bounds:
        limit = next(iter(ctx.values()))
        return f"must be {bounds[kind]} {limit}, got {got}"
    if kind in ("value_error", "assertion_error"):
        return str(ctx.get("error", error["msg"]))
    message = error["msg"]
    return message[:1].lower() + message[1:]


def _got(value: Any) -> str:
    if isinstance(value, dict):
        return "a mapping"
    if isinstance(value, list):
        return "a list"
    if value is None:
        return "nothing (empty value)"
    text = repr(value)
    return text if len(text) <= 40 else text[:37] + "..."


def _bool_hint(value: Any) -> str:
    return " (YAML reads yes/no/on/off/true/false as booleans: quote it)" if isinstance(value, bool) else ""


def _annotation_at(loc: Loc) -> Any:
    """The type the task schema expects at a loc (None if the loc leaves the schema)."""
    annotation: Any = Task
    for part in loc:
        annotation = _unwrap(annotation)
        if isinstance(annotation, type) and issubclass(annotation, BaseModel):
            field = annotation.model_fields.get(str(part))
            if field is None:
                return None
            annotation = field.annotation
        elif typing.get_origin(annotation) in (list, tuple) and isinstance(part, int):
            annotation = typing.get_args(annotation)[0]
        elif typing.get_origin(annotation) is dict:
            annotation = typing.get_args(annotation)[1]
        else:
            return None
    return _unwrap(annotation)


def _fields_at(loc: Loc) -> list[str]:
    """The keys allowed at a loc (for 'did you mean')."""
    annotation = _annotation_at(loc)
    if isinstance(annotation, type) and issubclass(annotation, BaseModel):
        return list(annotation.model_fields)
    return []


def _unwrap(annotation: Any) -> Any:
    """``Optional[X]`` / ``Annotated[X, ...]`` -> ``X``."""
    while True:
        origin = typing.get_origin(annotation)
        if origin is typing.Annotated:
            annotation = typing.get_args(annotation)[0]
        elif origin in (typing.Union, types.UnionType):
            members = [a for a in typing.get_args(annotation) if a is not type(None)]
            if len(members) != 1:
                return annotation
            annotation = members[0]
        else:
            return annotation


def summary(task_file: TaskFile) -> str:
    """A few lines saying what the task does: arms, steps, waits."""
    task = task_file.task
    lines = [f"{task_file.path}: task {task.name!r} is valid ({len(task.scene.objects)} tracked objects: {', '.join(task.scene.objects)})"]
    for side in SIDES:
        steps = task.steps(side)
        lines.append(f"  {side} arm, {len(steps)} step(s):")
        for step in steps:
            timing = f"{step.duration:g} s" if step.duration is not None else f"speed {step.speed:g}x"
            path = " (path too)" if step.goal.path == "frame" and step.goal.frame != "world" else ""
            extras = [f"goal in {step.goal.frame}{path}", timing]
            if step.repeat > 1:
                extras.append(f"repeat {step.repeat}")
            if step.wait_for:
                other = SIDES[1 - SIDES.index(side)]
                extras.append("waits for " + ", ".join(f"{other}.{name}" for name in step.wait_for))
            extras.append(f"taught {step.teach.duration:g} s by script" if step.teach else "no script: teach in the viewer")
            lines.append(f"    {step.name}: {'; '.join(extras)}")
    return "\n".join(lines)
