"""The audits of one recorded run: the paper's (Section IV: Lemma 2, (8), Theorem 1, (19),
(6)/(7), (9d)) in :mod:`verify.audits.paper`, the certified policy's certificates in
:mod:`verify.audits.certificates`, what each feature source covers, the typed result every
audit returns and the registry they are found through."""

from verify.audits.certificates import policy_audits
from verify.audits.paper import run_audits
from verify.audits.registry import AUDITS
from verify.audits.result import AuditResult, Verdict

__all__ = ["AUDITS", "AuditResult", "Verdict", "policy_audits", "run_audits"]
