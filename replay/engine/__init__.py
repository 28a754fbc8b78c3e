"""The engine of Algorithm 1 and what runs it: the plant interface, the run summary, the
reproduction check, replay (the engine against a log) and recording (the engine against
any plant, writing a log)."""
