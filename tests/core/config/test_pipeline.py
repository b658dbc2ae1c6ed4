"""core/config/pipeline.py: what a pipeline file may and may not set."""

from __future__ import annotations

import pytest

from svcctl.core.config.pipeline import ControllerConfig, resolve_pipeline
from svcctl.core.errors import InputError


@pytest.mark.parametrize("value", ["ignore-bounds", "none", True])
def test_no_pipeline_can_switch_a_safety_rule_off(value: object) -> None:
    """``controller.sabotage`` is refused whatever its value, naming the field (issue 17)."""
    with pytest.raises(InputError, match="1 problem") as info:
        resolve_pipeline(None, {"controller": {"sabotage": value}})
    (problem,) = info.value.problems
    assert problem.field == "controller.sabotage"
    assert problem.message.startswith("not a setting: a pipeline cannot switch a safety rule off")


def test_the_resolved_configuration_has_no_sabotage() -> None:
    """Nor does the report's copy of the configuration name it."""
    dumped = resolve_pipeline(None).config.model_dump(mode="json")["controller"]
    assert "sabotage" not in dumped
    assert "sabotage" not in ControllerConfig.model_json_schema()["properties"]
    assert dumped["safe_bounds"] is True
