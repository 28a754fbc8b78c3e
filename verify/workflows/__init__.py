"""Workflows that string the layers together: ``make demo``, the project's own CI gate,
the kinematic sweeps. They reach recording only through the plant registry."""
