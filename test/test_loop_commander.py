"""loop.commander: one publisher commands the valve; the others are refused, counted, named.

Fake GIDs, fake graph, fake clock: no DDS.
"""

from __future__ import annotations

import math

import pytest

from pneumatic_suspension_ros.loop.commander import (
    ACTIVE_NS, GRACE_NS, NAME_WAIT_NS, CommanderRule, gid_hex, is_command_topic, name_matches,
)
from pneumatic_suspension_ros.loop.handshake import Handshake
from pneumatic_suspension_ros.loop.inputs import PlantInputs

CTRL = bytes(range(16))
STRAY = bytes(range(100, 116))
OTHER = bytes(range(200, 216))
MS = 1_000_000


def graph(**names: str) -> dict[bytes, str]:
    by = {"ctrl": CTRL, "stray": STRAY, "other": OTHER}
    return {by[k]: v for k, v in names.items()}


def test_first_publisher_heard_commands_and_a_second_is_refused_and_counted() -> None:
    names = graph(ctrl="/pi_controller", stray="/ns/stray")
    rule = CommanderRule(name_of=names.get)
    assert rule.offer(CTRL, 0)
    decisions = [rule.offer(g, k * MS) for k in range(1, 11) for g in (CTRL, STRAY)]
    assert decisions == [True, False] * 10
    assert rule.commander is not None and rule.commander.gid == CTRL
    assert rule.commander.commands == 11
    assert rule.refused == 10
    assert rule.intruders[STRAY].commands == 10
    assert rule.intruders[STRAY].name == "/ns/stray"
    v = rule.values()
    assert v["commander"] == "/pi_controller"
    assert v["commander_refused"] == 10 and v["commander_intruders"] == 1
    assert v["commander_intruder"] == "/ns/stray"


def test_report_is_error_naming_the_intruder_then_clears_once_it_is_quiet() -> None:
    rule = CommanderRule(name_of=graph(ctrl="/pi_controller", stray="/ns/stray").get)
    rule.offer(CTRL, 0)
    assert rule.report(1 * MS) == (False, None)
    rule.offer(STRAY, 2 * MS)
    error, text = rule.report(3 * MS)
    assert error and text is not None
    assert "/ns/stray (1 refused)" in text and "commander /pi_controller" in text
    error, _ = rule.report(2 * MS + ACTIVE_NS)  # no new refusal, still within ACTIVE_NS
    assert error
    assert rule.report(2 * MS + ACTIVE_NS + 1) == (False, None)
    assert rule.values()["commander_refused"] == 1  # the count stays


def test_an_unresolved_intruder_is_named_by_its_gid_until_the_graph_names_it() -> None:
    rule = CommanderRule()
    rule.offer(CTRL, 0)
    rule.offer(STRAY, 1)
    _, text = rule.report(2)
    assert text is not None and f"GID {gid_hex(STRAY)}" in text
    assert gid_hex(STRAY).startswith("64.65.66")
    rule.graph(graph(ctrl="/pi_controller", stray="/bag_player"), 3)
    _, text = rule.report(4)
    assert text is not None and "/bag_player (1 refused)" in text


def test_newly_heard_lists_each_intruder_once() -> None:
    rule = CommanderRule()
    rule.offer(CTRL, 0)
    for k in range(5):
        rule.offer(STRAY, k)
        rule.offer(OTHER, k)
    assert rule.newly_heard(5) == []  # not named yet: wait for the graph
    rule.graph(graph(stray="/stray"), 6)
    assert [s.gid for s in rule.newly_heard(7)] == [STRAY]
    assert [s.gid for s in rule.newly_heard(NAME_WAIT_NS)] == [OTHER]  # by GID, at last
    assert rule.newly_heard(NAME_WAIT_NS) == []
    rule.offer(STRAY, 9)
    assert rule.newly_heard(2 * NAME_WAIT_NS) == []


def test_commander_node_waits_for_that_node_whoever_speaks_first() -> None:
    names = graph(ctrl="/pi_controller", stray="/bag_player")
    rule = CommanderRule("pi_controller", name_of=names.get)
    assert not rule.offer(STRAY, 0)  # a replayed bag started first does not take over
    assert rule.commander is None
    assert rule.offer(CTRL, 1)
    assert not rule.offer(STRAY, 2)
    assert rule.commander is not None and rule.commander.name == "/pi_controller"
    assert rule.intruders[STRAY].commands == 2


def test_commander_node_unresolved_is_refused_until_the_graph_knows_it() -> None:
    names: dict[bytes, str] = {}
    rule = CommanderRule("/car/pi_controller", name_of=names.get)
    assert not rule.offer(CTRL, 0)
    names[CTRL] = "/car/pi_controller"
    assert rule.offer(CTRL, 1)
    assert rule.refused == 1
    assert CTRL not in rule.intruders  # it is the commander now, not an intruder


@pytest.mark.parametrize(("name", "wanted", "match"), [
    ("/pi_controller", "pi_controller", True),
    ("/car/pi_controller", "pi_controller", True),
    ("/car/pi_controller", "/car/pi_controller", True),
    ("/pi_controller", "/car/pi_controller", False),
    ("/pi_controller2", "pi_controller", False),
    (None, "pi_controller", False),
])
def test_name_matches(name: str | None, wanted: str, match: bool) -> None:
    assert name_matches(name, wanted) is match


def test_bad_commander_node_is_refused_with_its_value() -> None:
    with pytest.raises(ValueError, match="'/car/'"):
        CommanderRule("/car/")


def test_a_commander_that_left_the_graph_hands_over_to_the_next_publisher() -> None:
    rule = CommanderRule()
    rule.offer(CTRL, 0)
    assert not rule.offer(OTHER, 1)
    # just after claiming, absence from the graph proves nothing (discovery lags)
    assert not rule.graph(graph(other="/pi_controller"), GRACE_NS - 1)
    assert rule.commander is not None
    assert rule.graph(graph(other="/pi_controller"), GRACE_NS)
    assert rule.commander is None and rule.handovers == 1
    assert rule.offer(OTHER, GRACE_NS + 1)  # the restarted controller
    assert not rule.offer(CTRL, GRACE_NS + 2)
    assert rule.values()["commander"] == "/pi_controller"


def test_a_commander_still_in_the_graph_is_kept() -> None:
    rule = CommanderRule()
    rule.offer(CTRL, 0)
    assert not rule.graph(graph(ctrl="/pi_controller", stray="/x"), 10 * GRACE_NS)
    assert rule.commander is not None and rule.commander.name == "/pi_controller"


def test_commands_without_a_gid_are_obeyed_and_counted() -> None:
    rule = CommanderRule()
    assert rule.offer(None, 0) and rule.offer(None, 1)
    assert rule.commander is None
    assert rule.values()["commands_without_gid"] == 2
    assert rule.report(2) == (False, None)


# -- in the plant's inputs (loop.inputs.PlantInputs) ---------------------------------
def plant_inputs(commander_node: str = "") -> PlantInputs:
    return PlantInputs(Handshake(100, 0, True), True, max_abs_valve_voltage=10.0,
                       max_abs_road_height=0.5, commander_node=commander_node,
                       name_of=graph(ctrl="/pi_controller", stray="/stray").get)


def test_an_intruders_voltage_never_reaches_the_answers_nor_the_gate() -> None:
    p = plant_inputs()
    assert p.offer_valve(0, 1.0, 0, CTRL) is not None
    assert p.offer_valve(1, 9.0, 1, STRAY) is None  # the intruder answers sample 1 first
    assert not p.answers.has(1)                     # ... and is not an answer
    assert p.offer_valve(1, 2.0, 2, CTRL) is not None
    assert p.offer_valve(2, math.nan, 3, STRAY) is None  # not even judged by the gate
    assert [p.answers.take(k).voltage for k in (0, 1)] == [1.0, 2.0]
    assert p.stats.intruder_voltages == 2
    assert p.valve_gate.rejected == 0 and p.stats.rejected_voltages == 0
    assert p.stats.answers_duplicate == 0  # the commander's answer to 1 was its first
    v = p.values(4)
    assert v["intruder_voltages"] == 2 and v["commander_refused"] == 2
    assert v["commander"] == "/pi_controller" and v["commander_intruder"] == "/stray"


def test_the_plant_logs_each_intruder_once_and_reports_error_naming_it() -> None:
    p = plant_inputs()
    p.offer_valve(0, 1.0, 0, CTRL)
    assert p.commander_error(1) is None
    for k in range(1, 4):
        p.offer_valve(k, 5.0, k, STRAY)
    lines = p.intruder_lines(4)
    assert lines == ["refused valve commands from /stray: not the commander "
                     "(/pi_controller); counted, never applied"]
    assert p.intruder_lines(5) == []
    text = p.commander_error(5)
    assert text is not None and "/stray (3 refused)" in text


def test_a_passive_plant_ignores_every_publisher_without_a_commander() -> None:
    p = PlantInputs(Handshake(100, 0, False), True, 10.0, 0.5)
    assert p.offer_valve(0, 1.0, 0, CTRL) is None and p.offer_valve(0, 1.0, 0, STRAY) is None
    assert p.stats.ignored_voltages == 2 and p.stats.intruder_voltages == 0
    assert "commander" not in p.values(0)


@pytest.mark.parametrize(("topic", "command"), [
    ("/valve_voltage", True), ("valve_voltage", True), ("/rig/valve_cmd", True),
    ("/sprung_accel", False), ("/valve_voltage_rms", False), ("/diagnostics", False),
])
def test_command_topics_are_one_constant_matched_by_last_name(topic: str, command: bool) -> None:
    assert is_command_topic(topic) is command


def test_a_report_long_after_the_last_refusal_still_names_the_unreported_intruder() -> None:
    rule = CommanderRule(name_of=graph(ctrl="/pi_controller", stray="/ns/stray").get)
    rule.offer(CTRL, 0)
    rule.offer(STRAY, 1)
    error, text = rule.report(1 + 10 * ACTIVE_NS)  # the first report after a long wait
    assert error and text is not None and "/ns/stray (1 refused)" in text
    assert rule.report(2 + 10 * ACTIVE_NS) == (False, None)
