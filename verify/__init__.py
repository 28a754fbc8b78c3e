"""Audits of recorded histories against the paper's bounds, energy and compute budgets,
the CI gate and batch reports."""

from verify.audits import run_audits
from verify.errors import VerifyError
from verify.gate import gate
from verify.load import load_history
from verify.result import AuditResult

__all__ = ["AuditResult", "VerifyError", "gate", "load_history", "run_audits"]
