"""The Foxglove layout in docs/ (issue 15): the one the SDK's layout types make,
naming only channels that a trace writes."""

from __future__ import annotations

import json
import re
import typing
from pathlib import Path
from typing import Any

from commanding_sensors.robot import RobotState
from commanding_sensors.tooling.foxglove_live import layout
from commanding_sensors.tooling.mcap_trace import RECORD_PREFIX, TOPICS, record_schema
from commanding_sensors.tooling.trace import AnyRecord

DOCS = Path(__file__).resolve().parent.parent / "docs"


def _panels(node: Any) -> list[dict[str, Any]]:
    if node.get("type") == "panel":
        return [node]
    return [p for item in node.get("items", []) for p in _panels(item["content"])]


def test_the_shipped_layout_is_the_one_the_code_makes() -> None:
    shipped = json.loads((DOCS / "foxglove-layout.json").read_text(encoding="utf-8"))
    assert shipped == json.loads(layout().to_json())


def test_the_layout_shows_the_map_the_sonar_the_log_and_who_had_control() -> None:
    panels = _panels(json.loads(layout().to_json())["content"])
    kinds = [p["panelType"] for p in panels]
    assert kinds.count("ThreeDee") == 2 and "Log" in kinds and "Plot" in kinds
    assert "StateTransitions" in kinds
    text = json.dumps(panels)
    kinds_of_records = {m.model_fields["kind"].default for m in typing.get_args(AnyRecord)}
    channels = set(TOPICS) | {RECORD_PREFIX + k for k in kinds_of_records}
    named = set(re.findall(r'"(/[a-z/]+)', text))
    assert named and named <= channels  # every topic and message path names a channel
    assert "/control.client" in text and "/control.client_id" in text
    assert {"/world", "/sonar", "/log"} <= named


def test_the_plotted_fields_are_in_the_schemas() -> None:
    assert {"linear", "angular", "motion"} <= set(record_schema(RobotState)["properties"])
