"""Revenue and utility (2.2.1, 3.2.2)."""

import numpy as np
import pytest

from agora.robot_core.economy import cells_revenue, map_revenue, profit_data, utility
from agora.schemas.compute import Economy


def test_map_revenue_is_km_n_times_accuracy_and_zero_above_emax():
    assert map_revenue(100, 10.0, km=2.0, emax=40.0) == pytest.approx(2.0 * 100 * 0.75)
    assert map_revenue(100, 0.0, km=1.0, emax=40.0) == 100.0
    assert map_revenue(100, 40.0, km=1.0, emax=40.0) == 0.0
    assert map_revenue(100, 40.5, km=1.0, emax=40.0) == 0.0
    assert map_revenue(0, 1.0, km=1.0, emax=40.0) == 0.0


def test_cells_revenue_sums_each_cell():
    errors = np.array([0.0, 20.0, 40.0])
    assert cells_revenue(errors, km=1.0, emax=40.0) == pytest.approx(1.0 + 0.5 + 0.0)
    assert cells_revenue(np.array([]), km=1.0, emax=40.0) == 0.0


def test_utility_is_net_profit_over_resources():
    economy = Economy(km=1.0, emax=40.0, ke=2.0, kb=10.0, kt=1.0)
    profit = profit_data(gross=100.0, probability=0.5, expenditure=10.0, delta_error_cells2=1.0,
                         delta_battery=0.1, ticks=3, economy=economy)
    assert profit.resource_cost == pytest.approx(2.0 + 1.0 + 3.0)
    assert utility(profit) == pytest.approx((100.0 * 0.5 - 10.0) / 6.0)


def test_a_longer_task_with_more_profit_can_have_lower_utility():
    """2.2.1: comparing pn − r would favour long tasks; the ratio does not."""
    economy = Economy(ke=0.0, kb=0.0, kt=1.0)
    short = profit_data(gross=15.0, probability=1.0, delta_error_cells2=0, delta_battery=0, ticks=5,
                        economy=economy)
    long = profit_data(gross=100.0, probability=1.0, delta_error_cells2=0, delta_battery=0, ticks=50,
                       economy=economy)
    assert utility(short) > utility(long)
    assert short.gross_profit - short.resource_cost < long.gross_profit - long.resource_cost
