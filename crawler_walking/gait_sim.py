"""Kinematic gait simulator (no physics, no ROS): the coordinator with ideal kinematics.

Feet follow their references exactly, stance feet stay fixed on the ground, every swing touches down at its
end. Many commands are simulated at once as one ``GaitBatch`` (arrays (n_cmd, 6, ...)), which is what makes the
861-point stability maps of Fig. 4.6 practical.

A run is "stable" (thesis sec. 4.2) when, after the start-up transient, no neighbouring legs swing at the same
time and no leg has to stop at its kinematic limit (no central stop).
"""
import sys
import time
from dataclasses import dataclass
from typing import Optional, Sequence

import numpy as np

from crawler_description import default_model
from crawler_description.jit import njit
from crawler_msgs_py.layout import LEGS, STANCE, SWING

from . import gait_kernel as K
from .coordination import CoordinationParams, GaitBatch
from .network import IDX
from .stability import stability_margin


@njit
def statistics_step(flags, stops, rows, after_transient, speed, dt, prev_stop, recovering, pairs, overlap,
                    stop_steps, stops_count, stops_total, stance_steps, onsets, swing_hist, steps_after, distance):
    """Accumulate one step of the live robots (``rows``: their index into the full-size accumulators)."""
    for r in range(flags.shape[0]):
        a = rows[r]
        stop = stops[r, K.CENTRAL_STOP] != 0
        new_stop = stop and not prev_stop[r]
        prev_stop[r] = stop
        stops_total[a] += new_stop
        if not stop:
            distance[a] += speed[a] * dt
        K.update_recovering(flags[r, :, K.PHASE], recovering[a])
        if after_transient:
            overlap[a] += K.neighbour_overlap(flags[r, :, K.PHASE], recovering[a], pairs)
            stop_steps[a] += stop
            stops_count[a] += new_stop
            n_swing = 0
            for i in range(6):
                stance_steps[a, i] += flags[r, i, K.PHASE] == STANCE
                onsets[a, i] += flags[r, i, K.SWING_STARTED]
                n_swing += flags[r, i, K.PHASE] == SWING
            swing_hist[a, n_swing] += 1
            steps_after[a] += 1


@njit
def simulate_steps(k_begin, k_end, k_transient, dt, prm, weights, adjacency, lost_mask, centres, legs, flags,
                   body, stop_flags, feet, no_contact, no_stop, rows, speed, prev_stop, recovering, pairs, overlap,
                   stop_steps, stops_count, stops_total, stance_steps, onsets, swing_hist, steps_after, distance):
    """Steps k_begin..k_end-1 of the gait kernel with ideal touch-down, each followed by ``statistics_step``."""
    for k in range(k_begin, k_end):
        K.gait_step(dt, prm, weights, adjacency, lost_mask, centres, legs, flags, body, stop_flags, feet, no_contact,
                    no_contact, no_stop, no_contact, False, False)
        statistics_step(flags, stop_flags, rows, k >= k_transient, speed, dt, prev_stop, recovering, pairs, overlap,
                        stop_steps, stops_count, stops_total, stance_steps, onsets, swing_hist, steps_after, distance)


@dataclass
class SimResult:
    commands: np.ndarray                  # (n, 3)
    dt_s: float
    duration_s: float
    transient_s: float
    lost: tuple
    cog_shift: bool
    waves: str
    stable: np.ndarray                    # (n,) bool
    neighbour_overlap_steps: np.ndarray   # (n,) steps with two neighbours in swing (after the transient)
    central_stop_steps: np.ndarray        # (n,) steps in central stop (after the transient)
    central_stops: np.ndarray             # (n,) number of central-stop events (after the transient)
    central_stops_total: np.ndarray       # (n,) events including the transient
    duty_factor: np.ndarray               # (n, 6) stance fraction after the transient (nan for lost legs)
    steps_per_leg: np.ndarray             # (n, 6) swing onsets after the transient
    swing_count_hist: np.ndarray          # (n, 7) fraction of time with k legs in swing
    min_margin_m: np.ndarray              # (n,) min static stability margin after the transient (nan if off)
    mean_margin_m: np.ndarray             # (n,)
    distance_m: np.ndarray                # (n,) body path length travelled (sum of |v| dt while not stopped)
    wall_s: float
    trace: Optional[dict] = None          # record=True: t, phase (T, n, 6), margin (T, n), stop (T, n), edge

    def summary(self, i: int = 0, params: CoordinationParams = None) -> dict:
        """JSON-ready summary of command i (the figures `crawler-gait-sim run` writes)."""
        duty = self.duty_factor[i]
        ok_legs = [l for l in LEGS if l not in self.lost]
        out = {
            'command': {'vx_m_s': float(self.commands[i, 0]), 'vy_m_s': float(self.commands[i, 1]),
                        'wz_rad_s': float(self.commands[i, 2]), 'wz_deg_s': float(np.rad2deg(self.commands[i, 2]))},
            'lost': list(self.lost), 'cog_shift': self.cog_shift, 'waves': self.waves,
            'duration_s': self.duration_s, 'dt_s': self.dt_s, 'transient_s': self.transient_s,
            'stable': bool(self.stable[i]),
            'neighbour_overlap_steps': int(self.neighbour_overlap_steps[i]),
            'central_stops': int(self.central_stops[i]),
            'central_stops_including_transient': int(self.central_stops_total[i]),
            'central_stop_time_s': float(self.central_stop_steps[i] * self.dt_s),
            'duty_factor': {l: (None if not np.isfinite(duty[k]) else round(float(duty[k]), 4))
                            for k, l in enumerate(LEGS)},
            'mean_duty_factor': float(np.nanmean(duty)) if np.any(np.isfinite(duty)) else None,
            'steps_per_leg': {l: int(self.steps_per_leg[i, k]) for k, l in enumerate(LEGS)},
            'swing_legs_time_fraction': [round(float(x), 4) for x in self.swing_count_hist[i]],
            'gait_type': classify_gait(duty, self.swing_count_hist[i], len(ok_legs)),
            'min_stability_margin_m': _f(self.min_margin_m[i]),
            'mean_stability_margin_m': _f(self.mean_margin_m[i]),
            'distance_m': float(self.distance_m[i]),
        }
        if self.trace is not None:
            out.update(phase_analysis(self.trace['t'], self.trace['phase'][:, i], self.transient_s))
            m = self.trace['margin'][:, i]
            out['cyclic_margin_minima_m'] = cyclic_minima(self.trace['t'], m, self.trace['phase'][:, i],
                                                          self.transient_s)
        return out


def _f(x):
    return None if x is None or not np.isfinite(x) else round(float(x), 5)


def classify_gait(duty: np.ndarray, hist: np.ndarray, n_legs: int = 6) -> str:
    """Nearest ideal wave gait by duty factor: pentapod 5/6, tetrapod 2/3, tripod 1/2 (for 6 legs)."""
    d = np.nanmean(duty)
    if not np.isfinite(d) or hist[0] > 0.999:
        return 'standing'
    if n_legs < 6:
        return f'{n_legs}-legged wave'
    ideals = {'pentapod': 5 / 6, 'tetrapod': 2 / 3, 'tripod': 0.5}
    return min(ideals, key=lambda k: abs(ideals[k] - d)) + '-like'


def phase_analysis(t: np.ndarray, phase: np.ndarray, transient_s: float) -> dict:
    """Swing-onset phases of every leg relative to L1 (fraction of L1's step cycle), and the cycle period."""
    onsets = {}
    for k, leg in enumerate(LEGS):
        ph = phase[:, k]
        on = np.flatnonzero((ph[1:] == SWING) & (ph[:-1] == STANCE)) + 1
        onsets[leg] = t[on][t[on] >= transient_s]
    ref = None
    for leg in ('L1', 'R1', 'L2', 'R2', 'L3', 'R3'):
        if len(onsets[leg]) >= 3:
            ref = leg
            break
    if ref is None:
        return {'cycle_period_s': None, 'phase_lags': {}, 'phase_reference_leg': None}
    r = onsets[ref]
    period = float(np.median(np.diff(r)))
    lags = {}
    for leg in LEGS:
        o = onsets[leg]
        vals = []
        for x in o:
            prev = r[r <= x]
            if len(prev) == 0:
                continue
            vals.append(((x - prev[-1]) / period) % 1.0)
        if vals:
            # circular mean of the phases
            a = np.angle(np.mean(np.exp(2j * np.pi * np.asarray(vals)))) / (2 * np.pi) % 1.0
            lags[leg] = round(float(a), 3)
    # Wave direction on each side: summing the lags hind -> middle -> front, a forward wave of protractions
    # covers less than half a cycle per leg pair, a rearward one more; ~half (a tripod) has no direction.
    def wave(side):
        seq = [lags[f'{side}{i}'] for i in (3, 2, 1) if f'{side}{i}' in lags]
        if len(seq) < 2:
            return None
        k = len(seq) - 1
        total = sum((b - a) % 1.0 for a, b in zip(seq[:-1], seq[1:]))
        if total < k * 0.45:
            return 'forward'
        if total > k * 0.55:
            return 'rearward'
        return 'none (tripod-like)'
    return {'cycle_period_s': round(period, 4), 'phase_reference_leg': ref, 'phase_lags': lags,
            'wave_left': wave('L'), 'wave_right': wave('R')}


def cyclic_minima(t, margin, phase, transient_s) -> list:
    """Minimum of the stability margin per step cycle of the reference leg after the transient (Fig. 4.7)."""
    ok = np.isfinite(margin)
    if not ok.any():
        return []
    k = 0
    for k_ in range(6):
        if np.any(phase[:, k_] == SWING):
            k = k_
            break
    ph = phase[:, k]
    on = np.flatnonzero((ph[1:] == SWING) & (ph[:-1] == STANCE)) + 1
    on = on[t[on] >= transient_s]
    out = []
    for a, b in zip(on[:-1], on[1:]):
        seg = margin[a:b]
        if np.any(np.isfinite(seg)):
            out.append(round(float(np.nanmin(seg)), 5))
    return out


def _progress_printer(label, stream=sys.stderr):
    """Progress to stderr: one updating line on a terminal, a line per 10 % in a log file."""
    tty = hasattr(stream, 'isatty') and stream.isatty()
    state = {'next': 0.0, 't0': time.time(), 'done': False}

    def cb(frac):
        if state['done'] or not (frac >= state['next'] or frac >= 1.0):
            return
        el = time.time() - state['t0']
        eta = el / frac - el if frac > 0 else 0.0
        line = f'{label}: {100 * frac:5.1f} %  {el:6.1f} s elapsed, eta {eta:6.1f} s'
        stream.write(('\r' + line + ('\n' if frac >= 1.0 else '')) if tty else line + '\n')
        stream.flush()
        state['next'] = frac + (0.02 if tty else 0.1)
        state['done'] = frac >= 1.0
    return cb


def simulate(commands, params: CoordinationParams = None, model=None, lost: Sequence[str] = (),
             cog_shift: bool = False, waves: str = None, duration_s: float = 180.0, dt_s: float = 0.01,
             transient_s: float = None, margin: bool = False, margin_every: int = 1, record: bool = False,
             lost_at_s: float = 0.0, initial_f_xy=None, progress=None, drop_unstable: bool = False) -> SimResult:
    """Simulate every command (n, 3) = (vx, vy, wz) for duration_s; see SimResult.

    ``lost`` legs are lost from the start (or from ``lost_at_s``, with the rewiring in that step).
    ``cog_shift`` applies the leg-loss COG shift of the params (sec. 5.3) to the body offset.
    ``transient_s`` defaults to a third of the duration (at least 20 s).
    ``drop_unstable``: stop simulating a command once it is classified unstable (every 10 s after the
    transient); its statistics then cover the simulated part only (sweeps only need the classification).
    """
    t_wall = time.time()
    if record:
        drop_unstable = False
    if isinstance(progress, str):
        progress = _progress_printer(progress)
    model = model or default_model()
    params = params or CoordinationParams()
    if waves is not None and waves != params.waves:
        params = CoordinationParams.from_dict({**params.to_dict(),
                                               'coordination': {**params.to_dict()['coordination'],
                                                                'waves': waves}})
    cmds = np.atleast_2d(np.asarray(commands, float))
    n = len(cmds)
    if transient_s is None:
        transient_s = max(20.0, duration_s / 3.0)
    centres = model.nominal_foot_positions(params.height_m, params.reach_m)
    b = GaitBatch(centres, params, n=n)
    if initial_f_xy is not None:
        b.reset(initial_f_xy)
    b.set_command(cmds)
    lost = tuple(lost)
    if lost and lost_at_s <= 0:
        b.set_lost(lost, immediate=True)
    offset = params.cog_shift(lost) if (cog_shift and lost) else np.zeros(2)
    if lost_at_s <= 0:
        b.offset[:] = offset
        b.offset_target[:] = offset
    steps = int(round(duration_s / dt_s))
    k0 = int(round(transient_s / dt_s))
    k_loss = int(round(lost_at_s / dt_s)) if (lost and lost_at_s > 0) else -1
    pairs = K.NEIGHBOUR_PAIR_INDICES
    overlap = np.zeros(n, np.int64)
    stop_steps = np.zeros(n, np.int64)
    stops = np.zeros(n, np.int64)
    stops_total = np.zeros(n, np.int64)
    stance_steps = np.zeros((n, 6), np.int64)
    onsets = np.zeros((n, 6), np.int64)
    hist = np.zeros((n, 7), np.int64)
    mmin = np.full(n, np.inf)
    msum = np.zeros(n)
    mcount = np.zeros(n, np.int64)
    dist = np.zeros(n)
    speed = np.hypot(cmds[:, 0], cmds[:, 1])
    prev_stop = np.zeros(n, bool)
    if record:
        tr_phase = np.zeros((steps, n, 6), np.int8)
        tr_margin = np.full((steps, n), np.nan)
        tr_stop = np.zeros((steps, n), bool)
        tr_edge = np.full((steps, n, 2), -1, np.int8)
        tr_rpep = np.zeros((steps, n, 6), np.float32)
    every = max(1, steps // 200)
    alive = np.arange(n)
    n_after = np.zeros(n, np.int64)
    check_every = max(1, int(round(10.0 / dt_s)))
    per_step = record or margin       # margins and traces are taken between kernel steps
    recovering = np.zeros((n, 6), bool)        # back from leg loss, not stood yet (update_recovering)
    accumulators = (recovering, pairs, overlap, stop_steps, stops, stops_total, stance_steps, onsets, hist, n_after,
                    dist)
    k = 0
    while k < steps:
        if k == k_loss:
            b.set_lost(lost)
            b.offset_target[:] = offset
        # the next step at which Python has something to do: leg loss, unstable check, progress, the end
        k_next = min(steps, (k // every + 1) * every)
        if k < k_loss:
            k_next = min(k_next, k_loss)
        if drop_unstable and k_next > k0:
            k_next = min(k_next, k0 + ((max(k, k0) - k0) // check_every + 1) * check_every)
        if per_step:
            k_next = k + 1
        simulate_steps(k, k_next, k0, dt_s, b._prm, b._weights, b._adjacency, b.lost_mask, b.c, b.legs, b.flags,
                       b.body, b.stops, b.feet, b._no_contact, b._no_stop, alive, speed, prev_stop, *accumulators)
        k = k_next
        if per_step:
            ph = b.phase
            m = None
            if margin and ((k - 1) % margin_every == 0 or record):
                m, edge = stability_margin(b.feet[..., :2], ph == STANCE)
                if k - 1 >= k0:
                    mmin[alive] = np.minimum(mmin[alive], m)
                    msum[alive] += m
                    mcount[alive] += 1
            if record:
                tr_phase[k - 1] = ph
                tr_stop[k - 1] = b.central_stop
                tr_rpep[k - 1] = b.r_pep
                if m is not None:
                    tr_margin[k - 1] = m
                    tr_edge[k - 1] = edge
        if drop_unstable and k > k0 and (k - k0) % check_every == 0:
            keep = (overlap[alive] == 0) & (stop_steps[alive] == 0)
            if not keep.all():
                # commands already unstable need no further simulation
                idx = np.flatnonzero(keep)
                b.take(idx)
                alive = alive[idx]
                prev_stop = prev_stop[idx]
                if len(alive) == 0:
                    break
        if progress is not None and (k % every == 0 or k == steps):
            progress(k / steps)
    if progress is not None:
        progress(1.0)
    n_after = np.maximum(n_after, 1)[:, None]
    duty = stance_steps / n_after
    duty[:, [IDX[l] for l in lost]] = np.nan
    stable = (overlap == 0) & (stops == 0) & (stop_steps == 0)
    res = SimResult(commands=cmds, dt_s=dt_s, duration_s=duration_s, transient_s=transient_s, lost=lost,
                    cog_shift=bool(cog_shift), waves=params.waves, stable=stable, neighbour_overlap_steps=overlap,
                    central_stop_steps=stop_steps, central_stops=stops, central_stops_total=stops_total,
                    duty_factor=duty, steps_per_leg=onsets, swing_count_hist=hist / n_after,
                    min_margin_m=np.where(np.isfinite(mmin), mmin, np.nan) if margin else np.full(n, np.nan),
                    mean_margin_m=msum / np.maximum(1, mcount) if margin else np.full(n, np.nan),
                    distance_m=dist, wall_s=time.time() - t_wall)
    if record:
        res.trace = {'t': (np.arange(steps) + 1) * dt_s, 'phase': tr_phase, 'margin': tr_margin,
                     'stop': tr_stop, 'edge': tr_edge, 'r_pep': tr_rpep}
    return res


def simulate_parallel(commands, processes: int = 2, label: str = 'sweep', quiet: bool = False, **kw) -> SimResult:
    """simulate() split over processes (the command batch is divided); results concatenated in order."""
    cmds = np.atleast_2d(np.asarray(commands, float))
    t0 = time.time()
    if processes <= 1 or len(cmds) < 2 * processes:
        res = simulate(cmds, progress=None if quiet else _progress_printer(label), **kw)
        return res
    import multiprocessing as mp
    chunks = np.array_split(cmds, processes)
    ctx = mp.get_context('fork')
    with ctx.Pool(processes) as pool:
        # the first chunk reports progress (all chunks advance at the same pace)
        asyncs = []
        for i, c in enumerate(chunks):
            kwi = dict(kw)
            if i == 0 and not quiet:
                kwi['progress'] = f'{label} ({processes} processes)'
            asyncs.append(pool.apply_async(simulate, (c,), kwi))
        parts = [a.get() for a in asyncs]
    out = parts[0]
    cat = lambda name: np.concatenate([getattr(p, name) for p in parts])
    for name in ('commands', 'stable', 'neighbour_overlap_steps', 'central_stop_steps', 'central_stops',
                 'central_stops_total', 'duty_factor', 'steps_per_leg', 'swing_count_hist', 'min_margin_m',
                 'mean_margin_m', 'distance_m'):
        setattr(out, name, cat(name))
    out.wall_s = time.time() - t0
    return out
