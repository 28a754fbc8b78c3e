"""The engine of Algorithm 1: the loop (:mod:`.engine`), the plant interface it runs
against (:mod:`.plant`), the stack it is built from (:mod:`.build`), the run summary
(:mod:`.summary`) and tracking on the frames a reader process has ahead (:mod:`.track_ahead`).
It knows no plant: :mod:`replay.runs` puts one under it."""
