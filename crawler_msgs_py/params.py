"""Parameter specs and their validation, shared by the ROS-free cores and the nodes (no rclpy import at module
level: the descriptor is built only when a node asks for it)."""
from dataclasses import dataclass
from typing import Any, Callable, Optional


class ParameterError(ValueError):
    """An invalid parameter value; the message names the parameter."""


@dataclass
class Param:
    name: str
    default: Any
    description: str
    min: Optional[float] = None
    max: Optional[float] = None
    read_only: bool = False
    choices: Optional[tuple] = None
    check: Optional[Callable[[Any], Optional[str]]] = None   # returns an error text or None

    def validate(self, value):
        if self.choices is not None and value not in self.choices:
            raise ParameterError(f'parameter {self.name!r} = {value!r}: expected one of {list(self.choices)}')
        vals = value if isinstance(value, (list, tuple)) else [value]
        for v in vals:
            if isinstance(v, bool) or not isinstance(v, (int, float)):
                continue
            if v != v or v in (float('inf'), float('-inf')):
                raise ParameterError(f'parameter {self.name!r} = {value!r}: must be finite')
            if self.min is not None and v < self.min:
                raise ParameterError(f'parameter {self.name!r} = {value!r}: below the minimum {self.min}')
            if self.max is not None and v > self.max:
                raise ParameterError(f'parameter {self.name!r} = {value!r}: above the maximum {self.max}')
        if self.check is not None:
            err = self.check(value)
            if err:
                raise ParameterError(f'parameter {self.name!r} = {value!r}: {err}')
        return value

    def descriptor(self):
        """The rcl ParameterDescriptor (description, range, read-only) nodes declare the parameter with."""
        from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor
        d = ParameterDescriptor(description=self.description, read_only=self.read_only)
        rng = f' [{self.min}, {self.max}]' if self.min is not None or self.max is not None else ''
        if self.choices:
            d.additional_constraints = f'one of {list(self.choices)}'
        elif rng:
            d.additional_constraints = f'range{rng}'
        scalar = self.default
        if self.min is not None and self.max is not None and not isinstance(scalar, (bool, list, tuple, str)):
            if isinstance(scalar, int):
                d.integer_range = [IntegerRange(from_value=int(self.min), to_value=int(self.max), step=0)]
            else:
                d.floating_point_range = [FloatingPointRange(from_value=float(self.min),
                                                             to_value=float(self.max), step=0.0)]
        return d
