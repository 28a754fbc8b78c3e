"""The runs: open an input, pick a plant, run the engine on it. :mod:`.log` replays our
logs, :mod:`.bag` a real robot's bags, :mod:`.record` runs any plant and writes a log,
:mod:`.reproduce` checks a replay against its recording, :mod:`.inputs` picks the input
format of a path, and :mod:`.result` holds what a replay is asked and gives back. This
layer sits above :mod:`replay.engine` and :mod:`replay.plants`, which do not know it."""
