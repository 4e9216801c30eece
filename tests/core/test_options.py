"""InferenceOptions rejects values the core cannot use, before any data is read."""

from __future__ import annotations

import pytest

from cgi_infer.core.options import InferenceOptions
from cgi_infer.io.config import config_from_mapping
from cgi_infer.io.errors import ConfigError


@pytest.mark.parametrize(
    ("field", "value", "message"),
    [
        ("optimizer", "newton", "optimizer: 'newton' is not one of"),
        ("selection", "vote", "selection: 'vote' is not one of"),
        ("friction", "magic", "friction: 'magic' is not one of"),
        ("gravity_source", "moon", "gravity_source: 'moon' is not one of"),
        ("velocity_weight_s", 0.0, "velocity_weight_s: must be positive"),
        ("moment_length_m", -0.1, "moment_length_m: must be positive"),
        ("fit_samples", -1, "fit_samples: must be zero or positive"),
        ("kinematic_fraction", 1.5, "kinematic_fraction: must be within"),
        ("rest_speed", -1.0, "rest_speed: must be zero or positive"),
    ],
)
def test_bad_values_are_rejected(field: str, value: object, message: str) -> None:
    with pytest.raises(ValueError, match=message):
        InferenceOptions(**{field: value})  # type: ignore[arg-type]


def test_a_bad_value_in_a_config_names_the_file_and_section() -> None:
    data = {"tool": "t", "object_pose_topic": "/a", "sensors": [],
            "inference": {"friction": "magic"}}
    with pytest.raises(ConfigError, match=r"take\.yaml: inference: friction: 'magic'"):
        config_from_mapping(data, "take.yaml")


def test_defaults_and_the_paper_configuration_are_valid() -> None:
    InferenceOptions()
    InferenceOptions(gravity=False, moment_length_m=None, kinematic_orientation=False,
                     velocity_weight_s=1.0, optimizer="bfgs", selection="position_votes")
