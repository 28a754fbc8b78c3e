"""The runs: what opens an input, picks a plant and runs the engine on it. It sits above
:mod:`replay.engine` and :mod:`replay.plants`, which do not know it."""
