"""Small helpers every node of the stack shares: declared parameters with descriptors and validation, and the
``main()`` shape of demo_nodes_py with a clean shutdown on Ctrl-C and SIGTERM."""
import signal
import sys
from dataclasses import dataclass
from typing import Any, Callable, Iterable, Optional

import rclpy
from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor
from rclpy.executors import ExternalShutdownException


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

    def descriptor(self) -> ParameterDescriptor:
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


def declare_and_validate(node, specs: Iterable[Param]) -> dict:
    """Declare every parameter with its descriptor and return {name: validated value}.

    Values given as ints for float parameters are accepted (YAML ``1`` vs ``1.0``). Raises ParameterError
    naming the first bad parameter.
    """
    out = {}
    for spec in specs:
        default = spec.default
        try:
            node.declare_parameter(spec.name, default, spec.descriptor())
        except Exception as e:  # type mismatch between the file and the default, e.g. '1' for a float
            # rclpy raises InvalidParameterTypeException naming only the type; make it name the parameter
            raise ParameterError(f'parameter {spec.name!r}: {e}') from None
        value = node.get_parameter(spec.name).value
        if isinstance(default, float) and isinstance(value, int) and not isinstance(value, bool):
            value = float(value)
        out[spec.name] = spec.validate(value)
    return out


def run_node(make_node: Callable[..., Any], args=None, executor_factory=None) -> int:
    """init, build the node, spin until Ctrl-C / SIGTERM / node request, shut down cleanly; exit code.

    A ParameterError at construction prints one line naming the parameter and returns 2.
    """
    rclpy.init(args=args)
    # SIGTERM is treated like Ctrl-C so `kill` and process managers stop the node cleanly.
    signal.signal(signal.SIGTERM, lambda *_: (_ for _ in ()).throw(KeyboardInterrupt()))
    node = None
    code = 0
    try:
        node = make_node()
        spin = getattr(node, 'spin', None)
        if callable(spin):      # nodes that pace their own loop (the emulator)
            spin()
        else:
            ex = executor_factory() if executor_factory else rclpy.executors.SingleThreadedExecutor()
            ex.add_node(node)
            ex.spin()
    except ParameterError as e:
        print(f'[ERROR] {e}', file=sys.stderr)
        code = 2
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        if node is not None:
            close = getattr(node, 'close', None)
            if callable(close):
                close()
            node.destroy_node()
        if rclpy.ok():
            rclpy.shutdown()
    return code
