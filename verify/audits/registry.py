"""The audit registry: each audit is a pure function of one history
(:class:`~verify.history.AuditInput`) returning an :class:`~verify.audits.result.AuditResult`,
registered under its name in :data:`AUDITS` (third-party packages: entry point group
``stibvs.audits``). ``stibvs-verify audit``, the report, the comparison and the gate run
every audit of the registry; the built-ins (in :mod:`verify.audits.paper`) are registered by
module path, so ``--help`` lists them without importing them.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Protocol

from replay.registry import Registry

if TYPE_CHECKING:
    from verify.audits.result import AuditResult
    from verify.history import AuditInput


class Audit(Protocol):
    """A pure function of one history: the verdict, its figures and the steps involved."""

    def __call__(self, inp: AuditInput, /) -> AuditResult: ...


AUDITS: Registry[Audit] = Registry("audit", "stibvs.audits")
AUDITS.add("lemma2", "verify.audits.paper:audit_lemma2",
           "Lemma 2 (12): the open-loop prediction error within its bound")
AUDITS.add("assumption", "verify.audits.paper:audit_assumption",
           "(8): every one-step residual within xi_bar")
AUDITS.add("theorem1", "verify.audits.paper:audit_theorem1",
           "(17, Theorem 1): the assumed xi_bar admissible for every m")
AUDITS.add("condition19", "verify.audits.paper:audit_condition19",
           "(19) recomputed from the logged plans, and the decrease (20)")
AUDITS.add("constraints", "verify.audits.paper:audit_constraints",
           "input bounds (6), image bounds (7), convergence to E and E_f")
AUDITS.add("void_guarantee", "verify.audits.paper:audit_void_guarantee",
           "no d > 1 outside E_f (9d), no uncertified trigger")
