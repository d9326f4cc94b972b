"""Small helpers every node of the stack shares: declared parameters with descriptors and validation, and the
``main()`` shape of demo_nodes_py with a clean shutdown on Ctrl-C and SIGTERM."""
import signal
import sys
from typing import Any, Callable, Iterable

import rclpy
from rclpy.executors import ExternalShutdownException

from .params import Param, ParameterError  # noqa: F401  (re-exported: nodes import them from here)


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
