"""The options of a bag replay: where the goal comes from, and everything else
``stibvs-replay BAG`` asks."""

from __future__ import annotations

from dataclasses import dataclass, field

from replay.config.topicmap import TopicFlags


@dataclass(frozen=True)
class GoalOptions:
    """Where s* comes from: the tracker on frame ``frame`` of the image topic (negative from
    the end, -1 = the last) or on the frame ``time`` [s] after the first (negative: before
    the last); neither: the scenario's s*."""

    frame: int | None = None
    time: float | None = None

    @property
    def requested(self) -> bool:
        """True when the goal is taken from the bag."""
        return self.frame is not None or self.time is not None


@dataclass(frozen=True)
class BagOptions:
    """What a bag replay is built from (``stibvs-replay BAG`` builds it from its flags).

    ``scenario``: a scenario file (None: the template, when the goal comes from the bag);
    ``topics``: the topic map and the topic flags; ``goal``: the goal from a frame;
    ``steps``: at most this many steps (None: every frame); ``output``: the replay trace to
    write (None: none), over an existing file only with ``force``; ``plant``: ``auto`` or
    ``log`` (a bag replays on its recorded frames)."""

    scenario: str | None = None
    topics: TopicFlags = field(default_factory=TopicFlags)
    goal: GoalOptions = field(default_factory=GoalOptions)
    steps: int | None = None
    output: str | None = None
    force: bool = False
    plant: str = "auto"
