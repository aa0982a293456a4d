"""One NAME:k=v parser for scenes, paths and faults."""

from __future__ import annotations

import pytest

from firmware_emulator.emulator import parse_fault
from roburoc_driver.errors import ConfigError
from roburoc_driver.model.terrain import parse_scene
from roburoc_driver.planning.paths import parse_path
from roburoc_driver.spec import parse_spec


def test_name_and_items_in_order_stripped():
    s = parse_spec(" step : height = 0.2 , x=3", "scene")
    assert s.name == "step" and s.items == {"height": "0.2", "x": "3"}
    assert list(s.items) == ["height", "x"]
    assert parse_spec("flat", "scene").items == {}


@pytest.mark.parametrize("text", ["step:height", "line:length=5,oops"])
def test_an_item_without_equals_is_a_config_error(text):
    with pytest.raises(ConfigError, match="expected key=value"):
        parse_spec(text, "thing")


def test_numbers_are_checked():
    with pytest.raises(ConfigError, match="length must be a number"):
        parse_spec("line:length=abc", "path").number("length", "path")
    with pytest.raises(ConfigError, match="must be finite"):
        parse_spec("line:length=inf", "path").number("length", "path")


def test_the_three_users_share_it():
    assert parse_scene("step:height=0.2").get("height") == 0.2
    assert parse_path("line:length=3").s[-1] == pytest.approx(3.0)
    fault = parse_fault("silence:node=inclinometer_middle,at=1.5")
    assert (fault.node_id, fault.at) == (9, 1.5)
    with pytest.raises(ConfigError, match="needs node"):
        parse_fault("silence:at=1")
    with pytest.raises(ConfigError):
        parse_fault("silence:node")
