"""bringup: start the whole graph (hw_sim, walking_layer, leg_odometry) as separate processes.

    crawler-bringup [--scenario NAME|FILE] [--terrain type=step,height_m=0.04]
                    [--mode paced|realtime|lockstep|fast]
                    [--only hw_sim,walking_layer] [--record BAG] [--commands FILE] [--ros-args ...]

- Each node runs as ``python -c 'from <module> import main; main()'`` with robot.yaml and its own parameter file
  (``crawler_description.paths.param_file``); walking_layer and leg_odometry run with use_sim_time (the emulator
  is the clock and never takes use_sim_time). Overrides (mode, terrain, use_sim_time, scenario values) go into a
  generated params file with the node's own section, given last: in rcl a node section of a params file wins
  over ``-p`` (wildcard) overrides, so ``-p mode:=lockstep`` would not beat hw_sim.yaml.
- ``--scenario``: a ROS 2 parameter file (node sections, ``ros__parameters``) is passed to every node with
  --params-file; a scenario of params/scenarios (the batch runner's format) gives its ``terrain`` to hw_sim and
  its ``walking`` section to walking_layer as ``-p`` overrides, and its commands / leg losses are played by a
  command_script process on sim time. ``--terrain k=v,...`` sets hw_sim's ``terrain.*`` parameters directly.
- Every output line is prefixed with the node name. Ctrl-C or SIGTERM stops all nodes (SIGINT, then SIGTERM after
  5 s, SIGKILL after 10 s); if one node dies, bringup says which one and with which exit code, stops the others
  and exits with that code.
- Arguments after ``--ros-args`` are passed to every node (e.g. ``--ros-args -r __ns:=/crawler``).
- Scheduling: in realtime mode walking_layer runs with ``realtime_priority: fifo`` (SCHED_FIFO below the
  emulator's loop: it must answer each 1 ms sample before other processes run) and leg_odometry with ``nice``
  (MODE_PRIORITIES; a node-section params file, e.g. via --scenario, changes them); in paced mode (the default)
  every node runs at nice -10, nothing SCHED_FIFO (hw_sim itself lowers ``fifo`` to nice in paced mode); in
  lockstep and fast mode all keep the normal priority. Every node spins rclpy's EventsExecutor (parameter ``executor``).
"""
import argparse
import os
import signal
import subprocess
import sys
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Dict, List, Optional, Sequence, Tuple

from crawler_description.paths import param_file, params_dir
from crawler_hw_sim.loop import MODES
from crawler_msgs_py.params import unflatten

NODES = ('hw_sim', 'walking_layer', 'leg_odometry')
MODULES = {'hw_sim': 'crawler_hw_sim.node', 'walking_layer': 'crawler_walking.node',
           'leg_odometry': 'crawler_odometry.node'}
PARAM_FILES = {'hw_sim': ('robot.yaml', 'hw_sim.yaml'),
               'walking_layer': ('robot.yaml', 'walking.yaml', 'walking_reflexes.yaml'),
               'leg_odometry': ('robot.yaml', 'odometry.yaml')}
USES_SIM_TIME = {'hw_sim': False, 'walking_layer': True, 'leg_odometry': True}
STOP_GRACE_S = 5.0
# Scheduling of the consumers when the emulator runs in realtime mode (node_utils.run_node's realtime_priority):
# the walking layer answers every 1 ms sample, so it preempts normal processes (SCHED_FIFO, below the emulator's
# loop); the odometry takes every sample through a deep queue and may lag, so it only gets nice -10. In lockstep
# and fast mode they keep the normal priority (fast mode would hand whole cores to SCHED_FIFO). In paced mode
# (the default) every node gets nice -10 and nothing SCHED_FIFO: the graph sleeps or waits between steps and owns
# no core, but on a loaded machine it gets the larger share (measured with load 14 on 2 cores: 0.07x real time
# at normal priority).
MODE_PRIORITIES = {'realtime': {'walking_layer': 'fifo', 'leg_odometry': 'nice'},
                   'paced': {'walking_layer': 'nice', 'leg_odometry': 'nice'}}
REALTIME_PRIORITIES = MODE_PRIORITIES['realtime']


def effective_mode(mode: Optional[str]) -> str:
    """The emulator's mode: the override, else hw_sim.yaml's, else the node's built-in default (paced)."""
    from crawler_hw_sim.config import DEFAULTS
    if mode:
        return mode
    try:
        from crawler_description.paths import load_ros_params
        return str(load_ros_params(param_file('hw_sim.yaml'), 'hw_sim').get('mode', DEFAULTS['mode']))
    except Exception:   # no or unreadable file: the node's default
        return DEFAULTS['mode']


@dataclass
class ProcessSpec:
    name: str
    argv: List[str]
    env: Dict[str, str] = field(default_factory=dict)
    # (process name, text): start when that process prints a line containing the text
    start_after: Optional[Tuple[str, str]] = None


HW_SIM_READY = ('hw_sim', 'hw_sim ready')   # the emulator's log line once its publishers (/clock) exist
# crawler_bringup.bag_record.READY_TEXT (not imported: bag_record imports rclpy), checked by a test
BAG_RECORD_READY = ('bag_record', '[bag_record] ready')
BAG_RECORD_NODE = 'bag_record'    # the recorder's node name (crawler_bringup.bag_record.BagRecorder)
RECORD_CLOCK_WAIT_S = 120    # wall seconds the recorder holds messages for hw_sim's /clock (slow start under load)


def node_param_files(name: str) -> List[Path]:
    """The parameter files of a node that exist in params/ (walking.yaml may be split while it is built)."""
    return [param_file(f) for f in PARAM_FILES[name] if param_file(f).is_file()]


def scenario_path(path_or_name) -> Path:
    p = Path(path_or_name)
    if p.is_file():
        return p
    for cand in (params_dir() / 'scenarios' / p.name, params_dir() / 'scenarios' / f'{p.name}.yaml'):
        if cand.is_file():
            return cand
    raise FileNotFoundError(f'scenario {path_or_name!r} not found (nor in {params_dir() / "scenarios"})')


def _load_yaml(p):
    import yaml
    with open(p) as f:
        return yaml.safe_load(f) or {}


def scenario_has_commands(path_or_name) -> bool:
    from .command_script import CommandTimeline
    return CommandTimeline.is_scenario(_load_yaml(scenario_path(path_or_name)))


def scenario_overrides(path_or_name) -> Tuple[Dict[str, dict], List[str]]:
    """({node: {param: value}}, extra params files) for a scenario (see the module doc for the two shapes)."""
    from crawler_description.paths import flatten
    p = scenario_path(path_or_name)
    doc = _load_yaml(p)
    if not isinstance(doc, dict):
        raise ValueError(f'scenario {p}: expected a mapping')
    out: Dict[str, dict] = {n: {} for n in NODES}
    if any(isinstance(v, dict) and 'ros__parameters' in v for v in doc.values()):
        return out, [str(p)]
    if isinstance(doc.get('terrain'), dict):
        out['hw_sim'].update(terrain_overrides(doc['terrain']))
    for n in NODES:
        # the scenario format of the batch runner names the walking layer's section `walking`
        sec = doc.get(n) or doc.get({'walking_layer': 'walking', 'leg_odometry': 'odometry'}.get(n, n))
        if isinstance(sec, dict):
            out[n].update(flatten(sec))
    return out, []


def terrain_overrides(terrain) -> Dict[str, object]:
    """{'type': 'step', 'height_m': 0.04} or 'type=step,height_m=0.04' (or just 'step') -> hw_sim parameters
    {'terrain.type': 'step', 'terrain.height_m': 0.04}."""
    from crawler_hw_sim.config import parse_terrain
    terrain = parse_terrain(terrain)
    return {f'terrain.{k}': v for k, v in terrain.items()}


def write_overrides(name: str, params: dict, directory: Path, suffix: str = 'overrides') -> Path:
    """A params file with the node's own section, given last: rcl lets a node section of a file win over
    ``-p`` wildcard overrides, so mode/terrain/use_sim_time must travel this way to beat hw_sim.yaml."""
    import yaml
    directory.mkdir(parents=True, exist_ok=True)
    path = directory / f'{name}_{suffix}.yaml'
    # '/**/<name>': the node in any namespace (a `-r __ns:=...` passthrough must not lose the overrides)
    path.write_text(yaml.safe_dump({f'/**/{name}': {'ros__parameters': unflatten(params)}}, sort_keys=False))
    return path


def build_specs(mode: Optional[str] = None, scenario=None, terrain=None, only: Sequence[str] = NODES,
                ros_args: Sequence[str] = (), python: str = sys.executable,
                overrides_dir: Optional[Path] = None) -> List[ProcessSpec]:
    import tempfile
    overrides, extra_files = scenario_overrides(scenario) if scenario else ({n: {} for n in NODES}, [])
    if mode:
        overrides['hw_sim']['mode'] = mode
    if terrain:
        overrides['hw_sim'].update(terrain_overrides(terrain))
    for n in NODES:
        if USES_SIM_TIME[n]:
            overrides[n]['use_sim_time'] = True
    priorities = MODE_PRIORITIES.get(effective_mode(overrides['hw_sim'].get('mode')), {})
    odir = Path(overrides_dir) if overrides_dir else Path(tempfile.mkdtemp(prefix='crawler_bringup_'))
    specs = []
    for name in NODES:
        if name not in only:
            continue
        code = (f'import sys; from {MODULES[name]} import main; '
                f'sys.exit(main() or 0)')
        argv = [python, '-c', code, '--ros-args', '-r', f'__node:={name}']
        files = node_param_files(name)
        if name in priorities:
            # a defaults file of its own, before the scenario's files and the overrides: those may change it
            files.append(write_overrides(name, {'realtime_priority': priorities[name]}, odir, suffix='priority'))
        for pf in [*files, *extra_files]:
            argv += ['--params-file', str(pf)]
        if overrides[name]:
            argv += ['--params-file', str(write_overrides(name, overrides[name], odir))]
        argv += list(ros_args)
        specs.append(ProcessSpec(name, argv, {'PYTHONUNBUFFERED': '1'}))
    return specs


class ProcessGroup:
    """Runs the processes, prefixes their output, and stops them all together."""

    def __init__(self, specs: Sequence[ProcessSpec], out=None, cwd=None):
        self.specs = list(specs)
        self.out = out or sys.stdout
        self.cwd = cwd
        self.procs: Dict[str, subprocess.Popen] = {}
        self._threads: List[threading.Thread] = []
        self._print_lock = threading.Lock()
        self._start_lock = threading.Lock()
        self.stopping = False
        self.width = max([len('bringup')] + [len(s.name) for s in self.specs])

    def say(self, name: str, line: str):
        with self._print_lock:
            self.out.write(f'[{name:<{self.width}}] {line}\n')
            self.out.flush()

    def start(self):
        for s in self.specs:
            if s.start_after is None:
                self._start(s)

    def _start(self, s: ProcessSpec):
        env = dict(os.environ)
        env.update(s.env)
        # Own session: a terminal Ctrl-C reaches bringup only, which stops the nodes in order.
        p = subprocess.Popen(s.argv, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, env=env, cwd=self.cwd,
                             start_new_session=True, bufsize=1, text=True, errors='replace',
                             preexec_fn=_die_with_parent)
        self.procs[s.name] = p
        t = threading.Thread(target=self._pump, args=(s.name, p), daemon=True)
        t.start()
        self._threads.append(t)
        self.say('bringup', f'started {s.name} (pid {p.pid})')

    def _pump(self, name, p):
        waiting = [s for s in self.specs if s.start_after and s.start_after[0] == name]
        for line in p.stdout:
            self.say(name, line.rstrip('\n'))
            for s in [s for s in waiting if s.start_after[1] in line]:
                waiting.remove(s)
                with self._start_lock:
                    if not self.stopping:
                        self._start(s)

    def first_exited(self) -> Optional[str]:
        for name, p in self.procs.items():
            if p.poll() is not None:
                return name
        return None

    def stop(self, grace_s: float = STOP_GRACE_S) -> Dict[str, int]:
        """SIGINT to every live process, SIGTERM after ``grace_s``, SIGKILL after 2 x ``grace_s``. The emulator
        first (no new samples, so the last one still gets its answer), the recorder last, once the others are
        gone: stopped together, it lost the last ~80 ms of some topics."""
        with self._start_lock:
            self.stopping = True
        first = [n for n in self.procs if n == HW_SIM_READY[0]]
        last = [n for n in self.procs if n == BAG_RECORD_READY[0]]
        self._stop_live(first, grace_s)
        self._stop_live([n for n in self.procs if n not in first + last], grace_s)
        self._stop_live(last, grace_s)
        for t in self._threads:
            t.join(timeout=1.0)
        return {n: p.returncode for n, p in self.procs.items()}

    def _stop_live(self, names, grace_s):
        live = {n: self.procs[n] for n in names if self.procs[n].poll() is None}
        for p in live.values():
            _signal(p, signal.SIGINT)
        t0 = time.monotonic()
        escalated = set()
        while any(p.poll() is None for p in live.values()):
            dt = time.monotonic() - t0
            for n, p in live.items():
                if p.poll() is not None:
                    continue
                if dt > 2 * grace_s and 'kill' not in escalated:
                    self.say('bringup', f'{n} did not stop: SIGKILL')
                    _signal(p, signal.SIGKILL)
                elif dt > grace_s and n not in escalated:
                    self.say('bringup', f'{n} did not stop on SIGINT: SIGTERM')
                    _signal(p, signal.SIGTERM)
                    escalated.add(n)
            if dt > 2 * grace_s:
                escalated.add('kill')
            time.sleep(0.05)


def _die_with_parent():
    """In the node's process before it starts: SIGINT back to its default (a shell starts background jobs, e.g.
    ``crawler-bringup &`` or a CI script, with SIGINT ignored, and the nodes would inherit that and ignore the stop
    request); and, on Linux, SIGTERM to the node if bringup itself is killed (SIGKILL leaves no chance to stop
    them)."""
    signal.signal(signal.SIGINT, signal.SIG_DFL)
    try:
        import ctypes
        ctypes.CDLL('libc.so.6', use_errno=True).prctl(1, signal.SIGTERM)   # PR_SET_PDEATHSIG = 1
    except Exception:
        pass


def _signal(p, sig):
    try:
        p.send_signal(sig)
    except ProcessLookupError:
        pass


def run(specs: Sequence[ProcessSpec], out=None, stop_event: Optional[threading.Event] = None) -> int:
    """Start, supervise, stop. Returns 0 after a requested stop, else the exit code of the node that died."""
    group = ProcessGroup(specs, out)
    stop_event = stop_event or threading.Event()
    code = 0
    group.start()
    try:
        while not stop_event.is_set():
            dead = group.first_exited()
            if dead is not None:
                rc = group.procs[dead].returncode
                if rc < 0:   # killed by a signal: shell convention 128 + signal number
                    group.say('bringup', f'{dead} was killed by {signal.Signals(-rc).name}: stopping the others')
                    code = 128 - rc
                else:
                    group.say('bringup', f'{dead} exited with code {rc}: stopping the others')
                    code = rc if rc != 0 else 1
                break
            stop_event.wait(0.1)
        else:
            group.say('bringup', 'stop requested: stopping all nodes')
    finally:
        codes = group.stop()
        group.say('bringup', 'stopped: ' + ', '.join(f'{n} ({c})' for n, c in codes.items()))
    return code


def split_ros_args(argv: Sequence[str]):
    argv = list(argv)
    if '--ros-args' in argv:
        i = argv.index('--ros-args')
        rest = argv[i + 1:]
        if '--' in rest:     # a ros-args block ends at a lone '--'
            j = rest.index('--')
            return argv[:i] + rest[j + 1:], rest[:j]
        return argv[:i], rest
    return argv, []


def main(argv=None) -> int:
    argv = sys.argv[1:] if argv is None else list(argv)
    own, ros_args = split_ros_args(argv)
    p = argparse.ArgumentParser(prog='crawler-bringup', description=__doc__.split('\n')[0],
                                formatter_class=argparse.RawDescriptionHelpFormatter, epilog=__doc__)
    p.add_argument('--scenario', help='scenario file or name in params/scenarios/')
    p.add_argument('--terrain', help='hw_sim terrain, e.g. "step" or "type=step,height_m=0.04,distance_m=0.3"')
    p.add_argument('--mode', choices=MODES, help='emulator mode (default: hw_sim.yaml, paced: lockstep capped at '
                   'the wall clock; realtime for latency work)')
    p.add_argument('--only', default=','.join(NODES), help=f'comma-separated subset of {",".join(NODES)}')
    p.add_argument('--record', metavar='BAG', help='also run bag_record into BAG (all contract topics)')
    p.add_argument('--commands', metavar='FILE', help='also run command_script FILE (a timeline on sim time)')
    p.add_argument('--dry-run', action='store_true', help='print the commands and exit')
    args = p.parse_args(own)
    from crawler_msgs_py.node_utils import ParameterError, strip_ros_args
    try:        # rcl's syntax of the arguments every node gets: one line here instead of one per node
        strip_ros_args(['crawler-bringup', '--ros-args', *ros_args] if ros_args else ['crawler-bringup'])
    except ParameterError as e:
        print(f'[bringup] ERROR: {e}', file=sys.stderr)
        return 2
    only = [n.strip() for n in args.only.split(',') if n.strip()]
    bad = [n for n in only if n not in NODES]
    if bad:
        print(f'[bringup] ERROR: unknown node(s) {bad}, expected {NODES}', file=sys.stderr)
        return 2
    import shutil
    import tempfile
    odir = Path(tempfile.mkdtemp(prefix='crawler_bringup_'))
    try:     # the overrides directory goes in every case (dry run, errors, stop)
        return _main(args, only, ros_args, odir)
    finally:
        shutil.rmtree(odir, ignore_errors=True)


def graph_specs(mode=None, scenario=None, terrain=None, only: Sequence[str] = NODES, ros_args: Sequence[str] = (),
                record: Optional[str] = None, commands: Optional[str] = None, python: str = sys.executable,
                overrides_dir: Optional[Path] = None) -> List[ProcessSpec]:
    """Every process of a run (the nodes, and the recorder / command player when asked), as crawler-bringup and
    launch/crawler.launch.py start them. With a recorder, it starts first and the nodes once it is ready
    (subscribed, type store loaded: seconds), so the bag starts with the first message of every topic; it holds
    messages for their /clock stamp until hw_sim is up (--clock-wait), never falling back to wall time. Started
    after hw_sim instead, it missed the first 2.7 s of the run (measured, paced mode)."""
    specs = build_specs(mode, scenario, terrain, only, ros_args, python, overrides_dir)
    tail = ['--ros-args', *ros_args] if ros_args else []
    env = {'PYTHONUNBUFFERED': '1'}
    if record:
        for s in specs:
            s.start_after = BAG_RECORD_READY
            if s.name == 'hw_sim':
                # "ready" is the recorder's own side: hw_sim also waits until it sees the recorder's reader
                s.argv += ['-p', f'start_after_subscribers:={BAG_RECORD_NODE}']
        specs.insert(0, ProcessSpec('bag_record', [python, '-m', 'crawler_bringup.bag_record', '-o', record,
                                                   '--clock-wait', str(RECORD_CLOCK_WAIT_S), *tail], env))
    if not commands and scenario and scenario_has_commands(scenario):
        commands = str(scenario_path(scenario))    # a batch-runner scenario: play its commands too
    if commands:
        specs.append(ProcessSpec('command_script', [python, '-m', 'crawler_bringup.command_script', commands,
                                                    '--hold', *tail], env))
    return specs


def _main(args, only, ros_args, odir: Path) -> int:
    try:
        specs = graph_specs(args.mode, args.scenario, args.terrain, only, ros_args, args.record, args.commands,
                            overrides_dir=odir)
    except (FileNotFoundError, ValueError) as e:
        print(f'[bringup] ERROR: {e}', file=sys.stderr)
        return 2
    if args.dry_run:
        for s in specs:
            print(f'{s.name}: {" ".join(s.argv)}' + (f'   (after {s.start_after[0]}: {s.start_after[1]!r})'
                                                      if s.start_after else ''))
        return 0
    stop = threading.Event()
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: stop.set())
    return run(specs, stop_event=stop)


if __name__ == '__main__':
    sys.exit(main())
