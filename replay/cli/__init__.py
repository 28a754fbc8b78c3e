"""``stibvs-replay`` (:mod:`replay.cli.main`) and the plumbing the three commands share
(:mod:`replay.cli.common`: exit codes, the error guard, progress, JSON)."""
