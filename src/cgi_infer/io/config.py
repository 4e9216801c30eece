"""Tool configurations (``docs/format.md``, ``docs/config.md``): topics, sensor mounts,
thresholds, options.

A tool config is a YAML mapping; every key is checked (an unknown key is an error that
names it, so a typo is never silently ignored). Errors are :class:`ConfigError` with one
line ``<file>: <key path>: <problem>``, e.g.
``take_07.yaml: sensors[1].mount.rotation: not a unit quaternion (norm 0.93)``.

The optional sections ``sync:``, ``segmentation:`` and ``inference:`` map generically onto
the frozen dataclasses :class:`~cgi_infer.io.sync.SyncOptions`,
``cgi_infer.core.segment.SegmentationParams`` and
:class:`~cgi_infer.core.options.InferenceOptions`: keys are the field names, values are
checked against the field annotations, missing fields take the dataclass defaults.
"""

from __future__ import annotations

import contextlib
import dataclasses
import importlib.resources
import math
import types
import typing
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import yaml

from cgi_infer.core.arrays import FloatArray
from cgi_infer.core.options import InferenceOptions
from cgi_infer.core.thresholds import DEFAULT_THRESHOLDS, Thresholds
from cgi_infer.errors import CgiError, describe
from cgi_infer.io.errors import ConfigError
from cgi_infer.io.files import check_regular
from cgi_infer.io.streams import PoseSource
from cgi_infer.io.sync import SyncOptions

if TYPE_CHECKING:
    from cgi_infer.core.segment import SegmentationParams


#: Built-in tool configs: name (or alias) -> packaged YAML file in ``cgi_infer/configs``.
BUILTIN_CONFIGS: Mapping[str, str] = types.MappingProxyType({
    "instrumented_tongs": "instrumented_tongs.yaml",
    "constraint_sabre": "constraint_sabre.yaml",
    "wide_csv": "wide_csv.yaml",
    "tongs": "instrumented_tongs.yaml",
    "sabre": "constraint_sabre.yaml",
})
DEFAULT_TOOL = "instrumented_tongs"
#: The config of a wide CSV that comes without one (its wrench columns, if any, are the
#: object wrench; none: kinematics only).
WIDE_CSV_TOOL = "wide_csv"
#: The word of ``body_pose_topic`` for a sensor mounted rigidly on the object.
ON_OBJECT = "object"
UNIT_TOLERANCE = 1e-6

_TOP_KEYS = {"tool", "object_pose_topic", "sensors", "thresholds", "sync", "segmentation",
             "inference"}
_TOP_REQUIRED = ("tool", "object_pose_topic", "sensors")
_SENSOR_KEYS = {"name", "wrench_topic", "body_pose_topic", "mount", "wrench_sign"}
_MOUNT_KEYS = {"translation", "rotation"}
_SOURCE_KEYS = {"topic", "parent", "child"}
_THRESHOLD_KEYS = ("position", "force", "moment")


@dataclass(frozen=True, eq=False)
class SensorConfig:
    """One force/torque sensor.

    ``body_pose`` None means the sensor is mounted rigidly on the object (config word
    ``object``). ``mount_translation`` (3,) m and ``mount_quat_xyzw`` (4,) give the sensor
    frame in that body's frame. ``wrench_sign`` +1: the message is the wrench the sensor
    applies to the object; -1: the wrench the object applies to the sensor.
    """

    name: str
    wrench_topic: str
    body_pose: PoseSource | None
    mount_translation: FloatArray
    mount_quat_xyzw: FloatArray
    wrench_sign: int

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, SensorConfig):
            return NotImplemented
        return (
            (self.name, self.wrench_topic, self.body_pose, self.wrench_sign)
            == (other.name, other.wrench_topic, other.body_pose, other.wrench_sign)
            and np.array_equal(self.mount_translation, other.mount_translation)
            and np.array_equal(self.mount_quat_xyzw, other.mount_quat_xyzw)
        )

    __hash__ = None  # type: ignore[assignment]

    def to_dict(self) -> dict[str, Any]:
        """The YAML mapping of this sensor."""
        return {
            "name": self.name,
            "wrench_topic": self.wrench_topic,
            "body_pose_topic": ON_OBJECT if self.body_pose is None else _source_to_yaml(
                self.body_pose),
            "mount": {
                "translation": [float(x) for x in self.mount_translation],
                "rotation": [float(x) for x in self.mount_quat_xyzw],
            },
            "wrench_sign": self.wrench_sign,
        }


@dataclass(frozen=True)
class ToolConfig:
    """A validated tool configuration; ``source`` is its path or ``default:<name>``."""

    tool: str
    object_pose: PoseSource
    sensors: tuple[SensorConfig, ...]
    thresholds: dict[str, Thresholds]
    sync: SyncOptions
    segmentation: SegmentationParams
    inference: InferenceOptions
    source: str

    def to_dict(self) -> dict[str, Any]:
        """A YAML-able mapping that :func:`config_from_mapping` turns back into this config."""
        return {
            "tool": self.tool,
            "object_pose_topic": _source_to_yaml(self.object_pose),
            "sensors": [s.to_dict() for s in self.sensors],
            "thresholds": {
                name: {k: float(getattr(t, k)) for k in _THRESHOLD_KEYS}
                for name, t in self.thresholds.items()
            },
            "sync": _dataclass_to_yaml(self.sync),
            "segmentation": _dataclass_to_yaml(self.segmentation),
            "inference": _dataclass_to_yaml(self.inference),
        }


def _source_to_yaml(source: PoseSource) -> str | dict[str, str]:
    if source.parent is None and source.child is None:
        return source.topic
    return {"topic": source.topic, "parent": source.parent or "", "child": source.child or ""}


def _dataclass_to_yaml(obj: Any) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for f in dataclasses.fields(obj):
        value = getattr(obj, f.name)
        out[f.name] = list(value) if isinstance(value, tuple) else value
    return out


# ---------------------------------------------------------------------------- validation


class _Checker:
    """Builds one-line :class:`ConfigError` messages ``<source>: <key path>: <problem>``."""

    def __init__(self, source: str) -> None:
        self.source = source

    def error(self, path: str, problem: str) -> ConfigError:
        where = f"{self.source}: {path}" if path else self.source
        return ConfigError(f"{where}: {problem}")

    def mapping(self, value: Any, path: str, allowed: set[str],
                required: tuple[str, ...] = ()) -> Mapping[str, Any]:
        if not isinstance(value, Mapping):
            raise self.error(path, f"expected a mapping, got {_type_name(value)}")
        for key in value:
            if not isinstance(key, str) or key not in allowed:
                raise self.error(_join(path, str(key)),
                                 f"unknown key (allowed: {', '.join(sorted(allowed))})")
        for key in required:
            if key not in value:
                raise self.error(_join(path, key), "missing required key")
        return value

    def string(self, value: Any, path: str) -> str:
        if not isinstance(value, str) or not value:
            raise self.error(path, f"expected a non-empty string, got {_type_name(value)}")
        return value

    def number(self, value: Any, path: str) -> float:
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise self.error(path, f"expected a number, got {_type_name(value)}")
        if not math.isfinite(value):
            raise self.error(path, f"expected a finite number, got {value}")
        return float(value)

    def vector(self, value: Any, path: str, length: int) -> FloatArray:
        if not isinstance(value, list | tuple) or len(value) != length:
            raise self.error(path, f"expected a list of {length} numbers, got "
                                   f"{_type_name(value)}")
        return np.array([self.number(v, f"{path}[{i}]") for i, v in enumerate(value)])

    def pose_source(self, value: Any, path: str) -> PoseSource:
        if isinstance(value, str):
            return PoseSource(topic=self.string(value, path))
        data = self.mapping(value, path, _SOURCE_KEYS, ("topic",))
        topic = self.string(data["topic"], _join(path, "topic"))
        if ("parent" in data) != ("child" in data):
            missing = "child" if "parent" in data else "parent"
            raise self.error(_join(path, missing), "missing required key (parent and child "
                                                   "go together)")
        if "parent" not in data:
            return PoseSource(topic=topic)
        return PoseSource(topic=topic, parent=self.string(data["parent"], _join(path, "parent")),
                          child=self.string(data["child"], _join(path, "child")))


def _join(path: str, key: str) -> str:
    return f"{path}.{key}" if path else key


def _type_name(value: Any) -> str:
    if value is None:
        return "null"
    if isinstance(value, Mapping):
        return "a mapping"
    if isinstance(value, list | tuple):
        return f"a list of {len(value)}"
    return f"{type(value).__name__} {value!r}"


def _sensor(chk: _Checker, value: Any, path: str) -> SensorConfig:
    data = chk.mapping(value, path, _SENSOR_KEYS, tuple(sorted(_SENSOR_KEYS)))
    body_raw = data["body_pose_topic"]
    body = None if body_raw == ON_OBJECT else chk.pose_source(
        body_raw, _join(path, "body_pose_topic"))
    mount_path = _join(path, "mount")
    mount = chk.mapping(data["mount"], mount_path, _MOUNT_KEYS, ("translation", "rotation"))
    translation = chk.vector(mount["translation"], _join(mount_path, "translation"), 3)
    rotation = chk.vector(mount["rotation"], _join(mount_path, "rotation"), 4)
    norm = float(np.linalg.norm(rotation))
    if abs(norm - 1.0) > UNIT_TOLERANCE:
        raise chk.error(_join(mount_path, "rotation"),
                        f"not a unit quaternion x, y, z, w (norm {norm:.6g})")
    sign = data["wrench_sign"]
    if isinstance(sign, bool) or sign not in (1, -1):
        raise chk.error(_join(path, "wrench_sign"), f"must be 1 or -1, got {sign!r}")
    return SensorConfig(
        name=chk.string(data["name"], _join(path, "name")),
        wrench_topic=chk.string(data["wrench_topic"], _join(path, "wrench_topic")),
        body_pose=body,
        mount_translation=translation,
        mount_quat_xyzw=rotation,
        wrench_sign=int(sign),
    )


#: ``inference: paper``: the paper's method exactly (``InferenceOptions.paper()``).
PAPER_PRESET = "paper"

#: ``thresholds: auto``: position thresholds derived from the recording's noise (force and
#: moment: Table 3), see :mod:`cgi_infer.core.noise`.
AUTO = "auto"


def _thresholds(chk: _Checker, value: Any) -> dict[str, Thresholds]:
    out = dict(DEFAULT_THRESHOLDS)
    if value is None:
        return out
    data = chk.mapping(value, "thresholds", set(DEFAULT_THRESHOLDS))
    for name, entry in data.items():
        path = f"thresholds.{name}"
        fields = chk.mapping(entry, path, set(_THRESHOLD_KEYS))
        base = DEFAULT_THRESHOLDS[name]
        values = {}
        for key in _THRESHOLD_KEYS:
            if key in fields:
                number = chk.number(fields[key], f"{path}.{key}")
                if number <= 0:
                    raise chk.error(f"{path}.{key}", f"must be positive, got {number:g}")
                values[key] = number
            else:
                values[key] = getattr(base, key)
        out[name] = Thresholds(**values)
    return out


def _convert(chk: _Checker, value: Any, annotation: Any, path: str) -> Any:
    """``value`` checked against a field annotation (int/float/bool/str/None/tuple/union)."""
    origin = typing.get_origin(annotation)
    if origin in (types.UnionType, typing.Union):
        options = typing.get_args(annotation)
        if value is None and type(None) in options:
            return None
        for option in options:
            if option is type(None):
                continue
            with contextlib.suppress(ConfigError):
                return _convert(chk, value, option, path)
        names = " or ".join(_annotation_name(o) for o in options)
        raise chk.error(path, f"expected {names}, got {_type_name(value)}")
    if origin is tuple:
        args = typing.get_args(annotation)
        if not isinstance(value, list | tuple):
            raise chk.error(path, f"expected a list, got {_type_name(value)}")
        if len(args) == 2 and args[1] is Ellipsis:
            return tuple(_convert(chk, v, args[0], f"{path}[{i}]") for i, v in enumerate(value))
        if len(value) != len(args):
            raise chk.error(path, f"expected a list of {len(args)}, got {_type_name(value)}")
        return tuple(_convert(chk, v, a, f"{path}[{i}]")
                     for i, (v, a) in enumerate(zip(value, args, strict=True)))
    if annotation is type(None):
        if value is not None:
            raise chk.error(path, f"expected null, got {_type_name(value)}")
        return None
    if annotation is bool:
        if not isinstance(value, bool):
            raise chk.error(path, f"expected true or false, got {_type_name(value)}")
        return value
    if annotation is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise chk.error(path, f"expected an integer, got {_type_name(value)}")
        return value
    if annotation is float:
        return chk.number(value, path)
    if annotation is str:
        if not isinstance(value, str):
            raise chk.error(path, f"expected a string, got {_type_name(value)}")
        return value
    raise chk.error(path, f"unsupported option type {annotation!r}")  # pragma: no cover


def _annotation_name(annotation: Any) -> str:
    if annotation is type(None):
        return "null"
    if typing.get_origin(annotation) is tuple:
        return "a list"
    return getattr(annotation, "__name__", str(annotation))


def _options(chk: _Checker, value: Any, section: str, cls: type[Any]) -> Any:
    """A frozen options dataclass ``cls`` from the mapping ``value`` (None = defaults)."""
    if value is None:
        return cls()
    hints = typing.get_type_hints(cls)
    fields = {f.name for f in dataclasses.fields(cls) if f.init}
    data = chk.mapping(value, section, fields)
    kwargs = {key: _convert(chk, v, hints[key], f"{section}.{key}") for key, v in data.items()}
    try:
        return cls(**kwargs)
    except (ValueError, TypeError) as err:
        # The option classes name the field first ("max_gap_s: must be ...").
        raise chk.error(section, str(err)) from err


def config_from_mapping(data: Mapping[str, Any], source: str) -> ToolConfig:
    """Validate a parsed YAML mapping; ``source`` names it in errors and in the report."""
    from cgi_infer.core.segment import SegmentationParams  # brief D's module, loaded lazily

    chk = _Checker(source)
    top = chk.mapping(data, "", _TOP_KEYS, _TOP_REQUIRED)
    sensors_raw = top["sensors"]
    if not isinstance(sensors_raw, list):
        raise chk.error("sensors", f"expected a list (may be empty), got "
                                   f"{_type_name(sensors_raw)}")
    sensors = tuple(_sensor(chk, s, f"sensors[{i}]") for i, s in enumerate(sensors_raw))
    seen: dict[str, int] = {}
    for i, sensor in enumerate(sensors):
        if sensor.name in seen:
            first = seen[sensor.name]
            raise chk.error(f"sensors[{i}].name",
                            f"duplicate sensor name {sensor.name!r} (also sensors[{first}])")
        seen[sensor.name] = i
    raw_thresholds = top.get("thresholds")
    auto = raw_thresholds == AUTO
    raw_inference = top.get("inference")
    if raw_inference == PAPER_PRESET:  # the paper's method exactly, every departure off
        inference = InferenceOptions.paper()
    else:
        inference = _options(chk, raw_inference, "inference", InferenceOptions)
    if auto or inference.auto_thresholds:
        # The derived force and moment thresholds hold for residuals that are noise: the
        # joint friction fit, unless the config chooses (sequential removal leaves part
        # of the friction as error, docs/config.md).
        explicit = isinstance(raw_inference, dict) and "friction" in raw_inference
        inference = dataclasses.replace(
            inference, auto_thresholds=True,
            friction=inference.friction if explicit else "joint")
    segmentation = _options(chk, top.get("segmentation"), "segmentation", SegmentationParams)
    raw_segmentation = top.get("segmentation")
    if raw_inference == PAPER_PRESET and not (
            isinstance(raw_segmentation, dict) and "change_detection" in raw_segmentation):
        # the paper has free space between constraints: no change detection unless asked
        segmentation = dataclasses.replace(segmentation, change_detection=False)
    return ToolConfig(
        tool=chk.string(top["tool"], "tool"),
        object_pose=chk.pose_source(top["object_pose_topic"], "object_pose_topic"),
        sensors=sensors,
        thresholds=_thresholds(chk, None if auto else raw_thresholds),
        sync=_options(chk, top.get("sync"), "sync", SyncOptions),
        segmentation=segmentation,
        inference=inference,
        source=source,
    )


def _parse_yaml(text: str, source: str) -> Any:
    try:
        return yaml.safe_load(text)
    except RecursionError as err:
        raise ConfigError(f"{source}: YAML nested too deeply to read") from err
    except yaml.MarkedYAMLError as err:
        mark = err.problem_mark or err.context_mark
        line = f"line {mark.line + 1}: " if mark is not None else ""
        raise ConfigError(f"{source}: {line}YAML syntax error: {err.problem}") from err
    except yaml.YAMLError as err:
        raise ConfigError(f"{source}: YAML syntax error: {describe(err)}") from err


def load_config(path: Path) -> ToolConfig:
    """Read and validate a tool config file (``source`` = the path as given)."""
    source = str(path)
    if Path(path).exists():
        check_regular(Path(path), "config", ConfigError)
    try:
        text = Path(path).read_text(encoding="utf-8")
    except FileNotFoundError as err:
        raise ConfigError(f"{source}: config file not found") from err
    except (OSError, UnicodeDecodeError) as err:
        raise ConfigError(f"{source}: cannot read config file: {describe(err)}") from err
    data = _parse_yaml(text, source)
    if data is None:
        raise ConfigError(f"{source}: empty config file")
    try:
        return config_from_mapping(data, source)
    except RecursionError as err:
        raise ConfigError(f"{source}: YAML nested too deeply to read") from err


def canonical_tool_name(name: str) -> str | None:
    """The canonical built-in name of ``name`` or an alias; None when not built in."""
    filename = BUILTIN_CONFIGS.get(name)
    if filename is None:
        return None
    return next(k for k, v in BUILTIN_CONFIGS.items() if v == filename)


def builtin_config(name: str) -> ToolConfig:
    """A packaged tool config by name or alias (``source`` = ``default:<canonical name>``)."""
    canonical = canonical_tool_name(name)
    if canonical is None:
        raise ConfigError(f"{name}: unknown built-in tool (known: "
                          f"{', '.join(sorted(BUILTIN_CONFIGS))})")
    source = f"default:{canonical}"
    resource = importlib.resources.files("cgi_infer").joinpath("configs", BUILTIN_CONFIGS[name])
    return config_from_mapping(_parse_yaml(resource.read_text(encoding="utf-8"), source), source)


def sibling_config_path(recording: Path) -> Path:
    """The per-recording config beside a recording: ``<stem>.yaml`` next to a file,
    ``<dir name>.yaml`` next to a ROS 2 bag directory."""
    recording = Path(recording)
    stem = recording.name if recording.is_dir() else recording.stem
    return recording.parent / f"{stem}.yaml"


def resolve_config(
    recording: Path, config: Path | None = None, tool: str | None = None,
    format: str | None = None,
) -> ToolConfig:
    """The tool config of a recording, by precedence.

    1. ``config`` (``--config FILE``);
    2. ``tool`` (``--tool NAME_OR_PATH``): a built-in name/alias, else a YAML path;
    3. ``<stem>.yaml`` beside the recording (``<dir>.yaml`` beside a ROS 2 bag directory);
    4. for a wide CSV (``format`` ``csv``, or detected), the built-in
       :data:`WIDE_CSV_TOOL` config; else the built-in :data:`DEFAULT_TOOL` config.

    The returned config's ``source`` says which was used.
    """
    if config is not None:
        return load_config(Path(config))
    if tool is not None:
        if canonical_tool_name(tool) is not None:
            return builtin_config(tool)
        if Path(tool).suffix in (".yaml", ".yml") or Path(tool).exists():
            return load_config(Path(tool))
        raise ConfigError(f"{tool}: unknown tool: not a built-in tool "
                          f"({', '.join(sorted(BUILTIN_CONFIGS))}) nor a YAML file")
    sibling = sibling_config_path(recording)
    if sibling.is_file() and sibling.resolve() != Path(recording).resolve():
        return load_config(sibling)
    if _is_wide_csv(Path(recording), format):
        return builtin_config(WIDE_CSV_TOOL)
    return builtin_config(DEFAULT_TOOL)


def _is_wide_csv(recording: Path, format: str | None) -> bool:
    if format is not None:
        return format == "csv"
    if recording.suffix.lower() != ".csv" or not recording.is_file():
        return False
    from cgi_infer.io.readers import detect_format  # the readers' own test of the header

    try:
        return detect_format(recording) == "csv"
    except CgiError:  # unreadable: the reader says why when it opens the file
        return False
