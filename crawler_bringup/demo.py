"""demo (what `make demo` runs): a headless run of the full graph on a short course, recorded, then a report.

    crawler-demo [--out demo_output] [--course demo_course] [--terrain type=step,height_m=0.03,distance_m=0.55]
                 [--duration S] [--gif-frames 48] [--docs-img docs/img]

The three nodes (hw_sim in lockstep mode, walking_layer, leg_odometry), the bag recorder and the command timeline
run in ONE process and one executor (rclpy's EventsExecutor; no discovery races; lockstep makes the result
independent of the machine's speed and load, up to the sim step at which a command of the timeline lands). The course (params/commands/demo_course.yaml): flat walk, a turn on the spot and back, over a
3 cm step, front-left leg lost, then recovered. Progress is printed while it runs. Output in ``--out``:
``bag/`` (MCAP, every contract topic, robot_description, /tf_static and /tf for Foxglove), ``report.md``, ``gait_diagram.png``, ``trajectory.png``,
``odometry_errors.json``, ``frame_*.png`` and ``robot.gif`` (PyBullet ER_TINY_RENDERER, DIRECT mode).
"""
import argparse
import os
import shutil
import sys
import time
from pathlib import Path

DEFAULT_TERRAIN = 'type=step,height_m=0.03,distance_m=0.55'
# odom, odom/stage1 and ground_truth/odom at 100 Hz in the demo: every 1 kHz message costs the one executor an
# event per reader (about 40 us each); the report interpolates ground truth at the odom stamps, and a 10 ms grid
# keeps its per-segment errors and trajectories (the estimator still runs every sample)
DEMO_ESTIMATE_PERIOD_S = 0.01
GENERATED = ('report.md', 'gait_diagram.png', 'trajectory.png', 'odometry_errors.json', 'robot.gif')


def parse_terrain(text: str) -> dict:
    from crawler_hw_sim.config import parse_terrain as parse
    return parse(text)


def _clean(out: Path):
    """Remove what a previous demo wrote (the bag directory must not exist for the writer)."""
    shutil.rmtree(out / 'bag', ignore_errors=True)
    for name in GENERATED:
        (out / name).unlink(missing_ok=True)
    for f in out.glob('frame_*.png'):
        f.unlink()


class InProcessGraph:
    """hw_sim (lockstep), walking_layer, leg_odometry, and optionally bag_record and command_script, as nodes of
    one context and ONE executor. Used by the demo and the graph tests.

    Lockstep makes the emulator wait for the walking layer's answer to each sample; after every step ``step_hook``
    also spins until the odometry and the recorder have taken that sample, so nothing queues up beyond the
    subscription depth (a single executor serves one callback per spin_once) and the run is lossless whatever the
    machine's load.
    """

    def __init__(self, ctx, terrain: dict = None, timeline=None, bag_dir=None, mode: str = 'lockstep',
                 walking: bool = True, odometry: bool = True, hw_overrides: dict = None, log=print,
                 executor: str = 'events', odometry_overrides: dict = None):
        from crawler_hw_sim.node import HwSimNode
        from .bag_common import make_executor
        self.ctx = ctx
        self.log = log
        overrides = {'mode': mode, **{f'terrain.{k}': v for k, v in (terrain or {}).items()},
                     **(hw_overrides or {})}
        self.hw = HwSimNode(context=ctx, overrides=overrides)
        self.ex = make_executor(ctx, executor)
        self.ex.add_node(self.hw)
        self.walking = self.start_walking() if walking else None
        self.odom = None
        if odometry:
            from crawler_odometry.node import LegOdometryNode
            from rclpy.parameter import Parameter
            extra = [Parameter(k, value=v) for k, v in (odometry_overrides or {}).items()]
            self.odom = self._add(LegOdometryNode(context=ctx, parameter_overrides=self._sim_time() + extra))
        self.rec = None
        if bag_dir is not None:
            from .bag_record import BagRecorder
            # synchronous writes: in one process with the other nodes a writer thread only adds GIL hand-offs
            # /tf and /tf_static derived from odom and joint_states: Foxglove shows the robot walking in the bag
            self.rec = self._add(BagRecorder(bag_dir, context=ctx, log=log, threaded=False, derive_tf=True))
        self.cmds = None
        if timeline is not None:
            from .command_script import make_node
            self.cmds = self._add(make_node(timeline, context=ctx, log=log))
        self.spins = 0

    @staticmethod
    def _sim_time():
        from rclpy.parameter import Parameter
        return [Parameter('use_sim_time', value=True)]

    def _add(self, node):
        self.ex.add_node(node)
        return node

    def start_walking(self):
        try:
            from crawler_walking.node import WalkingLayerNode
        except ImportError as e:
            raise RuntimeError(f'the walking layer node is not available ({e})') from None
        self.walking = self._add(WalkingLayerNode(context=self.ctx, parameter_overrides=self._sim_time()))
        return self.walking

    def stop_walking(self):
        """Destroy the walking layer node (as if its process died)."""
        if self.walking is not None:
            self.ex.remove_node(self.walking)
            # EventsExecutor may still hold events of the removed node: let them run while it is alive
            self.spin_for(0.05)
            close = getattr(self.walking, 'close', None)
            if callable(close):
                close()
            self.walking.destroy_node()
            self.walking = None

    @property
    def nodes(self):
        return [n for n in (self.hw, self.walking, self.odom, self.rec, self.cmds) if n is not None]

    @property
    def t(self) -> float:
        return self.hw.emu.time_s

    def wait_ready(self, timeout_s: float = 15.0):
        """Spin until the recorder subscribed to the main topics and the subscriptions matched."""
        from crawler_msgs_py.layout import Topics
        if self.rec is not None:
            wanted = {self.rec._resolve(t) for t in (Topics.JOINT_STATES, Topics.GROUND_TRUTH, Topics.CLOCK)}
            if self.odom is not None:
                wanted.add(self.rec._resolve(Topics.ODOM))
            if self.walking is not None:
                wanted |= {self.rec._resolve(Topics.GAIT_STATE), self.rec._resolve(Topics.JOINT_COMMANDS)}
            t_end = time.monotonic() + timeout_s
            while not wanted <= set(self.rec.recording) and time.monotonic() < t_end:
                self.ex.spin_once(timeout_sec=0.05)
                self.rec.discover()
            missing = wanted - set(self.rec.recording)
            if missing:
                raise RuntimeError(f'graph incomplete after {timeout_s:.0f} s: nothing publishes {sorted(missing)}')
        t_end = time.monotonic() + 0.5      # reliable readers match their writers
        while time.monotonic() < t_end:
            self.ex.spin_once(timeout_sec=0.01)

    def _consumers_behind(self, n: int) -> bool:
        if self.odom is not None and self.odom.n_updates < n:
            return True
        return self.rec is not None and self.rec.received.get('/joint_states', n) < n

    def step_hook(self):
        n = self.hw.emu.stats['steps'] + 1     # samples published so far (reset sample included)
        for _ in range(100):
            if not self._consumers_behind(n):
                break
            self.ex.spin_once(timeout_sec=0.0)
            self.spins += 1

    def run_until(self, t_end_s: float, progress=None):
        """Run the emulator loop until sim time t_end_s; ``progress()`` is called after every step."""
        def until():
            self.step_hook()
            if progress is not None:
                progress()
            return self.hw.emu.time_s >= t_end_s - 1e-9
        self.hw.spin(executor=self.ex, until=until)

    def spin_for(self, wall_s: float):
        t_end = time.monotonic() + wall_s
        while time.monotonic() < t_end:
            self.ex.spin_once(timeout_sec=0.005)

    def drain(self, max_wall_s: float = 10.0):
        """Spin until no more messages reach the recorder (everything published is in the bag)."""
        if self.rec is None:
            return
        t_end = time.monotonic() + max_wall_s
        while time.monotonic() < t_end:
            before = sum(self.rec.received.values())
            self.spin_for(0.1)
            if sum(self.rec.received.values()) == before:
                break

    def close(self):
        counts = self.rec.close() if self.rec is not None else {}
        nodes = self.nodes
        for n in nodes:
            self.ex.remove_node(n)
        self.spin_for(0.05)    # pending events of the removed nodes run before the nodes go away
        for n in nodes:
            close = getattr(n, 'close', None)
            if callable(close) and n is not self.rec:
                close()
            n.destroy_node()
        return counts


def run_course(args, log=print) -> dict:
    import rclpy
    from .command_script import CommandTimeline
    os.environ.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
    timeline = CommandTimeline.load(args.course)
    duration = args.duration or timeline.end_s
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    _clean(out)
    terrain = parse_terrain(args.terrain)
    ctx = rclpy.Context()
    # own domain (LOCALHOST discovery): other graphs on this machine never mix into the demo's bag
    domain = int(os.environ.get('ROS_DOMAIN_ID', '') or 1 + os.getpid() % 200)
    rclpy.init(context=ctx, domain_id=domain)
    g = None
    wall0 = time.monotonic()
    try:
        g = InProcessGraph(ctx, terrain, timeline, out / 'bag', log=log,
                           hw_overrides={'ground_truth_every_n': round(DEMO_ESTIMATE_PERIOD_S / 1e-3)},
                           odometry_overrides={'odom_period_s': DEMO_ESTIMATE_PERIOD_S})
        g.wait_ready()
        log(f'[demo] course {timeline.name}: {duration:.1f} s of sim time, terrain {terrain}, lockstep')
        state = {'last': time.monotonic(), 'wall0': time.monotonic(), 'cpu0': time.process_time()}

        def progress(final=False):
            now = time.monotonic()
            if final or now - state['last'] >= 2.0:       # every 2 s of wall time, and once at the end
                state['last'] = now
                t = g.t
                gt = g.hw.emu.ground_truth()['position']
                cmd, _, lost = timeline.state_at(t)
                rtf = t / max(1e-9, now - state['wall0'])
                log(f'[demo] t = {t:5.1f} / {duration:.0f} s  x = {gt[0]:+.3f} m  y = {gt[1]:+.3f} m  '
                    f'z = {gt[2]:.3f} m  cmd = ({cmd[0]:.2f}, {cmd[1]:.2f}, {cmd[2]:.2f})  '
                    f'lost = {",".join(lost) or "-"}  recorded {sum(g.rec.written.values())} msgs  '
                    f'({rtf:.2f} x real time)')
        g.run_until(duration, progress)
        sim_wall = time.monotonic() - state['wall0']
        sim_cpu = time.process_time() - state['cpu0']
        progress(final=True)
        g.drain()
        stats = {'sim_s': g.t, 'wall_s': sim_wall, 'cpu_s': sim_cpu, 'late_commands': g.hw.loop_stats.get('late_commands', 0)}
        stats['counts'] = g.close()
        g = None
    finally:
        if g is not None:
            g.close()
        if ctx.ok():
            rclpy.shutdown(context=ctx)
    stats['total_wall_s'] = time.monotonic() - wall0
    stats['timeline'] = timeline
    stats['terrain'] = terrain
    return stats


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog='crawler-demo', description=__doc__.split('\n')[0],
                                formatter_class=argparse.RawDescriptionHelpFormatter, epilog=__doc__)
    p.add_argument('--out', default='demo_output', help='report folder (default demo_output)')
    p.add_argument('--course', default='demo_course', help='command timeline (params/commands/<name>.yaml)')
    p.add_argument('--terrain', default=DEFAULT_TERRAIN, help=f'hw_sim terrain (default {DEFAULT_TERRAIN})')
    p.add_argument('--duration', type=float, default=0.0, help='sim seconds (default: the course end)')
    p.add_argument('--gif-frames', type=int, default=48, help='frames of robot.gif (0 = no GIF)')
    p.add_argument('--docs-img', default='', help='also copy the main pictures to DIR/demo_*.png')
    args = p.parse_args(argv)
    try:
        parse_terrain(args.terrain)
    except ValueError as e:
        p.error(str(e))
    from .report import Segment, load_bag, write_report
    t_start = time.monotonic()
    try:
        stats = run_course(args)
    except Exception as e:
        print(f'[demo] ERROR: {type(e).__name__}: {e}', file=sys.stderr)
        return 1
    out = Path(args.out)
    tl = stats['timeline']
    print(f'[demo] simulated {stats["sim_s"]:.1f} s in {stats["wall_s"]:.1f} s wall '
          f'({stats["sim_s"] / max(stats["wall_s"], 1e-9):.2f} x real time; process CPU '
          f'{stats["cpu_s"] / max(stats["sim_s"] * 1e3, 1e-9) * 1e6:.0f} us per 1 ms step); bag: {out / "bag"}')
    print('[demo] writing the report (plots, error table, PyBullet frames)')
    data = load_bag(out / 'bag')
    segments = [Segment(n, t0, t1) for n, t0, t1 in tl.segments]
    notes = [f'Headless demo of the full graph (hw_sim lockstep, walking_layer, leg_odometry, bag_record, '
             f'command_script in one process), course `{tl.name}`, terrain `{stats["terrain"]}`.',
             '',
             f'Simulated {stats["sim_s"]:.1f} s in {stats["wall_s"]:.1f} s of wall time '
             f'({stats["sim_s"] / max(stats["wall_s"], 1e-9):.2f} x real time); late commands '
             f'(lockstep timeouts): {stats["late_commands"]}.']
    report = write_report(data, out, segments, stats['terrain'], title='Crawler demo', notes=notes,
                          gif_frames=args.gif_frames)
    if args.docs_img:
        d = Path(args.docs_img)
        d.mkdir(parents=True, exist_ok=True)
        shutil.copy(out / 'gait_diagram.png', d / 'demo_gait_diagram.png')
        shutil.copy(out / 'trajectory.png', d / 'demo_trajectory.png')
        frames = sorted(out.glob('frame_*.png'))
        chosen = [f for f in frames if any(k in f.name for k in ('flat', 'step', 'leg_loss'))] or frames[:3]
        for f in chosen:
            shutil.copy(f, d / f'demo_{f.name}')
    print(f'[demo] report: {report} (total {time.monotonic() - t_start:.0f} s wall)')
    return 0


if __name__ == '__main__':
    sys.exit(main())
