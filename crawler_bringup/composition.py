"""composition: hw_sim, walking_layer and leg_odometry in ONE process (an option; crawler-bringup's separate
processes stay the default).

    python -m crawler_bringup.composition [--mode paced|realtime|lockstep|fast] [--hw key=value ...] [--ros-args ...]

hw_sim paces its own loop in the main thread (its own executor, as in its own process); walking_layer and
leg_odometry share a MultiThreadedExecutor (2 threads) spun in a second thread. Messages still travel through
DDS (rclpy has no intra-process transport), so what composition saves is two interpreters' memory and
the inter-process wake-ups; what it costs is the GIL: the Python callbacks of the three nodes take turns on one
core at a time. bench/graph_realtime.py --composed measures it against the three processes.
Ctrl-C / SIGTERM stop all three cleanly.
"""
import argparse
import sys
import threading



def parse_hw(items) -> dict:
    """['duration_s=0.4', ...] -> hw_sim parameters, checked (ParameterError naming the key)."""
    from crawler_hw_sim.config import SCHEMA
    from crawler_msgs_py.params import parse_assignments
    return SCHEMA.check_all(parse_assignments(items, source='--hw'), '--hw')


class ComposedGraph:
    """The three nodes on one context. ``run()`` blocks until stop/shutdown/duration; ``stop()`` from any thread."""

    def __init__(self, context=None, mode='paced', hw_overrides=None, threads: int = 2):
        from rclpy.executors import MultiThreadedExecutor
        from rclpy.parameter import Parameter
        from crawler_hw_sim.node import HwSimNode
        from crawler_odometry.node import LegOdometryNode
        from crawler_walking.node import WalkingLayerNode
        sim = [Parameter('use_sim_time', value=True)]
        self.hw = HwSimNode(context=context, overrides={'mode': mode, **(hw_overrides or {})})
        self.walking = WalkingLayerNode(context=context, parameter_overrides=sim)
        self.odom = LegOdometryNode(context=context, parameter_overrides=sim)
        self.ex = MultiThreadedExecutor(num_threads=threads, context=context)
        self.ex.add_node(self.walking)
        self.ex.add_node(self.odom)
        self._thread = threading.Thread(target=self._spin_others, name='walking+odometry', daemon=True)
        self.error = None
        self._stopping = False

    def _spin_others(self):
        try:
            self.ex.spin()
        except Exception as e:
            # ExternalShutdownException at shutdown is normal, and so is a handle the executor's own shutdown
            # destroyed under a spin_once still running in this thread (InvalidHandle)
            if self.hw.context.ok() and not self._stopping:
                self.error = e
                self.hw.request_stop()

    def run(self):
        self._thread.start()
        try:
            self.hw.spin()
        finally:
            self._stopping = True
            self.ex.shutdown(timeout_sec=1.0)
            self._thread.join(timeout=2.0)
        if self.error is not None:
            raise self.error

    def stop(self):
        self.hw.request_stop()

    def close(self):
        for n in (self.walking, self.odom, self.hw):
            close = getattr(n, 'close', None)
            if callable(close):
                close()
            n.destroy_node()


def main(argv=None) -> int:
    import rclpy
    from crawler_bringup.bringup import split_ros_args
    from crawler_hw_sim.loop import MODES
    from crawler_msgs_py.node_utils import ParameterError, StopSignals, init_without_signal_handlers
    argv = sys.argv[1:] if argv is None else list(argv)
    own, ros_args = split_ros_args(argv)
    p = argparse.ArgumentParser(prog='crawler-composition', description=__doc__.split('\n')[0])
    p.add_argument('--mode', choices=MODES, default='paced')
    p.add_argument('--hw', action='append', metavar='KEY=VALUE', help='hw_sim parameter (repeatable)')
    a = p.parse_args(own)
    try:
        hw = parse_hw(a.hw)
    except ValueError as e:
        print(f'[composition] ERROR: {e}', file=sys.stderr)
        return 2
    init_without_signal_handlers(['composition', '--ros-args', *ros_args] if ros_args else None)
    g = None
    code = 0
    signals = StopSignals()
    try:
        with signals:
            g = ComposedGraph(mode=a.mode, hw_overrides=hw)
            signals.on_stop = g.stop
            if not signals.event.is_set():
                g.run()
    except ParameterError as e:
        print(f'[ERROR] {e}', file=sys.stderr)
        code = 2
    except KeyboardInterrupt:
        pass
    finally:
        if g is not None:
            g.close()
        rclpy.try_shutdown()
    return code


if __name__ == '__main__':
    sys.exit(main())
