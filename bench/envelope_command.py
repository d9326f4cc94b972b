"""CPU cost of a cmd_vel inside vs outside the feasible velocity envelope (the walking layer's only thread).

For each leg set (intact, L1, L1+R1) times VelocityEnvelope.contains + scale_into and the whole
WalkingController.set_command for a command inside and one far outside, as thread CPU time per call
(``time.thread_time``, little affected by other jobs); the ratio outside / inside is the figure that matters
(an outside command must cost no more than an inside one). Speed is printed, never asserted.
Usage: .venv/bin/python bench/envelope_command.py [--n 300]
"""
import argparse
import sys
import time
import warnings
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from crawler_walking.controller import WalkingController  # noqa: E402

INSIDE, OUTSIDE = (0.02, 0.0, 0.0), (0.1, 0.1, 0.4)


def cpu_per_call(f, n):
    t = time.thread_time()
    for _ in range(n):
        f()
    return (time.thread_time() - t) / n * 1e6


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument('--n', type=int, default=300)
    a = ap.parse_args(argv)
    warnings.simplefilter('ignore')
    wc = WalkingController()
    print(f'{"lost":8} {"query in us":>12} {"query out us":>13} {"ratio":>6} {"set_command in us":>18} '
          f'{"out us":>8} {"ratio":>6}')
    for lost in ((), ('L1',), ('L1', 'R1')):
        wc.set_leg_loss(lost)
        env = wc.envelope
        q_in = cpu_per_call(lambda env=env: env.scale_into(*INSIDE), a.n)
        q_out = cpu_per_call(lambda env=env: env.scale_into(*OUTSIDE), a.n)
        c_in = cpu_per_call(lambda: wc.set_command(*INSIDE), a.n)
        c_out = cpu_per_call(lambda: wc.set_command(*OUTSIDE), a.n)
        print(f'{",".join(lost) or "none":8} {q_in:12.1f} {q_out:13.1f} {q_out / q_in:6.2f} {c_in:18.1f} '
              f'{c_out:8.1f} {c_out / c_in:6.2f}')


if __name__ == '__main__':
    main()
