"""Small helpers every node of the stack shares: declared parameters with descriptors and validation, the
executor and scheduling priority of a node process, and the ``main()`` shape of demo_nodes_py with a clean
shutdown on Ctrl-C and SIGTERM."""
import os
import signal
import sys
import threading
from typing import Any, Callable, Iterable, Optional

import rclpy
from rclpy.executors import ExternalShutdownException

from .params import Param, ParameterError, Schema, check_ros_arguments  # noqa: F401  (re-exported for the nodes)

EXECUTORS = ('events', 'single')
PRIORITIES = ('none', 'nice', 'fifo')
NICE_VALUE = -10
# SCHED_FIFO priority of event-driven node processes (run_node): below the emulator's loop (10), which is the
# clock and must never wait behind a consumer of its samples
NODE_FIFO_PRIORITY = 5


def declare_and_validate(node, specs: Iterable[Param]) -> dict:
    """Declare every parameter with its descriptor and return {name: checked value} (type, range, choices of
    the spec). Raises ParameterError naming the first bad parameter; the parameter files and ``-p`` of the
    command line were checked before, naming the file (``check_ros_arguments`` in ``run_node``)."""
    out = {}
    for spec in specs:
        try:
            node.declare_parameter(spec.name, spec.default, spec.descriptor())
        except Exception as e:  # a type mismatch rclpy found, e.g. 1 for a float: name the parameter
            raise ParameterError(f'{type(e).__name__}: {e}', spec.name, source='parameter override') from None
        value = node.get_parameter(spec.name).value
        try:
            out[spec.name] = spec.parse(value)
        except ParameterError as e:
            raise e.with_source('parameter override') from None
    return out


def use_sim_time_by_default(node) -> bool:
    """``use_sim_time`` true unless the command line or a parameter file says otherwise (the emulator is the clock,
    DESIGN.md). -> its value.

    rclpy's TimeSource declares it (default false) inside ``Node.__init__``, before a subclass can give it a
    default, and a ``parameter_overrides`` entry of the constructor would beat ``-p use_sim_time:=false``.
    Declared again with default true, the parameter takes the node's override where there is one (rclpy's
    ``declare_parameter`` semantics); the TimeSource follows through its set-parameters callback. Public API only;
    tests/test_node_utils.py checks both cases against the installed rclpy."""
    node.undeclare_parameter('use_sim_time')
    return bool(node.declare_parameter('use_sim_time', True).value)


def checked_arguments(schema: Callable[[], Schema], node_name: str):
    """The ``check_args`` of ``run_node``: the node's schema (a function building it: it reads the package's
    parameter files, whose errors then also end in one line) applied to its command line, and no arguments
    besides the ROS ones (a node takes its settings as parameters)."""
    def check(argv):
        layers = check_ros_arguments(argv, schema(), node_name)
        extra = strip_ros_args(argv)[1:]
        if extra:
            raise ParameterError(f'unexpected argument(s) {" ".join(extra)}: give settings as parameters, '
                                 '--ros-args -p NAME:=VALUE or --params-file FILE', source='command line')
        return layers
    return check


def strip_ros_args(argv) -> list:
    """argv without its ROS arguments (rclpy.utilities.remove_ros_args); ParameterError naming an unknown one."""
    from rclpy.utilities import remove_ros_args
    try:
        return remove_ros_args(list(argv))
    except Exception as e:  # UnknownROSArgsError, RCLError (a -p rcl cannot parse)
        what = 'unknown ROS argument(s)' if type(e).__name__ == 'UnknownROSArgsError' else 'bad ROS arguments:'
        raise ParameterError(f'{what} {" ".join(str(e).split())}', source='command line') from None


def cli_arguments(prog: str, argv) -> list:
    """For a tool's argparse: argv (without the program name) minus its ROS arguments; an unknown ROS argument
    prints one line and exits 2, like argparse does for its own errors."""
    try:
        return strip_ros_args(['_'] + list(argv))[1:]
    except ParameterError as e:
        print(f'{prog}: error: {e}', file=sys.stderr)
        raise SystemExit(2) from None


def init_ros(args=None, **kw) -> Optional[str]:
    """``rclpy.init``; None when it worked, else the one-line reason (an argument rcl cannot parse: unknown
    ``--ros-args`` flag, bad ``-p``, unreadable ``--params-file``), for the caller to print and exit 2."""
    try:
        rclpy.init(args=args, **kw)
    except Exception as e:  # RCLError, UnknownROSArgsError
        return f'command line: {type(e).__name__}: {" ".join(str(e).split())}'
    return None


# --------------------------------------------------------------------------- executor
def events_executor_available() -> bool:
    try:
        from rclpy.experimental import EventsExecutor  # noqa: F401
    except ImportError:
        return False
    return True


def make_executor(context=None, kind: str = 'events'):
    """'events': rclpy's EventsExecutor (rclpy.experimental, Jazzy): a C++ event queue, no wait-set rebuild per
    message, several times cheaper per callback than 'single', the SingleThreadedExecutor (also the fallback
    where the EventsExecutor is missing, e.g. other rclpy versions)."""
    if kind not in EXECUTORS:
        raise ParameterError(f'executor {kind!r}: expected one of {list(EXECUTORS)}')
    context = context or rclpy.get_default_context()
    if kind == 'events' and events_executor_available():
        from rclpy.experimental import EventsExecutor
        # it calls faulthandler.enable(), which needs a real stderr (not so under pytest's capture)
        saved = sys.stderr
        try:
            sys.stderr.fileno()
        except Exception:
            sys.stderr = sys.__stderr__
        try:
            return EventsExecutor(context=context)
        finally:
            sys.stderr = saved
    return rclpy.executors.SingleThreadedExecutor(context=context)


def process_specs(executor: str = 'events', realtime_priority: str = 'none') -> list:
    """The parameters of a node's process (``run_node`` declares them when the node did not)."""
    return [
        Param('executor', executor, 'executor of the node process: events (rclpy.experimental.EventsExecutor, '
              'several times cheaper per message) or single (SingleThreadedExecutor; the fallback where the '
              'EventsExecutor is missing)', choices=EXECUTORS, read_only=True),
        Param('realtime_priority', realtime_priority,
              'scheduling priority of every thread of the node process, applied when it starts spinning: none | '
              f'nice (nice {NICE_VALUE}, and the session autogroup) | fifo (nice plus SCHED_FIFO '
              f'{NODE_FIFO_PRIORITY} for every thread, below the emulator loop: the process sleeps until a message '
              'arrives, then preempts normal processes); needs CAP_SYS_NICE, else a warning',
              choices=PRIORITIES, read_only=True),
    ]


# --------------------------------------------------------------------------- priority
def _thread_ids():
    try:
        return [int(t) for t in os.listdir('/proc/self/task')]
    except OSError:
        return [0]


def raise_priority(kind: str, fifo_priority: int = 10, fifo_threads: str = 'all',
                   other_fifo_priority: Optional[int] = None) -> tuple:
    """Best effort (Linux): every thread to nice -10 (nice is per thread), the session's autogroup to -10, and
    with 'fifo' SCHED_FIFO ``fifo_priority`` for the calling thread and, with ``fifo_threads='all'``, for every
    other non-Python thread of the process too (at ``other_fifo_priority``, default the same): the DDS receive
    threads that hand a message to the executor must not queue behind normal processes either.

    Returns (summary text, error or None) for the caller to log. Call it after the executor and the DDS
    participant exist: threads started later keep the normal priority.
    """
    if kind not in PRIORITIES:
        raise ParameterError(f'realtime_priority {kind!r}: expected one of {list(PRIORITIES)}')
    if kind == 'none':
        return 'normal priority', None
    me = _native_id()
    tids = _thread_ids()
    niced, failed = 0, None
    for tid in tids:
        try:
            os.setpriority(os.PRIO_PROCESS, tid, min(os.getpriority(os.PRIO_PROCESS, tid), NICE_VALUE))
            niced += 1
        except (OSError, AttributeError) as e:
            failed = e
    try:
        # sched_autogroup: thread nice values only count inside the session (bringup starts every node in its
        # own); the autogroup's nice decides the share against the other sessions' processes
        with open('/proc/self/autogroup', 'w') as f:
            f.write(str(NICE_VALUE))
    except OSError:
        pass
    fifo = 0
    if kind == 'fifo':
        import threading
        others = fifo_priority if other_fifo_priority is None else other_fifo_priority
        # other Python threads (e.g. other nodes' executors in a composed process) stay at nice: SCHED_FIFO
        # threads contending for the GIL would starve each other
        python_threads = {t.native_id for t in threading.enumerate()} - {me}
        for tid in tids:
            if (fifo_threads != 'all' and tid != me) or tid in python_threads:
                continue
            try:
                os.sched_setscheduler(tid, os.SCHED_FIFO, os.sched_param(fifo_priority if tid == me else others))
                fifo += 1
            except (OSError, AttributeError) as e:
                failed = e
    text = f'{niced} of {len(tids)} threads at nice {NICE_VALUE}' + (f', {fifo} SCHED_FIFO' if kind == 'fifo' else '')
    return text, failed


def _native_id() -> int:
    import threading
    return threading.get_native_id()


def spin_executor(ex, context, stop: Optional[threading.Event] = None):
    """Spin until the context shuts down or ``stop`` is set. A loop of spin_once, not ``ex.spin()``: the
    EventsExecutor of rclpy 7.1.6 (Jazzy) never runs a callback in ``spin()`` (measured: zero joint_states
    answered), only in ``spin_once``; the loop also lets Python signal handlers run at least every 0.2 s."""
    try:
        while context.ok() and not (stop is not None and stop.is_set()):
            ex.spin_once(timeout_sec=0.2)
    except ExternalShutdownException:   # the SingleThreadedExecutor's way of saying the context went down
        pass


class StopSignals:
    """SIGINT and SIGTERM set an event (and call ``on_stop``) instead of raising in whatever runs.

    rclpy's own handler shuts the context down from the signal, under callbacks still running: a publish in a
    subscription callback then raises ("[FATAL] Exception in 'subscriptions' callback", RCLError "context is
    invalid") and the process exits 1 with a traceback. With ``rclpy.init(signal_handler_options=NO)`` and this,
    the spin loop ends first, then the node is destroyed, then the context shut down: exit 0, nothing printed.
    A second signal while stopping raises KeyboardInterrupt (a stop that hangs can still be forced)."""

    SIGNALS = (signal.SIGINT, signal.SIGTERM)

    def __init__(self, on_stop: Optional[Callable[[], None]] = None):
        self.event = threading.Event()
        self.on_stop = on_stop
        self._previous = {}

    def _handle(self, signum, frame):
        if self.event.is_set():
            raise KeyboardInterrupt
        self.event.set()
        if self.on_stop is not None:
            self.on_stop()

    def __enter__(self):
        for sig in self.SIGNALS:
            self._previous[sig] = signal.signal(sig, self._handle)
        return self

    def __exit__(self, *exc):
        for sig, old in self._previous.items():
            signal.signal(sig, old)
        return False


def init_without_signal_handlers(args=None, context=None):
    """rclpy.init without rclpy's signal handlers (see StopSignals)."""
    from rclpy.signals import SignalHandlerOptions
    rclpy.init(args=args, context=context, signal_handler_options=SignalHandlerOptions.NO)


def run_node(make_node: Callable[..., Any], args=None, executor_factory=None, executor: str = 'events',
             realtime_priority: str = 'none', check_args: Optional[Callable[[list], Any]] = None) -> int:
    """init, build the node, spin until Ctrl-C / SIGTERM / node request, shut down cleanly; exit code.

    Nodes with their own ``spin()`` (the emulator) run it; it returns when ``request_stop()`` is called (by the
    signal handler) and may return an exit code. Other nodes get the process parameters of ``process_specs``
    (``executor``, ``realtime_priority``; the arguments are their defaults) unless they declare them themselves.
    ``check_args(argv)`` (see ``checked_arguments``) checks the parameter files and ``-p`` of the command line
    before rclpy reads them. A ParameterError there or at construction, and an argument rcl cannot parse,
    print one line naming the parameter (and its file) and return 2. SIGINT and SIGTERM end the spin, then the
    node is closed and destroyed and the context shut down: exit 0 (StopSignals).
    """
    from rclpy.signals import SignalHandlerOptions
    if check_args is not None:
        try:
            check_args(sys.argv if args is None else args)
        except ParameterError as e:
            print(f'[ERROR] {e}', file=sys.stderr)
            return 2
    err = init_ros(args, signal_handler_options=SignalHandlerOptions.NO)    # see StopSignals
    if err is not None:
        print(f'[ERROR] {err}', file=sys.stderr)
        return 2
    node = None
    code = 0
    ex = None
    signals = StopSignals()
    try:
        with signals:
            node = make_node()
            request_stop = getattr(node, 'request_stop', None)
            if callable(request_stop):
                signals.on_stop = request_stop
            if signals.event.is_set():
                return 0
            spin = getattr(node, 'spin', None)
            if callable(spin):      # nodes that pace their own loop (the emulator)
                code = spin() or 0
            else:
                specs = [s for s in process_specs(executor, realtime_priority) if not node.has_parameter(s.name)]
                p = declare_and_validate(node, specs)
                kind = p.get('executor', node.get_parameter('executor').value)
                prio = p.get('realtime_priority', node.get_parameter('realtime_priority').value)
                ex = executor_factory() if executor_factory else make_executor(node.context, kind)
                ex.add_node(node)
                text, err = raise_priority(prio, fifo_priority=NODE_FIFO_PRIORITY)
                log = node.get_logger()
                name = type(ex).__name__
                if err is not None:
                    log.warning(f'realtime_priority={prio}: could not raise the priority fully ({err}); {text}; '
                                f'executor {name}')
                else:
                    log.info(f'executor {name}, realtime_priority={prio}: {text}')
                spin_executor(ex, node.context, signals.event)
    except ParameterError as e:
        print(f'[ERROR] {e}', file=sys.stderr)
        code = 2
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        shutdown_node(node, ex)
    return code


def shutdown_node(node, ex=None):
    """Remove ``node`` from ``ex`` and shut the executor down, ``close()`` and destroy the node, then shut the
    default context down; each step tolerates what an earlier one already released."""
    if ex is not None:
        for release in (lambda: ex.remove_node(node), lambda: ex.shutdown(timeout_sec=1.0)):
            try:
                release()
            except Exception:   # already shut down
                pass
    if node is not None:
        close = getattr(node, 'close', None)
        if callable(close):
            close()
        node.destroy_node()
    if rclpy.ok():
        rclpy.shutdown()
