"""Revenue and utility: the market rules every agent shares (2.2.1, 3.2.2).

The Map Aggregator pays km·n·(1 − e/emax) for n accepted cells of error
magnitude e; data with e > emax is refused and earns nothing. Behaviours use the
same function, so the revenue they expect is the revenue they get. A robot
adopts the behaviour with the best utility = net profit / resources, where net
profit = gross · P(success) − expenditure and resources = ke·Δerror + kb·Δbattery
+ kt·time (2.2.1, 4.2.4).
"""

from __future__ import annotations

import numpy as np

from agora.schemas.compute import Economy, ProfitData

# Resources never reach zero: a free action would have infinite utility.
MIN_RESOURCES = 1e-6


def map_revenue(n_cells: int | float, error_cells2: float, *, km: float, emax: float) -> float:
    """Revenue for n cells of error magnitude e (3.2.2); zero above emax."""
    if error_cells2 > emax or n_cells <= 0:
        return 0.0
    return float(km * n_cells * (1.0 - error_cells2 / emax))


def cells_revenue(errors_cells2: np.ndarray, *, km: float, emax: float) -> float:
    """Revenue for a set of cells with individual error magnitudes (none above emax)."""
    errors = np.asarray(errors_cells2, dtype=np.float64)
    if errors.size == 0:
        return 0.0
    return float(km * np.sum(1.0 - np.minimum(errors, emax) / emax))


def profit_data(*, gross: float, probability: float, expenditure: float = 0.0, delta_error_cells2: float,
                delta_battery: float, ticks: float, economy: Economy) -> ProfitData:
    """ProfitData (fig. 2.1) from the expected gains and the resources they take."""
    error_cost = economy.ke * max(delta_error_cells2, 0.0)
    battery_cost = economy.kb * max(delta_battery, 0.0)
    time_cost = economy.kt * max(ticks, 0.0)
    return ProfitData(
        gross_profit=float(gross),
        profit_to_attribute=float(expenditure),
        resource_cost=float(error_cost + battery_cost + time_cost),
        time_cost=float(time_cost),
        localisation_error_cost=float(error_cost),
        battery_cost=float(battery_cost),
        probability_of_success=float(min(max(probability, 0.0), 1.0)),
    )


def utility(profit: ProfitData) -> float:
    """Net profit / resources (2.2.1); a loss gives a negative utility."""
    net = profit.gross_profit * profit.probability_of_success - profit.profit_to_attribute
    return float(net / max(profit.resource_cost, MIN_RESOURCES))
