"""Read a task file and report every mistake as ``file:line: key.path: what is wrong``.

PyYAML's composer keeps each node's position; we validate the constructed data with pydantic and
walk each error's ``loc`` down the node tree to find its line. PyYAML accepts duplicate keys
(the last one wins), which hides typos: we refuse them.

What is not a task file fails early with one line naming it: a directory, a FIFO, a device or a
file over :data:`~dmpctl.fileio.MAX_TASK_FILE_BYTES` is not read; YAML nested deeper than
:data:`MAX_NESTING` (PyYAML composes recursively) or whose aliases expand to more than
:data:`MAX_VALUES` values is refused before it is constructed. Then the scene is compiled with
MuJoCo (imported only then) and every name the task file uses is looked up in it
(:meth:`TaskFile.scene_model`): a task that validates is one that ``run`` can load.
"""

from __future__ import annotations

import difflib
import os
import re
import types
import typing
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import yaml
from pydantic import BaseModel, ValidationError

from dmpctl.errors import DataFileError, TaskFileError
from dmpctl.fileio import MAX_SCENE_FILE_BYTES, MAX_TASK_FILE_BYTES, read_bytes, regular_file
from dmpctl.robot.contract import CONTROL_PERIOD, SIDES
from dmpctl.robot.files import DEFAULT_SCENE_XML
from dmpctl.task import consistency
from dmpctl.task.paths import TaskPaths
from dmpctl.task.schema import Task, TaskConsistencyError

if TYPE_CHECKING:
    import mujoco

Loc = tuple[str | int, ...]
MAX_REPORTED = 12
MAX_DESCRIBED = 200
#: Deepest nesting of mappings and lists a task file may have (the shipped one: 8).
MAX_NESTING = 64
#: Most values (scalars, lists, mappings) a task file may hold once its aliases are expanded
#: (the shipped one: about 1,500); more is an alias bomb, not a task.
MAX_VALUES = 200_000
#: The Darias scene dmpctl ships, used when ``scene.model`` is absent (= ``dmpctl.sim.SCENE_PATH``,
#: not imported from there: that would import the simulator; a test keeps them equal).
DEFAULT_SCENE = DEFAULT_SCENE_XML
_STR_TAG = "tag:yaml.org,2002:str"


@dataclass
class TaskFile:
    """A validated task and where it came from (paths next to it are relative to it)."""

    path: Path
    task: Task
    root: yaml.Node
    _scene_model: Any = field(default=None, init=False, repr=False, compare=False)

    @property
    def paths(self) -> TaskPaths:
        """Where this task's recordings, primitives and runs live (:mod:`dmpctl.task.paths`)."""
        return TaskPaths(self.path, self.task.name, self.task.recordings)

    @property
    def directory(self) -> Path:
        """Where recordings and primitives of this task live: ``<task dir>/<task name>/``."""
        return self.paths.data

    def recording_path(self, arm: str, step: str) -> Path:
        return self.paths.recording(arm, step)

    def scene_model_path(self) -> Path | None:
        """The task's MuJoCo scene, or None for the Darias scene that dmpctl ships."""
        model = self.task.scene.model
        if model is None:
            return None
        try:
            return (self.path.parent / model).resolve()
        except (RuntimeError, OSError, ValueError) as error:  # a symlink loop, a NUL byte
            raise TaskFileError(f"{self.where(('scene', 'model'))}: {model!r} cannot be resolved: {error}") from None

    def scene_path(self) -> Path:
        """The scene file that runs load: the task's ``scene.model`` or the shipped Darias scene."""
        return self.scene_model_path() or DEFAULT_SCENE

    @property
    def scene_model(self) -> mujoco.MjModel:
        """The scene compiled by MuJoCo, once per load; checked against every name the task uses
        (objects' bodies, the keyframe, the robot's joints, actuators, sites and sensors).
        Problems raise a :class:`TaskFileError` at ``scene.model`` or at the name's key."""
        if self._scene_model is None:
            self._scene_model = _load_scene(self)
        return self._scene_model

    def line_of(self, loc: Loc) -> int:
        """The line (1-based) of a key path, so later stages can point at the task file too."""
        return _locate(self.root, loc)[0]

    def where(self, loc: Loc) -> str:
        """``path:line: key.path`` for messages about a key of this file."""
        return f"{self.path}:{self.line_of(loc)}: {format_loc(loc)}"


def load_task(path: str | Path, check_scene: bool = False) -> TaskFile:
    """Parse and validate a task file; any mistake raises a :class:`TaskFileError` naming its line.

    With ``check_scene`` the scene is compiled and the task's names are looked up in it
    (:attr:`TaskFile.scene_model`, kept for reuse); without, that happens on first use (``run``
    and ``record`` check it before anything moves; ``learn`` and ``plot`` need no scene)."""
    path = Path(path)
    root = _compose(path)
    data = _construct(root, path)
    try:
        task = Task.model_validate(data)  # the keys' shapes
        consistency.check(task)  # how they relate; then the defaults are filled in
    except ValidationError as error:
        errors = error.errors(include_url=False)
        # Described and located: the first MAX_DESCRIBED (a file with thousands of wrong keys is
        # reported as fast as one with a few); the report shows MAX_REPORTED and counts the rest.
        problems = list(dict.fromkeys(_problem(e) for e in _said_once(errors[:MAX_DESCRIBED])))
        raise TaskFileError(_report(path, root, problems, more=max(len(errors) - MAX_DESCRIBED, 0))) from None
    except TaskConsistencyError as error:
        raise TaskFileError(_report(path, root, error.problems)) from None
    task_file = TaskFile(path=path, task=task, root=root)
    if check_scene:
        task_file.scene_model  # noqa: B018 (compiles and checks the scene)
    else:
        _check_scene_file(task_file)  # cheap: the file is there and readable
    return task_file


def _check_scene_file(task_file: TaskFile) -> None:
    """The scene file named by the task exists and is a regular file of bounded size."""
    model = task_file.task.scene.model
    if model is None:
        return
    where = task_file.where(("scene", "model"))
    if not model.strip() or "\x00" in model:
        raise TaskFileError(f"{where}: {_short(model)} is not a file name")
    try:
        regular_file(task_file.scene_path(), "scene file", MAX_SCENE_FILE_BYTES)
    except DataFileError as error:
        raise TaskFileError(f"{where}: {error}") from None


def format_loc(loc: Loc) -> str:
    """``('arms', 'left', 2, 'goal')`` -> ``arms.left[2].goal`` (the tags of unions left out)."""
    text = ""
    for part in loc:
        if isinstance(part, int):
            text += f"[{part}]"
        elif not (part.startswith("[") and part.endswith("]")):  # pydantic's "[key]", a union's "[tag]"
            text += f".{part}" if text else str(part)
    return text or "(top level)"


# --------------------------------------------------------------------------------------------
# YAML


class _TooDeep(Exception):
    def __init__(self, mark: yaml.Mark) -> None:
        self.mark = mark


class _TaskLoader(yaml.SafeLoader):
    """PyYAML's safe loader with three changes for task files.

    - Nesting deeper than :data:`MAX_NESTING` is refused while composing: PyYAML composes and
      constructs recursively, and thousands of levels end in a RecursionError.
    - Floats in YAML 1.2's form without a dot or with an unsigned exponent (``5e-4``,
      ``1.0e3``) are numbers, as for editors and JSON (PyYAML's YAML 1.1 reads them as text).
    - An integer too long for Python (over 4300 digits) is an error at its line, not a crash.
    """

    _depth = 0

    def compose_node(self, parent: yaml.Node | None, index: Any) -> yaml.Node:
        if self._depth >= MAX_NESTING:
            raise _TooDeep(self.peek_event().start_mark)
        self._depth += 1
        try:
            return super().compose_node(parent, index)
        finally:
            self._depth -= 1

    def construct_yaml_int(self, node: yaml.ScalarNode) -> int:
        try:
            return super().construct_yaml_int(node)
        except ValueError as error:
            raise yaml.constructor.ConstructorError(None, None, f"cannot read the number: {error}", node.start_mark) from None


_TaskLoader.add_implicit_resolver(
    "tag:yaml.org,2002:float",
    re.compile(r"^[-+]?(?:[0-9][0-9_]*(?:\.[0-9_]*)?|\.[0-9_]+)[eE][-+]?[0-9]+$"),
    list("-+0123456789."),
)
_TaskLoader.add_constructor("tag:yaml.org,2002:int", _TaskLoader.construct_yaml_int)


class _FastComposer(getattr(yaml, "CSafeLoader", yaml.SafeLoader)):  # type: ignore[misc]
    """libyaml's composer (about 15x faster than PyYAML's) with the same resolvers as
    :class:`_TaskLoader`. It only composes files that are well-formed and shallow: anything else
    is composed again by :class:`_TaskLoader`, whose messages and limits are the ones reported."""


_FastComposer.yaml_implicit_resolvers = _TaskLoader.yaml_implicit_resolvers


def _fast_compose(text: str) -> yaml.Node | None:
    """The node tree by libyaml, or None when libyaml is absent, the text is not well-formed YAML,
    or it nests deeper than :data:`MAX_NESTING` (libyaml itself stops at 1000 levels)."""
    if not hasattr(yaml, "CSafeLoader"):
        return None
    loader = _FastComposer(text)
    try:
        root = loader.get_single_node()
    except (yaml.YAMLError, ValueError, RecursionError):
        return None
    finally:
        loader.dispose()
    if root is None:
        return None
    stack: list[tuple[yaml.Node, int]] = [(root, 0)]
    deepest: dict[int, int] = {}  # node id -> the deepest level it was walked at (aliases share nodes)
    while stack:
        node, depth = stack.pop()
        if depth >= MAX_NESTING:
            return None
        if deepest.get(id(node), -1) >= depth:
            continue
        deepest[id(node)] = depth
        stack.extend((child, depth + 1) for child in _children(node))
    return root


def _read_text(path: Path) -> str:
    """The task file's text: a regular UTF-8 file of bounded size (never blocks on a FIFO)."""
    try:
        data = read_bytes(path, "task file", MAX_TASK_FILE_BYTES)
    except DataFileError as error:
        raise TaskFileError(str(error)) from None
    try:
        return data.decode("utf-8")
    except UnicodeDecodeError as error:
        raise TaskFileError(f"{path}: not a text file (UTF-8): {error.reason} at byte {error.start}") from None


def _compose(path: Path) -> yaml.Node:
    text = _read_text(path)
    loader = None
    try:
        root = _fast_compose(text)
        if root is None:
            loader = _TaskLoader(text)  # checks the characters
            root = loader.get_single_node()
    except _TooDeep as error:
        raise TaskFileError(
            f"{path}:{error.mark.line + 1}: nested deeper than {MAX_NESTING} levels of mappings and lists (a task needs about 8)"
        ) from None
    except yaml.MarkedYAMLError as error:
        mark = error.problem_mark or error.context_mark
        line = f"{mark.line + 1}:" if mark is not None else ""
        detail = error.problem or "malformed YAML"
        if error.context and error.context_mark is not None:
            detail += f" ({error.context} at line {error.context_mark.line + 1})"
        raise TaskFileError(f"{path}:{line} YAML syntax error: {_one_line(detail)}") from None
    except yaml.reader.ReaderError as error:  # a character YAML does not allow (a NUL, a control character)
        line_number = text[: error.position].count("\n") + 1
        character = f"#x{error.character:04x}" if isinstance(error.character, int) else repr(error.character)
        raise TaskFileError(f"{path}:{line_number}: YAML error: character {character} is not allowed in YAML ({error.reason})") from None
    except yaml.YAMLError as error:
        raise TaskFileError(f"{path}: YAML error: {_one_line(str(error))}") from None
    except RecursionError:  # not expected below MAX_NESTING; never a traceback
        raise TaskFileError(f"{path}: nested too deeply") from None
    finally:
        if loader is not None:
            loader.dispose()
    if root is None:
        raise TaskFileError(f"{path}:1: the file is empty (expected a task: version, name, scene, arms)")
    if not isinstance(root, yaml.MappingNode):
        raise TaskFileError(f"{path}:{root.start_mark.line + 1}: expected a mapping of keys (version, name, scene, arms) at the top")
    _check_expansion(root, path)
    problems = _key_problems(root, ())
    if problems:
        raise TaskFileError(_report(path, root, problems))
    return root


def _check_expansion(root: yaml.Node, path: Path) -> None:
    """Refuse aliases that expand to more than :data:`MAX_VALUES` values (an alias bomb: a few
    lines that pydantic would validate billions of times) or that contain themselves."""
    size: dict[int, int] = {}
    open_nodes: set[int] = set()
    stack: list[tuple[yaml.Node, bool]] = [(root, False)]
    while stack:
        node, finished = stack.pop()
        children = _children(node)
        if finished:
            open_nodes.discard(id(node))
            size[id(node)] = 1 + sum(size[id(child)] for child in children)
            if size[id(node)] > MAX_VALUES:
                raise TaskFileError(
                    f"{path}:{node.start_mark.line + 1}: this value expands to more than {MAX_VALUES:,} values "
                    "through its aliases (*name): a task file holds a few thousand"
                )
            continue
        if id(node) in size:
            continue
        open_nodes.add(id(node))
        stack.append((node, True))
        for child in children:
            if id(child) in open_nodes:
                raise TaskFileError(
                    f"{path}:{child.start_mark.line + 1}: the value anchored here contains itself through an alias (*name)"
                )
            if id(child) not in size:
                stack.append((child, False))


def _children(node: yaml.Node) -> list[yaml.Node]:
    if isinstance(node, yaml.MappingNode):
        return [part for pair in node.value for part in pair]
    if isinstance(node, yaml.SequenceNode):
        return list(node.value)
    return []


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
                    (loc + (_KeyLine(key.start_mark.line + 1),), f"key {_short(getattr(key, 'value', '?'))} is read by YAML as a {kind}: quote it or rename it")
                )
                continue
            if key.value in first_line:
                problems.append(
                    (loc + (_KeyLine(key.start_mark.line + 1), key.value), f"duplicate key {_short(key.value)} (first given at line {first_line[key.value]})")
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
    loader = _TaskLoader("")
    try:
        return loader.construct_document(root)
    except yaml.MarkedYAMLError as error:
        mark = error.problem_mark or error.context_mark
        line = f"{mark.line + 1}:" if mark is not None else ""
        raise TaskFileError(f"{path}:{line} YAML error: {_one_line(str(error.problem))}") from None
    except (ValueError, TypeError, OverflowError) as error:  # a malformed scalar PyYAML does not mark
        raise TaskFileError(f"{path}: YAML error: {_one_line(str(error))}") from None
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
    """The (key, value) nodes of ``name`` in a mapping: explicit keys win over merged ones (``<<``)."""
    return _key_index(node).get(name)


_KEY_INDEXES: dict[int, tuple[yaml.MappingNode, dict[str, tuple[yaml.Node, yaml.Node]]]] = {}


def _key_index(node: yaml.MappingNode) -> dict[str, tuple[yaml.Node, yaml.Node]]:
    """A mapping node's keys by name, built once per node: a file with thousands of (wrong) keys
    is reported in linear time, not in one scan of the mapping per problem."""
    cached = _KEY_INDEXES.get(id(node))
    if cached is not None and cached[0] is node:
        return cached[1]
    index: dict[str, tuple[yaml.Node, yaml.Node]] = {}
    for key, value in node.value:
        if key.tag == "tag:yaml.org,2002:merge":
            merged = value.value if isinstance(value, yaml.SequenceNode) else [value]
            for mapping in merged:
                if isinstance(mapping, yaml.MappingNode):
                    for name, pair in _key_index(mapping).items():
                        index.setdefault(name, pair)
    for key, value in node.value:
        if isinstance(key, yaml.ScalarNode) and key.tag != "tag:yaml.org,2002:merge":
            index[key.value] = (key, value)  # explicit keys win over merged ones; the last of duplicates
    if len(_KEY_INDEXES) > 10_000:
        _KEY_INDEXES.clear()
    _KEY_INDEXES[id(node)] = (node, index)
    return index


# --------------------------------------------------------------------------------------------
# The scene

#: MJCF attributes that name a file MuJoCo reads (include, mesh, texture, height field, skin, model).
_FILE_ATTRIBUTES = ("file", "fileback", "filedown", "filefront", "fileleft", "fileright", "fileup")
_NAMES_A_FILE = re.compile(rb"file\w*\s*=")
MAX_SCENE_FILES = 1000
#: A mesh or texture may be large; what must not be is endless (a device) or blocking (a FIFO).
MAX_SCENE_ASSET_BYTES = 2**30


def _load_scene(task_file: TaskFile) -> mujoco.MjModel:
    """Compile the task's scene and look up in it every name the task uses (see ``scene_model``)."""
    where = task_file.where(("scene", "model"))
    model = task_file.task.scene.model
    if model is not None and (not model.strip() or "\x00" in model):
        raise TaskFileError(f"{where}: {_short(model)} is not a file name")
    path = task_file.scene_path()
    try:
        _check_scene_inputs(path)  # the scene file first
    except DataFileError as error:
        raise TaskFileError(f"{where}: {error}") from None
    import mujoco

    try:
        compiled = mujoco.MjModel.from_xml_path(str(path))
    except (ValueError, mujoco.FatalError) as error:
        message = _one_line(str(error))
        hint = ": not an MJCF (XML) file?" if message.startswith("XML parse error") else ""
        raise TaskFileError(f"{where}: the scene does not load: {message} ({path}{hint})") from None
    problems = _scene_problems(task_file.task, compiled)
    if problems:
        raise TaskFileError(_report(task_file.path, task_file.root, problems))
    return compiled


def _check_scene_inputs(main: Path) -> None:
    """Every file the scene includes or loads (meshes, textures, ...) that exists must be a regular
    file of bounded size, or a :class:`DataFileError`: MuJoCo blocks forever on a FIFO. The MJCF
    is parsed here only to find these files; what is wrong with them otherwise MuJoCo reports."""
    import xml.etree.ElementTree as ElementTree

    pending, seen = [main], set[Path]()
    while pending and len(seen) < MAX_SCENE_FILES:
        current = Path(os.path.realpath(pending.pop()))
        if current in seen:
            continue
        seen.add(current)
        data = read_bytes(current, "scene file", MAX_SCENE_FILE_BYTES)
        try:
            root = ElementTree.fromstring(data)
        except ElementTree.ParseError as error:
            if _NAMES_A_FILE.search(data):  # MuJoCo's parser may read it and follow what it names
                raise DataFileError(f"{current}: not well-formed XML, so its files cannot be checked: {error}") from None
            continue  # MuJoCo refuses it with its own message
        folders = [main.parent, current.parent]
        for element in root.iter("compiler"):
            folders += [main.parent / value for key in ("assetdir", "meshdir", "texturedir") if (value := element.get(key))]
        for element in root.iter():
            for attribute in _FILE_ATTRIBUTES:
                name = element.get(attribute)
                if not name:
                    continue
                for candidate in dict.fromkeys(folder / name for folder in folders):
                    if not os.path.exists(candidate):
                        continue  # not there: MuJoCo says which file it misses
                    if element.tag == "include" and attribute == "file":
                        pending.append(candidate)  # read (and its includes followed) in turn
                    else:
                        regular_file(candidate, "file the scene loads", MAX_SCENE_ASSET_BYTES)


def _scene_problems(task: Task, model: mujoco.MjModel) -> list[tuple[Loc, str]]:
    """Names of the task file missing in the compiled scene, each at its key."""
    import mujoco

    problems: list[tuple[Loc, str]] = []
    bodies = [model.body(b).name for b in range(model.nbody)]
    for name, obj in task.scene.objects.items():
        if mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, obj.body) < 0:
            close = difflib.get_close_matches(obj.body, bodies, n=1)
            hint = f"; did you mean {close[0]!r}?" if close else ""
            problems.append((("scene", "objects", name, "body"), f"the scene has no body {obj.body!r}{hint}"))
    keyframe = task.initial_posture.keyframe
    if mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_KEY, keyframe) < 0:
        known = ", ".join(model.key(k).name for k in range(model.nkey)) or "none"
        problems.append((("initial_posture", "keyframe"), f"the scene has no keyframe {keyframe!r} (known: {known})"))
    robot = _robot_problem(model)
    if robot is not None:
        problems.append((("scene", "model"), robot))
    problems += _held_problems(task, model)
    if task.scene.cutting is not None:
        problems += _cutting_problems(task, model)
    return problems


def _held_problems(task: Task, model: mujoco.MjModel) -> list[tuple[Loc, str]]:
    """An object held from the start is a loose body: its first joint is free."""
    import mujoco

    problems: list[tuple[Loc, str]] = []
    for side in SIDES:
        name = getattr(task.initial_posture, side).holding
        if name is None or name not in task.scene.objects:
            continue
        body = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, task.scene.objects[name].body)
        if body < 0:
            continue  # reported at its scene.objects entry
        if model.body_jntnum[body] < 1 or model.jnt_type[model.body_jntadr[body]] != mujoco.mjtJoint.mjJNT_FREE:
            problems.append((("initial_posture", side, "holding"),
                             f"{name!r} (body {task.scene.objects[name].body!r}) has no free joint: a hand can hold only a loose object"))
    return problems


#: The MuJoCo kind of each name of ``scene.cutting`` (``object`` and ``tool`` are objects of the task).
_CUTTING_KINDS = {"end_piece": "body", "weld": "equality", "kerf": "geom", "sensor": "sensor", "edge": "site", "section": "geom"}
_KIND_OBJECT = {"body": "mjOBJ_BODY", "equality": "mjOBJ_EQUALITY", "geom": "mjOBJ_GEOM", "sensor": "mjOBJ_SENSOR", "site": "mjOBJ_SITE"}


def _cutting_problems(task: Task, model: mujoco.MjModel) -> list[tuple[Loc, str]]:
    """Every part ``scene.cutting`` names is in the scene and plays its part (``dmpctl.sim.cutting``)."""
    import mujoco

    cutting = task.scene.cutting
    assert cutting is not None
    problems: list[tuple[Loc, str]] = []
    loc: Loc = ("scene", "cutting")
    ids: dict[str, int] = {}
    for key, kind in _CUTTING_KINDS.items():
        name = getattr(cutting, key)
        ids[key] = mujoco.mj_name2id(model, getattr(mujoco.mjtObj, _KIND_OBJECT[kind]), name)
        if ids[key] < 0:
            known = [mujoco.mj_id2name(model, getattr(mujoco.mjtObj, _KIND_OBJECT[kind]), i) or "" for i in range(_count(model, kind))]
            close = difflib.get_close_matches(name, known, n=1)
            hint = f"; did you mean {close[0]!r}?" if close else ""
            problems.append((loc + (key,), f"the scene has no {kind} {name!r}{hint}"))
    for key in ("object", "tool"):
        name = getattr(cutting, key)
        body_name = task.scene.objects[name].body if name in task.scene.objects else None
        ids[key] = -1 if body_name is None else mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, body_name)
    if model.nuserdata < 2:
        problems.append((loc, f'the cutting model keeps its state in userdata[0:2]: the scene needs <size nuserdata="2"/> or more '
                              f"(it has {model.nuserdata})"))
    kept, end, tool = ids["object"], ids["end_piece"], ids["tool"]
    if ids["weld"] >= 0 and kept >= 0 and end >= 0:
        weld = ids["weld"]
        joined = {int(model.eq_obj1id[weld]), int(model.eq_obj2id[weld])}
        if model.eq_type[weld] != mujoco.mjtEq.mjEQ_WELD or joined != {kept, end}:
            problems.append((loc + ("weld",), f"{cutting.weld!r} must be a weld between the bodies of {cutting.object!r} and {cutting.end_piece!r}"))
    if end >= 0 and end == kept:
        problems.append((loc + ("end_piece",), f"{cutting.end_piece!r} is the body of {cutting.object!r}: the end piece is a body of its own"))
    if ids["kerf"] >= 0 and kept >= 0:
        kerf_body = int(model.geom_bodyid[ids["kerf"]])
        if kerf_body == kept or model.body_parentid[kerf_body] != kept or model.geom_type[ids["kerf"]] != mujoco.mjtGeom.mjGEOM_BOX:
            problems.append((loc + ("kerf",), f"{cutting.kerf!r} must be a box geom in a body of its own whose parent is the body of "
                                              f"{cutting.object!r} (the cutting model moves that body)"))
    if ids["sensor"] >= 0:
        sensor = ids["sensor"]
        if model.sensor_type[sensor] != mujoco.mjtSensor.mjSENS_CONTACT or model.sensor_dim[sensor] != 4:
            problems.append((loc + ("sensor",), f'{cutting.sensor!r} must be a contact sensor between the blade and the kerf with data="found force"'))
    if ids["edge"] >= 0 and tool >= 0 and model.site_bodyid[ids["edge"]] != tool:
        problems.append((loc + ("edge",), f"the site {cutting.edge!r} is not on the body of {cutting.tool!r}"))
    return problems


def _count(model: mujoco.MjModel, kind: str) -> int:
    return {"body": model.nbody, "equality": model.neq, "geom": model.ngeom, "sensor": model.nsensor, "site": model.nsite}[kind]


def _robot_problem(model: mujoco.MjModel) -> str | None:
    """What dmpctl's simulator needs of the scene's robot and does not find (None: all there)."""
    import mujoco

    from dmpctl.robot import darias
    from dmpctl.robot.index import RobotIndex

    kind = mujoco.mjtObj
    arm = [n for s in SIDES for n in darias.arm_joint_names(s)]
    fingers = [n for s in SIDES for n in darias.finger_joint_names(s)]
    wanted = {
        "joints": (kind.mjOBJ_JOINT, arm + [n for s in SIDES for n in darias.finger_joint_names(s, actuated_only=False)]),
        "actuators": (kind.mjOBJ_ACTUATOR, arm + fingers),
        "sites": (kind.mjOBJ_SITE, [f"{s}_{site}" for s in SIDES for site in ("tcp", "flange", "palm", *(f"{f}_tip" for f in darias.FINGERS))]),
        "sensors": (kind.mjOBJ_SENSOR, [name for s in SIDES for _, name, _ in darias.state_sensors(s)]),
    }
    missing = []
    for label, (obj, names) in wanted.items():
        absent = [n for n in names if mujoco.mj_name2id(model, obj, n) < 0]
        if absent:
            shown = ", ".join(absent[:3]) + (f" and {len(absent) - 3} more" if len(absent) > 3 else "")
            missing.append(f"{label} {shown}")
    if missing:
        return (f"the scene lacks what dmpctl drives Darias by: {'; '.join(missing)} "
                "(names in robots/darias/README.md; the robot alone is not a scene)")
    try:
        RobotIndex.from_model(model)
    except ValueError as error:
        return f"the scene's robot does not fit dmpctl: {_one_line(str(error))}"
    if not model.opt.disableflags & mujoco.mjtDisableBit.mjDSBL_AUTORESET:
        return 'the scene must disable autoreset (<option><flag autoreset="disable"/></option>)'
    if abs(model.opt.timestep - CONTROL_PERIOD) > 1e-12:
        return f"the scene's timestep is {model.opt.timestep:g} s; the 1 kHz controller needs {CONTROL_PERIOD:g} s"
    return None


# --------------------------------------------------------------------------------------------
# Messages


def _report(path: Path, root: yaml.Node, problems: list[tuple[Loc, str]], more: int = 0) -> str:
    """One line per problem, sorted by line: ``path:line: key.path: message`` (``more``: problems
    found beyond those given, counted only)."""
    lines = []
    for loc, message in problems:
        line, _ = _locate(root, loc)
        shown = tuple(p for p in loc if not isinstance(p, _KeyLine))
        lines.append((line, f"{path}:{line}: {format_loc(shown)}: {message}"))
    lines.sort(key=lambda item: item[0])
    text = [entry for _, entry in lines[:MAX_REPORTED]]
    if len(lines) + more > MAX_REPORTED:
        text.append(f"... and {len(lines) + more - MAX_REPORTED} more problems")
    return "\n".join(text)


def _said_once(errors: list[Any]) -> list[Any]:
    """The errors less each missing key that an unknown key beside it is a misspelling of
    (``{untl: ..}``: "did you mean 'until'?" says it; "missing required key 'until'" would again)."""
    suggested: set[tuple[Loc, str]] = set()  # (parent loc, the key suggested there)
    for e in errors:
        if e["type"] == "extra_forbidden":
            parent = tuple(e["loc"][:-1])
            suggested.update((parent, key) for key in difflib.get_close_matches(str(e["loc"][-1]), _fields_at(parent), n=1))
    return [e for e in errors if not (e["type"] == "missing" and (tuple(e["loc"][:-1]), str(e["loc"][-1])) in suggested)]


def _problem(error: Mapping[str, Any]) -> tuple[Loc, str]:
    """(where, what) of a pydantic error; a missing key is reported at its parent, which exists."""
    loc = tuple(error["loc"])
    if error["type"] == "missing" and isinstance(loc[-1], int):  # a fixed-length list that is too short
        annotation = _annotation_at(loc[:-1])
        size = len(typing.get_args(annotation)) if typing.get_origin(annotation) is tuple else "more"
        return loc[:-1], f"expected {size} numbers, got {loc[-1]}"
    if error["type"] == "missing":
        return loc[:-1], f"missing required key {loc[-1]!r}"
    return loc, _describe(error)


def _describe(error: Mapping[str, Any]) -> str:
    """A pydantic error in words a user of a task file understands."""
    kind, ctx, value, loc = error["type"], error.get("ctx") or {}, error.get("input"), tuple(error["loc"])
    got = _got(value)
    if kind == "extra_forbidden":
        expected = _fields_at(loc[:-1])
        close = difflib.get_close_matches(str(loc[-1]), expected, n=1)
        hint = f"; did you mean {close[0]!r}?" if close else ""
        if not close:
            homes = [name for name in expected if str(loc[-1]) in _fields_at((*loc[:-1], name))]
            hint = f"; it goes under {homes[0]!r} ({homes[0]}.{loc[-1]})" if homes else ""
        listing = f" (expected: {', '.join(expected)})" if expected else ""
        return f"unknown key {_short(loc[-1])}{listing}{hint}"
    if kind == "literal_error":
        return f"expected {ctx.get('expected')}, got {got}{_bool_hint(value)}"
    if kind in ("float_type", "float_parsing"):
        return f"expected a number, got {got}{_bool_hint(value)}{_quoted_hint(value)}"
    if kind in ("int_type", "int_parsing", "int_from_float"):
        return f"expected a whole number, got {got}{_bool_hint(value)}{_quoted_hint(value)}"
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


def _one_line(text: str, limit: int = 300) -> str:
    """A message of several lines (MuJoCo's, PyYAML's) as one line of at most ``limit`` characters."""
    parts: list[str] = []
    for part in (p.strip() for p in text.strip().splitlines()):
        if parts and (not part.strip("'\"") or parts[-1].endswith(":")):
            parts[-1] += ("" if not part.strip("'\"") else " ") + part  # a lone quote or a continued line
        elif part:
            parts.append(part)
    text = "; ".join(parts)
    return text if len(text) <= limit else text[: limit - 3] + "..."


def _short(value: Any, limit: int = 40) -> str:
    """``repr(value)``, cut to ``limit`` characters (a key or value may be a megabyte long)."""
    text = repr(value)
    return text if len(text) <= limit else text[: limit - 3] + "..."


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


def _quoted_hint(value: Any) -> str:
    """For a number written as text (``"0.5"``): numbers are not quoted."""
    if isinstance(value, str):
        try:
            float(value)
        except ValueError:
            return ""
        return " (text, not a number: remove the quotes)"
    return ""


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
        elif typing.get_origin(annotation) in (typing.Union, types.UnionType) and isinstance(part, str):
            # pydantic's "[tag]" of a tagged union's member (a step's repeat: "[count]", "[until]")
            tagged = [m for m in typing.get_args(annotation) if any(getattr(meta, "tag", None) == part for meta in getattr(m, "__metadata__", ()))]
            if not tagged:
                return None
            annotation = tagged[0]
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
            path = " (the path turns with it)" if step.goal.path == "frame" and step.goal.frame != "world" else ""
            follows = " (follows it until the hand touches it)" if step.goal.follow else ""
            extras = [f"goal in {step.goal.frame}{path}{follows}", timing]
            if step.tool is not None:
                extras.append(f"the {step.tool}'s path, not the hand's")
            if step.until is not None:
                extras.append(f"repeat until {step.until!r} (at most {step.repeats})")
            elif step.repeats > 1:
                extras.append(f"repeat {step.repeats}")
            if step.wait_for:
                other = SIDES[1 - SIDES.index(side)]
                extras.append("waits for " + ", ".join(f"{other}.{name}" for name in step.wait_for))
            extras.append(f"taught {step.teach.duration:g} s by script" if step.teach else "no script: teach in the viewer")
            lines.append(f"    {step.name}: {'; '.join(extras)}")
    return "\n".join(lines)
