"""Tool configs (io.config): built-ins, validation messages, options sections, resolution."""

from __future__ import annotations

import copy
import dataclasses
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import yaml

from cgi_infer.core.options import InferenceOptions
from cgi_infer.core.segment import SegmentationParams
from cgi_infer.core.thresholds import DEFAULT_THRESHOLDS, PAPER_THRESHOLDS, Thresholds
from cgi_infer.io.config import (
    BUILTIN_CONFIGS,
    DEFAULT_TOOL,
    builtin_config,
    config_from_mapping,
    load_config,
    resolve_config,
)
from cgi_infer.io.errors import ConfigError
from cgi_infer.io.streams import PoseSource
from cgi_infer.io.sync import SyncOptions

REPO = Path(__file__).resolve().parents[2]


def tongs() -> dict[str, Any]:
    """A fresh copy of the packaged tongs config as a plain mapping."""
    return yaml.safe_load((REPO / "configs" / "instrumented_tongs.yaml").read_text())


# ------------------------------------------------------------------------ built-ins

def test_builtin_tongs_has_the_contract_topics_and_mounts() -> None:
    cfg = builtin_config("instrumented_tongs")
    assert cfg.source == "default:instrumented_tongs"
    assert cfg.tool == "instrumented_tongs"
    assert cfg.object_pose == PoseSource("/mocap/object/pose")
    left, right = cfg.sensors
    assert (left.name, left.wrench_topic, left.body_pose) == (
        "left", "/ft/left/wrench", PoseSource("/mocap/tongs_left/pose"))
    np.testing.assert_array_equal(left.mount_translation, [0.0, 0.02, 0.15])
    np.testing.assert_array_equal(left.mount_quat_xyzw, [0, 0, 0, 1])
    assert (right.name, right.wrench_topic, right.body_pose) == (
        "right", "/ft/right/wrench", PoseSource("/mocap/tongs_right/pose"))
    np.testing.assert_array_equal(right.mount_translation, [0.0, -0.02, 0.15])
    np.testing.assert_array_equal(right.mount_quat_xyzw, [1, 0, 0, 0])
    assert left.wrench_sign == right.wrench_sign == 1
    assert cfg.thresholds == DEFAULT_THRESHOLDS
    assert cfg.sync == SyncOptions()
    assert cfg.segmentation == SegmentationParams()
    assert cfg.inference == InferenceOptions()


def test_builtin_sabre_and_aliases() -> None:
    cfg = builtin_config("sabre")
    assert cfg.source == "default:constraint_sabre"
    assert cfg.object_pose == PoseSource("/mocap/sabre/pose")
    (sensor,) = cfg.sensors
    assert sensor.body_pose is None and sensor.wrench_sign == -1
    np.testing.assert_array_equal(sensor.mount_translation, [0.0, 0.0, 0.05])
    assert builtin_config("tongs") == builtin_config("instrumented_tongs")
    assert DEFAULT_TOOL in BUILTIN_CONFIGS
    with pytest.raises(ConfigError, match="unknown built-in tool"):
        builtin_config("spoon")


@pytest.mark.parametrize("name", ["instrumented_tongs", "constraint_sabre", "wide_csv"])
def test_to_dict_round_trips_through_yaml(name: str, tmp_path: Path) -> None:
    cfg = builtin_config(name)
    path = tmp_path / "cfg.yaml"
    path.write_text(yaml.safe_dump(cfg.to_dict()))
    again = load_config(path)
    assert again == dataclasses.replace(cfg, source=str(path))


def test_pose_source_mapping_and_thresholds_subset() -> None:
    data = tongs()
    data["object_pose_topic"] = {"topic": "/tf", "parent": "world", "child": "object"}
    data["thresholds"] = {"planar": {"position": 0.002}}
    cfg = config_from_mapping(data, "x.yaml")
    assert cfg.object_pose == PoseSource("/tf", "world", "object")
    assert cfg.thresholds["planar"] == Thresholds(position=0.002, force=1.0, moment=0.02)
    assert cfg.thresholds["prismatic"] == PAPER_THRESHOLDS["prismatic"]
    data["sensors"] = []
    assert config_from_mapping(data, "x.yaml").sensors == ()


def test_options_sections_are_type_checked_and_default() -> None:
    data = tongs()
    data["sync"] = {"max_gap_s": 1, "stamps": "reject"}  # an int for a float is fine
    data["inference"] = {"gravity": False, "gravity_vector": [0, 0, -9.8],
                         "moment_length_m": None}
    data["segmentation"] = {"min_duration_s": 0.25}
    cfg = config_from_mapping(data, "x.yaml")
    assert cfg.sync == SyncOptions(max_gap_s=1.0, stamps="reject")
    assert cfg.inference.gravity_vector == (0.0, 0.0, -9.8)
    assert cfg.inference.moment_length_m is None and cfg.inference.gravity is False
    assert cfg.segmentation == dataclasses.replace(SegmentationParams(), min_duration_s=0.25)


# ----------------------------------------------------------------------- validation

def _edit(path: list[Any], value: Any, delete: bool = False) -> dict[str, Any]:
    data = tongs()
    node: Any = data
    for key in path[:-1]:
        node = node[key]
    if delete:
        del node[path[-1]]
    else:
        node[path[-1]] = value
    return data


@pytest.mark.parametrize(
    ("path", "value", "delete", "expected"),
    [
        (["sensorz"], [], False, "x.yaml: sensorz: unknown key"),
        (["sensors", 1, "mount", "rotaton"], [0, 0, 0, 1], False,
         "x.yaml: sensors[1].mount.rotaton: unknown key"),
        (["sync", "max_gap"], 0.1, False, "x.yaml: sync.max_gap: unknown key"),
        (["inference"], {"gravty": True}, False, "x.yaml: inference.gravty: unknown key"),
        (["segmentation"], {"min_duraton_s": 1.0}, False,
         "x.yaml: segmentation.min_duraton_s: unknown key"),
        (["thresholds", "hinge"], {"position": 0.1}, False,
         "x.yaml: thresholds.hinge: unknown key"),
        (["thresholds", "planar", "torque"], 0.1, False,
         "x.yaml: thresholds.planar.torque: unknown key"),
        (["tool"], None, True, "x.yaml: tool: missing required key"),
        (["sensors", 0, "wrench_topic"], None, True,
         "x.yaml: sensors[0].wrench_topic: missing required key"),
        (["sensors", 1, "mount", "translation"], None, True,
         "x.yaml: sensors[1].mount.translation: missing required key"),
        (["tool"], 3, False, "x.yaml: tool: expected a non-empty string"),
        (["sensors"], {"name": "left"}, False, "x.yaml: sensors: expected a list"),
        (["sensors", 0, "mount", "translation"], [0.0, 0.1], False,
         "x.yaml: sensors[0].mount.translation: expected a list of 3 numbers"),
        (["sensors", 0, "mount", "translation"], [0.0, "a", 0.1], False,
         "x.yaml: sensors[0].mount.translation[1]: expected a number"),
        (["sensors", 1, "mount", "rotation"], [0.0, 0.0, 0.0, 0.93], False,
         "x.yaml: sensors[1].mount.rotation: not a unit quaternion x, y, z, w (norm 0.93)"),
        (["sensors", 0, "wrench_sign"], 2, False,
         "x.yaml: sensors[0].wrench_sign: must be 1 or -1, got 2"),
        (["sensors", 0, "wrench_sign"], True, False,
         "x.yaml: sensors[0].wrench_sign: must be 1 or -1, got True"),
        (["thresholds", "planar", "force"], 0, False,
         "x.yaml: thresholds.planar.force: must be positive"),
        (["thresholds", "planar", "moment"], -0.1, False,
         "x.yaml: thresholds.planar.moment: must be positive"),
        (["thresholds", "planar", "position"], "small", False,
         "x.yaml: thresholds.planar.position: expected a number"),
        (["sync", "max_gap_s"], "0.1", False,
         "x.yaml: sync.max_gap_s: expected float or null"),
        (["sync", "max_gap_s"], -1, False, "x.yaml: sync: max_gap_s: must be a positive"),
        (["sync", "velocity_polyorder"], 2.5, False,
         "x.yaml: sync.velocity_polyorder: expected an integer"),
        (["sync", "stamps"], "sort", False, "x.yaml: sync: stamps: must be 'repair' or 'reject'"),
        (["sync", "wrench_lowpass_hz"], "fast", False,
         "x.yaml: sync.wrench_lowpass_hz: expected float or null"),
        (["inference"], {"gravity": "yes"}, False,
         "x.yaml: inference.gravity: expected true or false"),
        (["inference"], {"gravity_vector": [0, 0]}, False,
         "x.yaml: inference.gravity_vector: expected a list of 3"),
        (["object_pose_topic"], {"topic": "/tf", "parent": "world"}, False,
         "x.yaml: object_pose_topic.child: missing required key"),
        (["sensors", 1, "body_pose_topic"], {"topik": "/tf"}, False,
         "x.yaml: sensors[1].body_pose_topic.topik: unknown key"),
        (["sensors", 1, "name"], "left", False,
         "x.yaml: sensors[1].name: duplicate sensor name 'left'"),
        (["inference"], {"models": ["planar", "hinge"]}, False,
         "x.yaml: inference: models: 'hinge' is not one of fixed_point, point_on_plane"),
        (["inference"], {"models": []}, False,
         "x.yaml: inference: models: list at least one constraint type"),
        (["inference"], {"models": ["planar", "planar"]}, False,
         "x.yaml: inference: models: planar, planar lists a type twice"),
        (["inference"], {"models": "planar"}, False,
         "x.yaml: inference.models: expected a list"),
    ],
)
def test_each_rule_names_file_and_key(path: list[Any], value: Any, delete: bool,
                                      expected: str) -> None:
    data = _edit(path, value, delete)
    with pytest.raises(ConfigError) as info:
        config_from_mapping(data, "x.yaml")
    msg = str(info.value)
    assert msg.startswith(expected), msg
    assert "\n" not in msg


def test_top_level_must_be_a_mapping() -> None:
    with pytest.raises(ConfigError, match=r"x\.yaml: expected a mapping, got a list of 2"):
        config_from_mapping([1, 2], "x.yaml")  # type: ignore[arg-type]


def test_yaml_syntax_error_gives_the_line(tmp_path: Path) -> None:
    path = tmp_path / "take_07.yaml"
    path.write_text("tool: tongs\nsensors: [\n  {name: left\nthresholds: {}\n")
    with pytest.raises(ConfigError, match=r"take_07\.yaml: line \d+: YAML syntax error"):
        load_config(path)


def test_missing_and_empty_files(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match=r"nope\.yaml: config file not found"):
        load_config(tmp_path / "nope.yaml")
    (tmp_path / "empty.yaml").write_text("# nothing\n")
    with pytest.raises(ConfigError, match="empty config file"):
        load_config(tmp_path / "empty.yaml")


def test_input_mapping_is_not_modified() -> None:
    data = tongs()
    before = copy.deepcopy(data)
    config_from_mapping(data, "x.yaml")
    assert data == before


# ------------------------------------------------------------------------ resolution

def _write(path: Path, tool: str) -> Path:
    data = tongs()
    data["tool"] = tool
    path.write_text(yaml.safe_dump(data))
    return path


def test_resolve_precedence_explicit_tool_sibling_default(tmp_path: Path) -> None:
    rec = tmp_path / "take_07.mcap"
    rec.write_bytes(b"")
    explicit = _write(tmp_path / "explicit.yaml", "explicit")
    by_path = _write(tmp_path / "other.yaml", "by_path")
    assert resolve_config(rec).source == "default:instrumented_tongs"
    sibling = _write(tmp_path / "take_07.yaml", "sibling")
    assert resolve_config(rec).source == str(sibling)
    assert resolve_config(rec).tool == "sibling"
    assert resolve_config(rec, tool="sabre").source == "default:constraint_sabre"
    assert resolve_config(rec, tool=str(by_path)).tool == "by_path"
    got = resolve_config(rec, config=explicit, tool="sabre")
    assert (got.tool, got.source) == ("explicit", str(explicit))
    with pytest.raises(ConfigError, match="spoon: unknown tool"):
        resolve_config(rec, tool="spoon")
    with pytest.raises(ConfigError, match="config file not found"):
        resolve_config(rec, config=tmp_path / "missing.yaml")


def test_resolve_sibling_of_a_ros2_bag_directory(tmp_path: Path) -> None:
    bag = tmp_path / "take_08"
    bag.mkdir()
    (bag / "metadata.yaml").write_text("rosbag2_bagfile_information: {}\n")
    assert resolve_config(bag).source == "default:instrumented_tongs"
    sibling = _write(tmp_path / "take_08.yaml", "bag")
    assert resolve_config(bag).source == str(sibling)


def test_config_inference_paper_preset() -> None:
    from cgi_infer.core.options import PAPER_OPTIONS, InferenceOptions

    data = tongs()
    data["inference"] = "paper"
    cfg = config_from_mapping(data, "test")
    assert cfg.inference == PAPER_OPTIONS == InferenceOptions.paper()
    assert not cfg.inference.gravity and cfg.inference.loss == "linear"


def test_config_inference_models() -> None:
    """The candidate set: every registered type by default, the paper's six in the paper
    preset, a config's own list otherwise (order kept)."""
    from cgi_infer.core.constraint_types import CONSTRAINT_TYPES, PAPER_CONSTRAINT_TYPES
    from cgi_infer.core.models import MODELS

    data = tongs()
    assert config_from_mapping(data, "x.yaml").inference.models == CONSTRAINT_TYPES
    assert set(CONSTRAINT_TYPES) == set(MODELS)
    data["inference"] = "paper"
    assert config_from_mapping(data, "x.yaml").inference.models == PAPER_CONSTRAINT_TYPES
    data["inference"] = {"models": ["point_on_line", "planar"]}
    assert config_from_mapping(data, "x.yaml").inference.models == ("point_on_line", "planar")
