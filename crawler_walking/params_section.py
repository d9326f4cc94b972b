"""One way to build a parameter dataclass from its section of walking.yaml (no rclpy)."""
from dataclasses import fields


def from_section(cls, d, section: str):
    """``cls(**d)`` for the ``section`` dict (None = all defaults); unknown keys raise ValueError naming them."""
    d = dict(d or {})
    unknown = set(d) - {f.name for f in fields(cls)}
    if unknown:
        raise ValueError(f'{section}: unknown parameter(s) {sorted(unknown)}')
    return cls(**d)
