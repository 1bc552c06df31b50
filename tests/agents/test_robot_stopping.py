"""When a robot stops for good (agents/robot/stopping.py), the same in lockstep and running free."""

from __future__ import annotations

import pytest

from agora.agents.robot.stopping import StopCheck, stop_reason

GOING = StopCheck(battery_j=100.0, error_cells2=39.9, emax=40.0, idle_ticks=29, idle_limit=30)


@pytest.mark.parametrize(("changes", "reason"), [
    ({}, ""),
    ({"battery_j": 0.0}, "battery empty"),
    ({"error_cells2": 40.18}, "localisation error above emax: its data would be refused"),
    ({"error_cells2": 40.18, "may_go_on_above_emax": True}, ""),
    ({"idle_ticks": 30}, "nothing profitable for 30 iterations"),
    ({"idle_ticks": 30, "waiting_as_landmark": True}, ""),
    ({"idle_ticks": 3000, "idle_limit": 0}, ""),
    ({"battery_j": -1.0, "error_cells2": 50.0}, "battery empty"),
])
def test_stop_reasons(changes, reason):
    import dataclasses

    assert stop_reason(dataclasses.replace(GOING, **changes)) == reason
