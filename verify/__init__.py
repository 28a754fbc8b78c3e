"""Audits, budgets, reports."""
