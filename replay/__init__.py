"""Controller stack and replay engine."""
