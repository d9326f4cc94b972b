"""Runs every benchmark of bench/ and writes bench/results.md with what each printed (`make bench`).

Speed is measured here, never asserted in tests. Each script prints its own figures; this runner only collects
them, with the machine they were measured on.
"""
import datetime
import os
import platform
import subprocess
import sys
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
# Order: cheap single-component figures first, then the whole graph.
ORDER = ['coordinator_step.py', 'walking_step.py', 'odometry_step.py', 'hw_sim_rate.py', 'graph_realtime.py']


def main(argv=None):
    scripts = [HERE / n for n in ORDER if (HERE / n).is_file()]
    scripts += sorted(p for p in HERE.glob('*.py') if p.name not in ORDER and p.name != 'run_all.py')
    lines = ['# Benchmark results', '',
             f'Measured {datetime.datetime.now().isoformat(timespec="seconds")} on {platform.node()}: '
             f'{os.cpu_count()} cores, Python {platform.python_version()}, {platform.machine()}.', '']
    failed = 0
    for s in scripts:
        print(f'== {s.name}', flush=True)
        t0 = time.monotonic()
        proc = subprocess.run([sys.executable, str(s)], capture_output=True, text=True)
        wall = time.monotonic() - t0
        print(proc.stdout, end='')
        if proc.returncode != 0:
            failed += 1
            print(proc.stderr[-3000:], file=sys.stderr)
        lines += [f'## {s.name}', '', f'exit code {proc.returncode}, wall time {wall:.1f} s', '', '```',
                  proc.stdout.rstrip() or '(no output)', '```', '']
    (HERE / 'results.md').write_text('\n'.join(lines))
    print(f'wrote {HERE / "results.md"}')
    return 1 if failed else 0


if __name__ == '__main__':
    sys.exit(main())
