"""launch/crawler.launch.py under the real ROS 2 `launch` package (skipped where it cannot be imported, e.g. the
PyPI-only venv; run with the jazzy `launch` sources on PYTHONPATH): the graph comes up in paced mode, the recorder
starts first and the nodes once it is ready, Ctrl-C (SIGINT to the process group, as a terminal sends it) stops
every process cleanly, and no generated file is left in TMPDIR."""
import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
RUNNER = '''
import os, signal, sys, threading
from launch import LaunchService
from launch.actions import IncludeLaunchDescription
from launch.launch_description_sources import PythonLaunchDescriptionSource
ls = LaunchService()
ls.include_launch_description(IncludeLaunchDescription(PythonLaunchDescriptionSource(sys.argv[1]),
                                                       launch_arguments={'record': sys.argv[2]}.items()))
threading.Timer(float(sys.argv[3]), lambda: os.killpg(os.getpgid(0), signal.SIGINT)).start()
sys.exit(ls.run())
'''


@pytest.mark.ros
def test_launch_file_runs_the_graph_and_stops_cleanly(ros_context, tmp_path):
    pytest.importorskip('launch.actions', reason='the ROS 2 launch package is not importable here')
    tmp = tmp_path / 'tmp'
    tmp.mkdir()
    env = dict(os.environ, ROS_DOMAIN_ID=str(ros_context.get_domain_id()), TMPDIR=str(tmp),
               PYTHONPATH=str(ROOT) + os.pathsep + os.environ.get('PYTHONPATH', ''))
    out = subprocess.run([sys.executable, '-c', RUNNER, str(ROOT / 'launch' / 'crawler.launch.py'),
                          str(tmp_path / 'bag'), '20'], env=env, capture_output=True, text=True, timeout=120,
                         start_new_session=True)
    text = out.stdout + out.stderr
    assert out.returncode == 0, text[-3000:]
    assert 'mode paced' in text, f'paced must be the default:\n{text[-3000:]}'
    ready, hw = text.find('[bag_record] ready'), text.find('[hw_sim-')
    assert 0 <= ready < hw, f'hw_sim must start once the recorder is ready:\n{text[-3000:]}'
    for name in ('hw_sim', 'walking_layer', 'leg_odometry', 'bag_record'):
        assert f'[{name}-' in text and 'process has finished cleanly' in text.split(f'[INFO] [{name}-')[-1], \
            f'{name} did not finish cleanly:\n{text[-3000:]}'
    assert 'Traceback' not in text and 'FATAL' not in text, text[-3000:]
    assert not any(tmp.iterdir()), f'files left in TMPDIR: {list(tmp.iterdir())}'
