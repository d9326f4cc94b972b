"""bringup: command lines (parameter files, use_sim_time, mode, terrain, --ros-args), output prefixed by node
name, everything stopped when one process dies (and which one is said), clean stop on request."""
import io
import sys
import threading
import time

import pytest

from crawler_bringup.bringup import ProcessSpec, build_specs, main, run, split_ros_args, terrain_overrides


def _params(argv):
    """{node section params} merged from every --params-file of a command line, in order (last wins)."""
    import yaml
    from crawler_description.paths import flatten
    files = [argv[i + 1] for i, a in enumerate(argv) if a == '--params-file']
    name = argv[argv.index('-r') + 1].split(':=')[1]
    out = {}
    for f in files:
        doc = yaml.safe_load(open(f)) or {}
        for key, sec in doc.items():
            if key in ('/**', name, f'/{name}', f'/**/{name}'):
                out.update(flatten(sec.get('ros__parameters', {})))
    nested = {}
    for k, v in out.items():     # back to nested dicts for readable asserts
        d = nested
        for part in k.split('.')[:-1]:
            d = d.setdefault(part, {})
        d[k.split('.')[-1]] = v
    return nested, files


def test_specs_carry_param_files_sim_time_mode_and_passthrough(tmp_path):
    specs = {s.name: s.argv for s in build_specs('lockstep', terrain='type=step,height_m=0.05',
                                                 ros_args=['-r', '__ns:=/c'], overrides_dir=tmp_path)}
    assert set(specs) == {'hw_sim', 'walking_layer', 'leg_odometry'}
    hw, files = _params(specs['hw_sim'])
    assert any(f.endswith('robot.yaml') for f in files) and any(f.endswith('hw_sim.yaml') for f in files)
    assert hw['mode'] == 'lockstep', 'the override must beat hw_sim.yaml (mode: realtime)'
    assert hw['terrain']['type'] == 'step' and hw['terrain']['height_m'] == 0.05
    assert 'use_sim_time' not in hw, 'the emulator is the clock: never use_sim_time'
    for n in ('walking_layer', 'leg_odometry'):
        p, files = _params(specs[n])
        assert p['use_sim_time'] is True and any(f.endswith('robot.yaml') for f in files), n
        assert ' '.join(specs[n]).endswith('-r __ns:=/c'), '--ros-args passthrough must come last'
    assert any(f.endswith('odometry.yaml') for f in _params(specs['leg_odometry'])[1])


def test_terrain_and_ros_args_parsing():
    assert terrain_overrides('step') == {'terrain.type': 'step'}
    assert terrain_overrides({'type': 'slope', 'angle_deg': 10}) == {'terrain.type': 'slope',
                                                                    'terrain.angle_deg': 10}
    with pytest.raises(ValueError):
        terrain_overrides('type=step,oops')
    assert split_ros_args(['--mode', 'fast', '--ros-args', '-p', 'a:=1']) == (['--mode', 'fast'], ['-p', 'a:=1'])
    assert split_ros_args(['--ros-args', '-p', 'a:=1', '--', '--mode', 'x']) == (['--mode', 'x'], ['-p', 'a:=1'])


def test_scenarios_become_overrides_and_a_timeline(tmp_path, capsys):
    specs = {s.name: s.argv for s in build_specs(scenario='step_up_4cm', overrides_dir=tmp_path)}
    hw, _ = _params(specs['hw_sim'])
    assert {k: hw['terrain'][k] for k in ('type', 'height_m', 'distance_m')} == \
        {'type': 'step', 'height_m': 0.04, 'distance_m': 0.25}
    specs = {s.name: s.argv for s in build_specs(scenario='leg_loss_L1', overrides_dir=tmp_path)}
    import yaml
    last = yaml.safe_load(open(_params(specs['walking_layer'])[1][-1]))
    assert last == {'/**/walking_layer': {'ros__parameters': {'use_sim_time': True,
                                                              'leg_loss': {'disable_reflexes': True}}}}, last
    g = tmp_path / 'p.yaml'
    g.write_text('hw_sim:\n  ros__parameters:\n    mode: fast\n')
    specs = {s.name: ' '.join(s.argv) for s in build_specs(scenario=g, overrides_dir=tmp_path)}
    assert all(f'--params-file {g}' in a for a in specs.values()), 'a ROS param file goes to every node'
    assert main(['--scenario', 'leg_loss_L1', '--dry-run']) == 0
    assert 'command_script' in capsys.readouterr().out, 'a scenario with commands must also run command_script'
    assert main(['--scenario', 'does_not_exist', '--dry-run']) == 2
    assert 'not found' in capsys.readouterr().err


def _py(code):
    return [sys.executable, '-u', '-c', code]


def test_one_node_dying_stops_all_and_says_which():
    out = io.StringIO()
    specs = [ProcessSpec('alpha', _py('import time\nprint("alpha up")\nwhile True: time.sleep(0.1)')),
             ProcessSpec('beta', _py('import time, sys\nprint("beta up")\ntime.sleep(0.5)\nsys.exit(3)'))]
    t0 = time.monotonic()
    code = run(specs, out)
    text = out.getvalue()
    assert code == 3, f'bringup must exit with the code of the node that died:\n{text}'
    assert '[alpha  ] alpha up' in text and '[beta   ] beta up' in text, f'output not prefixed:\n{text}'
    assert 'beta exited with code 3' in text, text
    assert time.monotonic() - t0 < 30
    assert 'alpha (' in text.split('stopped:')[-1], 'the surviving node must be stopped too'


def test_stop_request_stops_every_node_cleanly():
    out = io.StringIO()
    code = ('import signal, sys, time\n'
            'try:\n    print("ready")\n    time.sleep(60)\n'
            'except KeyboardInterrupt:\n    print("clean shutdown")\n    sys.exit(0)\n')
    specs = [ProcessSpec('n1', _py(code)), ProcessSpec('n2', _py(code))]
    stop = threading.Event()
    threading.Timer(1.5, stop.set).start()
    assert run(specs, out, stop_event=stop) == 0
    text = out.getvalue()
    assert text.count('clean shutdown') == 2, f'nodes must get SIGINT (Ctrl-C) and shut down:\n{text}'
    assert 'n1 (0)' in text and 'n2 (0)' in text


def test_launch_file_is_bringup_without_launch_ros(tmp_path):
    """launch/crawler.launch.py (`launch` is not importable here) starts crawler-bringup's processes
    (graph_specs: same nodes, files, mode default, priorities, recorder first and the nodes once it is ready), imports nothing of
    launch_ros (its composition_interfaces is missing from the PyPI wheels), shuts the graph down when a node
    exits and removes its generated files at shutdown."""
    import ast
    from pathlib import Path
    from crawler_bringup.bringup import graph_specs
    src = (Path(__file__).resolve().parent.parent / 'launch' / 'crawler.launch.py').read_text()
    tree = ast.parse(src)
    imported = {n.module for n in ast.walk(tree) if isinstance(n, ast.ImportFrom)}
    imported |= {a.name for n in ast.walk(tree) if isinstance(n, ast.Import) for a in n.names}
    assert not any(m and m.startswith('launch_ros') for m in imported), f'launch file imports launch_ros: {imported}'
    assert 'crawler_bringup.bringup' in imported and 'graph_specs' in src, 'launch file must use bringup.graph_specs'
    for needed in ('OnProcessExit', 'OnShutdown', 'rmtree', 'start_after', 'crawler-bringup'):
        assert needed in src, f'launch file lacks {needed}'
    specs = {s.name: s for s in graph_specs('realtime', record=str(tmp_path / 'bag'), overrides_dir=tmp_path)}
    assert set(specs) == {'hw_sim', 'walking_layer', 'leg_odometry', 'bag_record'}
    from crawler_bringup.bag_record import READY_TEXT
    from crawler_bringup.bringup import BAG_RECORD_READY
    assert BAG_RECORD_READY == ('bag_record', READY_TEXT), 'bringup waits for a line bag_record does not print'
    order = [s.name for s in graph_specs('realtime', record=str(tmp_path / 'bag'), overrides_dir=tmp_path)]
    assert order[0] == 'bag_record' and specs['bag_record'].start_after is None, \
        f'the recorder must start first (it needs seconds to subscribe), got {order}'
    for name in ('hw_sim', 'walking_layer', 'leg_odometry'):
        assert specs[name].start_after == BAG_RECORD_READY, f'{name} must start once the recorder is ready'
    assert any('walking_layer_priority' in a for a in specs['walking_layer'].argv), 'realtime priorities missing'
    import inspect
    from crawler_bringup.bag_record import BagRecorder
    from crawler_bringup.bringup import BAG_RECORD_NODE
    assert inspect.signature(BagRecorder).parameters['node_name'].default == BAG_RECORD_NODE, \
        'bringup names a recorder node that bag_record does not create'
    assert f'start_after_subscribers:={BAG_RECORD_NODE}' in specs['hw_sim'].argv, \
        'hw_sim must wait for the recorder to read joint_states before its first sample'


@pytest.mark.ros
def test_real_graph_starts_prefixes_and_stops_when_a_node_is_killed(ros_context):
    """The three real nodes under crawler-bringup (lockstep): all come up, output is prefixed, SIGKILL of the
    walking layer makes bringup say so, stop hw_sim and leg_odometry, and exit 128 + 9."""
    import os
    import re
    import signal as sig
    import subprocess
    from pathlib import Path
    pytest.importorskip('crawler_walking.node')
    root = Path(__file__).resolve().parent.parent
    env = dict(os.environ, ROS_DOMAIN_ID=str(ros_context.get_domain_id()),
               PYTHONPATH=str(root) + os.pathsep + os.environ.get('PYTHONPATH', ''))
    p = subprocess.Popen([sys.executable, '-m', 'crawler_bringup.bringup', '--mode', 'lockstep'], cwd=root,
                         env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    lines, pids = [], {}
    try:
        t_end = time.monotonic() + 90
        ready = set()
        while len(ready) < 3 and time.monotonic() < t_end:
            line = p.stdout.readline()
            if not line:
                break
            lines.append(line)
            m = re.search(r'started (\w+) \(pid (\d+)\)', line)
            if m:
                pids[m.group(1)] = int(m.group(2))
            for n in ('hw_sim', 'walking_layer', 'leg_odometry'):
                if line.startswith(f'[{n}') and 'ready' in line:
                    ready.add(n)
        assert ready == {'hw_sim', 'walking_layer', 'leg_odometry'}, ''.join(lines)
        os.kill(pids['walking_layer'], sig.SIGKILL)
        out, _ = p.communicate(timeout=60)
        lines.append(out)
    finally:
        if p.poll() is None:
            p.kill()
            p.wait()
    text = ''.join(lines)
    assert 'walking_layer was killed by SIGKILL: stopping the others' in text, text
    assert p.returncode == 128 + 9, f'exit code {p.returncode}\n{text}'
    for n in ('hw_sim', 'leg_odometry'):
        with pytest.raises(ProcessLookupError):
            os.kill(pids[n], 0)
