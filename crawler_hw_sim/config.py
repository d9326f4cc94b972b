"""Parameters of the hardware emulator: one table shared by the ROS-free core and the node (no rclpy import).

Each row is a ``crawler_msgs_py.params.Param``: the node declares it (descriptor, range, read-only), the core checks
values with the same ``Param.validate``.
``params/hw_sim.yaml`` holds the same values in ROS 2 format (node ``hw_sim``); a test keeps the two equal.
Defaults are the thesis' where it gives one (timeout, 1 kHz, Appendix A gains via robot.yaml); sensor noise has no
thesis figure and defaults to ideal sensors (scenarios switch it on).
"""
from pathlib import Path

from crawler_msgs_py.params import Param, Schema, load_params_file

from .loop import MODES  # noqa: F401  (re-exported: the mode parameter's choices)

TERRAIN_TYPES = ('flat', 'step', 'slope', 'gravel', 'fig6_12_course')


def _s(name, default, description, lo=None, hi=None, read_only=False, choices=None):
    return Param(name, default, description, lo, hi, read_only, choices)


SPECS = (
    # loop / node
    _s('mode', 'paced', 'paced: lockstep capped at the wall clock (never ahead of real time, never steps without '
       'the answer; an overloaded machine slows the simulation down); realtime: strict 1 kHz wall clock (latency '
       'work); lockstep: wait for the command answering each joint_states sample (deterministic); fast: as fast as '
       'possible (crawler_hw_sim.loop)', read_only=True, choices=MODES),
    _s('gui', False, 'open the PyBullet GUI instead of DIRECT mode', read_only=True),
    _s('duration_s', 0.0, 'sim time after which the node exits (0 = run forever)', 0.0, 1e7),
    _s('lockstep_timeout_s', 0.2, 'lockstep and paced: wall time to wait for the answering command before stepping '
       'anyway (counted as a late command)', 0.001, 60.0, read_only=True),
    _s('ground_truth_every_n', 1, 'publish ground_truth/odom every N physics steps', 1, 1000),
    _s('diagnostics_period_s', 1.0, 'diagnostics period in sim time', 0.05, 60.0),
    _s('realtime_busy_wait_s', 0.0003, 'realtime: at most this long busy-waiting before each deadline instead '
       'of sleeping; the loop spins only as long as its sleeps overshoot (99th percentile + 20 us)', 0.0, 0.001,
       read_only=True),
    _s('realtime_priority', 'fifo', 'realtime mode: raise the scheduling priority so other processes on the '
       'cores preempt the loop less: none | nice (all threads nice -10) | fifo (nice -10 and SCHED_FIFO 10 for '
       'the loop thread, which sleeps most of each period); needs CAP_SYS_NICE, else a warning',
       read_only=True, choices=('none', 'nice', 'fifo')),
    _s('start_after_subscribers', '', 'comma-separated node names (e.g. bag_record, the name of a recorder) '
       'that must be subscribed to joint_states before the first sample is published, so a recorder started '
       'before hw_sim holds the run from its first sample; waits at most 120 s of wall time, then starts with a '
       'warning; empty: start at once', read_only=True),
    _s('executor_every_n', 10, 'spin the executor (fault topic, parameter services) every N steps; '
       'joint_commands are taken every step directly', 1, 100, read_only=True),
    # command handling (sec. 3.2 joint compliance control)
    _s('command_timeout_s', 0.05, 'no valid joint_commands for longer than this (sim time) -> hold the '
       'current posture with the high stiffness of Appendix A', 0.002, 10.0),
    _s('hold_damping_scale', 1.0, 'damping of the hold posture = this x Appendix A damping', 0.1, 2.0,
       read_only=True),
    _s('startup_stiffness', 'high', 'gains of the nominal stance held before the first command: Appendix A '
       'low or high stiffness', read_only=True, choices=('low', 'high')),
    _s('settle_time_s', 0.5, 'sim time the robot settles on its legs in reset(); time restarts at 0 after',
       0.0, 10.0, read_only=True),
    _s('start_x_m', 0.0, 'initial base position x in world', -100.0, 100.0, read_only=True),
    _s('start_y_m', 0.0, 'initial base position y in world', -100.0, 100.0, read_only=True),
    _s('start_yaw_deg', 0.0, 'initial base yaw in world', -180.0, 180.0, read_only=True),
    # sensors
    _s('joint_angle_noise_std_rad', 0.0, 'Gaussian noise on the measured joint angles', 0.0, 0.1),
    _s('joint_velocity_noise_std_rad_s', 0.0, 'Gaussian noise on the measured joint velocities', 0.0, 10.0),
    _s('torque_noise_std_nm', 0.0, 'Gaussian noise on the measured joint torques', 0.0, 1.0),
    _s('torque_bias_nm', 0.0, 'constant bias added to every measured joint torque', -1.0, 1.0),
    _s('base_sensor_offset_effect', False, 'model the base-joint torque sensor 2.8 cm distal of the axes '
       '(sec. 3.2), force assumed at the foot: j1/j2 read tau (r - s) / r (r = lever arm), and the torque loop '
       'regulating that reading makes the base joints stiffer than commanded', read_only=True),
    _s('noise_seed', 0, 'seed of the sensor noise', 0, 2 ** 31 - 1, read_only=True),
    # physics
    _s('physics_solver_iterations', 50, 'PyBullet constraint solver iterations per step', 5, 500,
       read_only=True),
    _s('drive_no_load_speed_dps', 450.0, 'drive speed limit: torque that accelerates a joint fades out between '
       '80 % and 100 % of this speed (thesis: max joint velocity > 360 deg/s); 0 = no limit', 0.0, 5000.0,
       read_only=True),
    _s('joint_armature_kgm2', 5e-4, 'reflected drive inertia added about each actuated joint axis (the thesis '
       'model has massless legs; 100:1 harmonic drives reflect ~1e-4..1e-3); keeps the medial/distal gear '
       'coupling from slipping under contact loads', 0.0, 0.01, read_only=True),
    _s('drive_stiffness_nm_per_rad', 500.0, 'elasticity between the measured (motor-side, Hall sensor) angle and '
       'the link (harmonic drive + torque-sensor flexure): position = q_link + tau / k and the '
       'compliance law acts on it, so k is in series with the commanded stiffness; 0 = rigid (exact link '
       'angles)', 0.0, 1e6, read_only=True),
    # contact model
    _s('contact_model', 'full', 'full: PyBullet contacts of every link with Coulomb friction; thesis: the '
       'simplified model of sec. 3.5, only the feet touch the terrain and a stance foot outside the friction cone '
       'slides with the first-order velocity of eq. 3.23 (crawler_hw_sim.thesis_contact); feet_only: only the '
       'feet touch the terrain, Coulomb friction kept', read_only=True, choices=('full', 'thesis', 'feet_only')),
    _s('slip_velocity_nominal_mps', 1.0, 'contact_model thesis: v_slip,nom of eq. 3.23 (Appendix A: 1 m/s)',
       0.01, 100.0, read_only=True),
    # terrain
    _s('terrain.type', 'flat', 'flat | step (height_m, distance_m, face_angle_deg; height < 0 = step down) | '
       'slope (angle_deg, distance_m) | gravel (amplitude_m, seed, cell_size_m) | fig6_12_course (the thesis\' '
       'mixed course of Fig. 6.12: distance_m, angle_deg, height_m = the edge; see crawler_hw_sim.terrain)',
       read_only=True,
       choices=TERRAIN_TYPES),
    _s('terrain.height_m', 0.04, 'step height (negative: step down)', -0.2, 0.2, read_only=True),
    _s('terrain.distance_m', 0.3, 'distance of the step edge / slope foot ahead (+x) of the start position; '
       'a slanted step face ends here (the new level begins here) and starts |height_m| / tan(face_angle_deg) '
       'before it', -10.0, 10.0, read_only=True),
    _s('terrain.face_angle_deg', 90.0, 'step: inclination of the step face from the horizontal (90 = vertical '
       'face; the thesis simulations use slanted steps, sec. 4.4)', 10.0, 90.0, read_only=True),
    _s('terrain.angle_deg', 15.0, 'slope angle (positive: uphill along +x)', -45.0, 45.0, read_only=True),
    _s('terrain.amplitude_m', 0.01, 'gravel: peak height deviation of the heightfield', 0.0, 0.05,
       read_only=True),
    _s('terrain.seed', 1, 'gravel: random seed of the heightfield', 0, 2 ** 31 - 1, read_only=True),
    _s('terrain.cell_size_m', 0.02, 'gravel: heightfield cell size (stone size)', 0.005, 0.2, read_only=True),
    _s('terrain.size_m', 6.0, 'extent of the step / slope / gravel patch (square, centred on the start)',
       0.5, 50.0, read_only=True),
)

SCHEMA = Schema(SPECS, name='hw_sim')
SPEC_BY_NAME = SCHEMA.params
DEFAULTS = SCHEMA.defaults()
TERRAIN_KEYS = tuple(s.name.split('.', 1)[1] for s in SPECS if s.name.startswith('terrain.'))
NODE_NAME = 'hw_sim'


def file_defaults(path=None) -> dict:
    """Flat defaults: the table, overridden by params/hw_sim.yaml (node section ``hw_sim``) when present; every
    value of the file checked (ParameterError naming the key and the file)."""
    from crawler_description.paths import param_file
    p = Path(path) if path else param_file('hw_sim.yaml')
    if not path and not p.is_file():
        return dict(DEFAULTS)
    return SCHEMA.resolve([(load_params_file(p, NODE_NAME), str(p))])


def check_value(name: str, value, source=None):
    """Type/range/choice check of one parameter; returns the value (ints accepted for floats)."""
    return SCHEMA.check(name, value, source)


def resolve(params: dict = None, defaults: dict = None, source: str = 'hw_sim params') -> dict:
    """Complete, checked flat parameter dict; unknown keys raise ParameterError naming the key."""
    out = SCHEMA.check_all(defaults, 'defaults') if defaults is not None else file_defaults()
    out.update(SCHEMA.check_all(params or {}, source))
    return out


def parse_terrain(text, source: str = '--terrain') -> dict:
    """'type=step,height_m=0.04' (or just 'step', or a dict) -> {'type': 'step', 'height_m': 0.04}, every key and
    value checked against the ``terrain.*`` specs (ParameterError naming the key)."""
    from crawler_msgs_py.params import ParameterError, parse_assignment
    if isinstance(text, dict):
        items = dict(text)
    else:
        items = {}
        for part in str(text or '').split(','):
            if not part.strip():
                continue
            if '=' not in part and not items:      # a bare name is the type: --terrain step
                items['type'] = part.strip()
                continue
            key, value = parse_assignment(part, source=source)
            items[key] = value
    out = {}
    for key, value in items.items():
        if f'terrain.{key}' not in SPEC_BY_NAME:
            raise ParameterError(f'unknown terrain key (known: {", ".join(TERRAIN_KEYS)})', key, value, source)
        out[key] = SCHEMA.check(f'terrain.{key}', value, source)
    return out
