"""The leg odometry evaluation of a batch run in a second process: fed blocks of joint samples and of the walking
layer's gait state while the emulator and the walking layer step (2 cores), with the same result as
``evaluate_log`` on the whole log afterwards (tests/test_batch_parallel.py)."""
import time

import numpy as np

from crawler_odometry.metrics import json_safe

ODOMETRY_MODES = ('auto', 'process', 'inline')
ODOMETRY_BLOCK_STEPS = 250          # joint samples per message to the odometry process
# what the estimator consumes, sent while the loop runs: joint states and the columns of the walking layer's
# gait state (``crawler_odometry.evaluation.gait_state_rows``: phase, reflex flags, contact, applied command)
STREAMED = ('t', 'position', 'velocity', 'effort', 'phase', 'reflex', 'contact_est', 'cmd')


def concat_runs(parts):
    """Join the per-block outputs of ``run_estimator`` (same estimator object throughout) into the output
    of one call over the whole log: per-sample arrays concatenated, the update time averaged over samples."""
    if len(parts) == 1:
        return parts[0]
    out = {}
    n = [len(p['t']) for p in parts]
    for key, last in parts[-1].items():
        if key == 'update_time_us':
            out[key] = float(sum(p[key] * k for p, k in zip(parts, n)) / max(sum(n), 1))
        elif isinstance(last, np.ndarray) and all(isinstance(p.get(key), np.ndarray) and len(p[key]) == k
                                                     for p, k in zip(parts, n)):
            out[key] = np.concatenate([p[key] for p in parts])
        else:
            out[key] = last
    return out


def _evaluate_with_run(log, run, out_dir, plots):
    """``crawler_odometry.evaluation.evaluate_log`` on an estimator run computed beforehand (block by block)."""
    from crawler_odometry.evaluation import evaluate_log
    return evaluate_log(log, out_dir=out_dir, run=run, plots=plots)


def _preload_plotting():
    """Import matplotlib (Agg) while the first blocks are still on their way: the evaluation's plots at the
    end then do not pay the import (the runner waits for that tail)."""
    import os
    os.environ.setdefault('MPLBACKEND', 'Agg')
    try:
        import matplotlib
        matplotlib.use('Agg')
        import matplotlib.pyplot  # noqa: F401
    except Exception:       # the evaluation reports its own plotting errors
        pass


def _odometry_process_main(blocks, results, plots=True):
    """Entry point of the odometry process: ('block', {STREAMED columns}) messages are run through one LegOdometry
    as they arrive, the gait state replayed at the walking node's publishing rate over the block boundaries as in
    one pass (``GaitStateReplay``); ('finish', rest of the log, out_dir) evaluates (with the plots when
    ``plots``) and answers."""
    try:
        from crawler_odometry.estimator import LegOdometry
        from crawler_odometry.evaluation import GaitStateReplay, run_estimator
        odo = LegOdometry()
        replay = GaitStateReplay()
        if plots:
            _preload_plotting()
        parts, streamed = [], []
        while True:
            msg = blocks.get()
            if msg[0] == 'block':
                parts.append(run_estimator(msg[1], odometry=odo, replay=replay))
                streamed.append(msg[1])
            elif msg[0] == 'finish':
                _, rest, out_dir = msg
                log = dict(rest)
                if not streamed:
                    raise ValueError('empty log: no joint samples to evaluate')
                for key in streamed[0]:
                    log[key] = np.concatenate([b[key] for b in streamed])
                run = concat_runs(parts)
                results.put(('ok', json_safe(_evaluate_with_run(log, run, out_dir, plots))))
                return
            else:
                return                      # 'stop': the run was abandoned
    except Exception as e:                  # reported in summary['odometry'], the walking result stays valid
        results.put(('error', f'{type(e).__name__}: {e}'))


def choose_odometry_mode() -> str:
    """'process' when the machine has spare CPU (1-min load average below the number of cores), else
    'inline': the odometry process only gains where it does not take CPU time from the emulator + walking loop.
    Measured on 2 cores, flat_forward 8 s: load 1.5: process 1.7x, inline 1.4x real time; load 2.5 (the other
    core busy): process 1.3x, inline 1.4x."""
    import os
    cores = os.cpu_count() or 1
    try:
        load = os.getloadavg()[0]
    except OSError:         # not available on this platform
        return 'process' if cores >= 2 else 'inline'
    return 'process' if cores >= 2 and load < cores else 'inline'


class OdometryProcess:
    """The leg odometry evaluation of a batch run in a second process (2 cores: it runs while the emulator
    and the walking layer step). The odometry only consumes joint samples and the gait state, so it is fed blocks of
    ``block_steps`` samples through a queue (no per-step message, sending never blocks the loop) and gives
    the same result as ``evaluate_log`` on the whole log afterwards (tests/test_batch_parallel.py). ``plots``: the
    evaluation draws its figures."""

    def __init__(self, log, block_steps=ODOMETRY_BLOCK_STEPS, plots=True):
        import multiprocessing as mp
        import threading
        # fork: the child starts at once and needs no re-import of the caller's __main__ (spawn re-runs an
        # unguarded script); only from a single-threaded process, before the emulator exists (run_scenario)
        safe_fork = threading.active_count() == 1 and 'fork' in mp.get_all_start_methods()
        ctx = mp.get_context('fork' if safe_fork else 'spawn')
        self._log = log
        self.block_steps = int(block_steps)
        self._sent = 0
        self._blocks = ctx.Queue()
        self._results = ctx.Queue()
        self._proc = ctx.Process(target=_odometry_process_main, args=(self._blocks, self._results, bool(plots)),
                                 name='crawler-batch-odometry', daemon=True)
        self._proc.start()

    def feed(self, n_done):
        """Rows [sent, n_done) of the log are complete: send them once a block is full."""
        if n_done - self._sent >= self.block_steps:
            self._send(n_done)

    def _send(self, upto):
        a, lg = self._sent, self._log
        self._blocks.put(('block', {k: lg[k][a:upto].copy() for k in STREAMED if k in lg}))
        self._sent = upto

    def finish(self, out_dir):
        """The log is complete: send its last rows and the rest of it (ground truth, ...); the evaluation
        (metrics, TUM files, plots in ``out_dir``) then runs in the odometry process."""
        n = len(self._log['t'])
        if self._sent < n:
            self._send(n)
        self._blocks.put(('finish', {k: v for k, v in self._log.items() if k not in STREAMED}, str(out_dir)))

    def result(self, timeout_s=None) -> dict:
        """Wait for the evaluation -> the evaluate_log result (or {'error': why}); the process is ended.
        Default timeout: 10 min plus 2 ms per sample (the estimator needs well under 1 ms per sample)."""
        import queue
        if timeout_s is None:
            timeout_s = 600.0 + 2e-3 * len(self._log['t'])
        deadline = time.monotonic() + timeout_s
        try:
            while True:
                try:
                    status, value = self._results.get(timeout=0.5)
                    return value if status == 'ok' else {'error': value}
                except queue.Empty:
                    if not self._proc.is_alive():
                        return {'error': f'odometry process ended (exit code {self._proc.exitcode}) without a result'}
                    if time.monotonic() > deadline:
                        return {'error': f'odometry process gave no result within {timeout_s:.0f} s'}
        finally:
            self.close()

    def close(self):
        if self._proc.is_alive():
            try:
                self._blocks.put(('stop',))
            except (ValueError, OSError):
                pass
            self._proc.join(timeout=5.0)
            if self._proc.is_alive():
                self._proc.terminate()
                self._proc.join(timeout=2.0)
        for q in (self._blocks, self._results):
            q.close()
            q.cancel_join_thread()      # the process has ended: nothing left to deliver
