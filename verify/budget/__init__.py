"""What a run costs and what it may cost: the compute statistics and energy of a run on a
target platform (:mod:`verify.budget.energy`), the budget files
(:mod:`verify.budget.budgets`) and the gate that holds runs against a budget
(:mod:`verify.budget.gate`)."""

from verify.budget.budgets import Budget, load_budget
from verify.budget.energy import EnergyResult, Platform, load_platform

__all__ = ["Budget", "EnergyResult", "Platform", "load_budget", "load_platform"]
