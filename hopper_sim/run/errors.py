"""Errors and warnings of bag analysis: one base class, one subclass per way a bag can fail."""
from __future__ import annotations


class BagError(Exception):
    """A bag that cannot be analysed: not found, not a rosbag2, corrupt, unsupported."""


class BagNotFoundError(BagError, FileNotFoundError):
    """The path does not exist, or holds no .mcap / .db3 storage file."""


class EmptyBagError(BagError):
    """The bag holds no messages at all (or none could be recovered)."""


class MissingTopicError(BagError):
    """A topic the analysis needs is absent from the bag or has no messages."""

    def __init__(self, topic: str, present: list[str], detail: str = "") -> None:
        self.topic = topic
        self.present = sorted(present)
        why = detail or "is not in the bag"
        super().__init__(f"topic {topic} {why}; topics in the bag: "
                         f"{', '.join(self.present) or '(none)'}")


class WrongTypeError(BagError):
    """A topic is recorded with another message type than hopper_sim's conventions."""

    def __init__(self, topic: str, expected: str, found: str) -> None:
        self.topic, self.expected, self.found = topic, expected, found
        super().__init__(f"topic {topic} has type {found}, expected {expected} "
                         "(hopper_sim.model.conventions.TOPIC_TYPES)")


class TruncatedBagWarning(UserWarning):
    """The bag ends early (recorder killed): what could be read was recovered."""
