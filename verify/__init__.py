"""Audits of recorded histories against the paper's bounds, energy and compute budgets,
the CI gate and batch reports."""

from verify.audits.paper import run_audits
from verify.audits.result import AuditResult
from verify.budget.gate import gate
from verify.errors import VerifyError
from verify.load import load_history

__all__ = ["AuditResult", "VerifyError", "gate", "load_history", "run_audits"]
