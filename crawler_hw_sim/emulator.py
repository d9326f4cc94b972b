"""The hardware emulator core: PyBullet model of the DLR Crawler with joint-level compliance control (no rclpy).

One ``step()`` = one 1 ms physics step, like the robot's 1 kHz joint firmware (sec. 3.2):
``tau = K (q_d - q) + D (qd_d - qdot) + tau_ff``, q_d saturated to the joint ranges, |tau| <= max joint torque,
applied with TORQUE_CONTROL (the default velocity motors are disabled). The distal joint follows the medial one
1:1 through a JOINT_GEAR constraint. The measured sample holds the joint angles (+ noise), velocities and the
joint torque the drive applies to the leg (+ noise + bias, optionally the base-sensor offset effect of sec. 3.2):
the sign ``RobotModel.foot_forces`` expects (a standing robot gives support forces pointing up).

Drive elasticity (``drive_stiffness_nm_per_rad`` k, 0 = rigid): the Crawler measures the joint angles used for
control and kinematics on the MOTOR side (Hall sensors behind the 100:1 harmonic drive, sec. 3.1 / Fig. 4.10),
while the link is driven through the elastic drive (harmonic drive, torque-sensor flexure). The torque
loop makes the link see the commanded torque tau, so the motor-side angle is ``q_link + tau / k`` and that is the
reported ``position``; the compliance law acts on it as the real firmware does, which puts k in series with the
commanded stiffness K (effective K k / (K + k); solved exactly each step, not with a one-step delay). The reported
velocity stays the link velocity: the model has no motor inertia, so the deflection rate is not physical.

Command stream: the latest valid command is applied until it is older than ``command_timeout_s`` (sim time); then
the emulator holds the posture of that moment with the high stiffness of Appendix A ('hold'), and resumes with the
next valid command. Before any command it holds the nominal stance ('waiting').

Contact model (``contact_model``): 'full' = PyBullet contacts of every link with Coulomb friction (mu = 0.8);
'thesis' = the simplified model of sec. 3.5 as far as PyBullet allows: feet-only collision and the eq. 3.23 slip
law for stance feet (``crawler_hw_sim.thesis_contact``).

The same object runs in the ROS node (``crawler_hw_sim.node``), the tests and the ROS-free batch runner.
"""
import os
import shutil
import tempfile

import numpy as np
import pybullet as p
from crawler_description.jit import njit
from crawler_description.model import GRAVITY_M_S2

from crawler_msgs_py.layout import (COMMAND_FIELDS, COMMAND_LENGTH, COMMAND_STAMP_INDEX, LEGS, JointCommand,
                                    JointSample, MAX_ABS_POSITION_RAD, MAX_ABS_TORQUE_FF_NM,
                                    MAX_ABS_VELOCITY_RAD_S, MAX_DAMPING_NMS_PER_RAD, MAX_STIFFNESS_NM_PER_RAD,
                                    MessageError)

from . import config
from .faults import DROPOUT_MODES, FAULT_KINDS, FaultError, FaultState, joint_indices
from .terrain import Terrain, resolve_terrain

DT_S = 0.001
LOCK_MAX_TORQUE_NM = 30.0       # a blocked joint (brake) holds far more than the drive's torque limit
LIFT_POSTURE_DEG = (-45.0, 90.0)  # th2 (raised), th3 (flexed) of a lifted leg

# Bounds of the contract per command field (rows of the (5, 18) command block), for the vectorised check.
_BOUND = np.array([MAX_ABS_POSITION_RAD, MAX_ABS_VELOCITY_RAD_S, MAX_STIFFNESS_NM_PER_RAD,
                   MAX_DAMPING_NMS_PER_RAD, MAX_ABS_TORQUE_FF_NM])
_NONNEG = np.array([False, False, True, True, False])


@njit
def compliance_torque(block, q, qd, q_min, q_max, tau_max, meas_factor, inv_k_drive, v_nl, inv_fade, out):
    """The joint firmware's law for one step, per joint (numpy order of operations, bit for bit):
    q_d = clip(position, q_min, q_max); tau = (K (q_d - q) + D (qd_d - qd) + tau_ff) / (m + K / k), with m the
    base-sensor factor (1 without the offset effect) and 1 / k the drive compliance (0 = rigid); |tau| <= tau_max;
    torque that accelerates a joint fades out between 80 % and 100 % of the no-load speed ``v_nl`` (0 = off).
    ``block``: (5, 18) rows position, velocity, stiffness, damping, torque_ff. Writes and returns ``out``.
    One compiled call: the same law in numpy ufuncs cost 30 us per step (loaded machine), this 2 us."""
    for j in range(q.shape[0]):
        q_d = min(max(block[0, j], q_min[j]), q_max[j])
        t = block[2, j] * (q_d - q[j]) + block[3, j] * (block[1, j] - qd[j]) + block[4, j]
        t /= meas_factor[j] + block[2, j] * inv_k_drive
        t = min(max(t, -tau_max[j]), tau_max[j])
        if v_nl > 0.0 and t * qd[j] > 0.0:
            t *= min(max((v_nl - abs(qd[j])) * inv_fade, 0.0), 1.0)
        out[j] = t
    return out


@njit
def max_coupling_error(q_all, out):
    """Distal minus medial angle per leg (``q_all``: 18 actuated joints, then the 6 distal ones) into ``out``;
    returns the largest magnitude."""
    worst = 0.0
    for leg in range(out.shape[0]):
        e = q_all[18 + leg] - q_all[3 * leg + 2]
        out[leg] = e
        if not abs(e) <= worst:     # NaN (a physics blow-up) propagates, as in numpy
            worst = abs(e)
    return worst


@njit
def _block_within(block, bound, nonneg) -> bool:
    for f in range(block.shape[0]):
        for j in range(block.shape[1]):
            v = block[f, j]
            if not abs(v) <= bound[f] or (nonneg[f] and v < 0.0):    # NaN and inf fail the first test
                return False
    return True


def _check_block(block: np.ndarray) -> bool:
    """Contract check of a (5, 18) command block (fields x joints): finite, within the bounds, gains >= 0 (one
    compiled loop: 1 us where eight numpy reductions took 20-50 us per command on a loaded machine)."""
    return _block_within(block, _BOUND, _NONNEG)


def command_block(data):
    """Raw joint_commands payload (91 values) or JointCommand -> ((5, 18) block, answers_stamp_s).

    The block rows follow COMMAND_FIELDS (position, velocity, stiffness, damping, torque_ff), columns
    JOINT_NAMES. Raises MessageError saying what is wrong; valid input takes a fast vectorised path, invalid
    input goes through ``JointCommand`` validation so the message names the field.
    """
    if isinstance(data, JointCommand):
        try:
            block = np.array([np.asarray(getattr(data, f), float).reshape(18) for f in COMMAND_FIELDS])
            stamp = float(data.answers_stamp_s)
        except (ValueError, TypeError):
            data.validate()     # raises naming the field and its shape
            raise MessageError('joint_commands: malformed command') from None
        if not (_check_block(block) and np.isfinite(stamp)):
            data.validate()
            raise MessageError(f'joint_commands: answers_stamp_s {stamp!r} is not finite')
        return block, stamp
    try:
        a = np.asarray(data, float)
    except (TypeError, ValueError) as e:   # e.g. strings in the payload
        raise MessageError(f'joint_commands: unreadable payload ({e})') from None
    if a.shape == (COMMAND_LENGTH,):
        block = a[:COMMAND_STAMP_INDEX].reshape(18, 5).T.copy()
        if _check_block(block) and np.isfinite(a[COMMAND_STAMP_INDEX]):
            return block, float(a[COMMAND_STAMP_INDEX])
    JointCommand.from_array(a)            # raises the descriptive MessageError
    raise MessageError('joint_commands: invalid payload')


def parse_command(data) -> JointCommand:
    """Raw joint_commands payload (Float64MultiArray.data, 91 values) -> validated JointCommand.

    Raises MessageError saying what is wrong (length, NaN/inf, negative or out-of-range gains, ...). This is
    the one validation path of the node and the batch runner (``Emulator.accept_command`` uses the same
    ``command_block``).
    """
    block, stamp = command_block(data)
    return JointCommand(*(block[f].reshape(6, 3).copy() for f in range(len(COMMAND_FIELDS))),
                        answers_stamp_s=stamp)


def make_command(model, position, stiffness=None, damping=None, velocity=None, torque_ff=None,
                 answers_stamp_s=0.0) -> JointCommand:
    """Convenience: a JointCommand with Appendix A low stiffness and damping unless given."""
    z = np.zeros((6, 3))
    return JointCommand(position=np.asarray(position, float).reshape(6, 3),
                        velocity=z.copy() if velocity is None else np.asarray(velocity, float).reshape(6, 3),
                        stiffness=np.tile(model.stiffness_low, (6, 1)) if stiffness is None
                        else np.broadcast_to(np.asarray(stiffness, float), (6, 3)).copy(),
                        damping=np.tile(model.damping, (6, 1)) if damping is None
                        else np.broadcast_to(np.asarray(damping, float), (6, 3)).copy(),
                        torque_ff=z.copy() if torque_ff is None else np.asarray(torque_ff, float).reshape(6, 3),
                        answers_stamp_s=float(answers_stamp_s))


class Emulator:
    """PyBullet emulator of the Crawler hardware. See the module docstring and the README section."""

    def __init__(self, model=None, params: dict = None, terrain: dict = None, gui: bool = False):
        if model is None:
            from crawler_description import default_model
            model = default_model()
        self.model = model
        self.params = config.resolve(params)
        self.terrain_spec = resolve_terrain(terrain, self.params)
        self.gui = bool(gui or self.params['gui'])
        self.dt_s = DT_S
        self._cid = p.connect(p.GUI if self.gui else p.DIRECT)
        if self._cid < 0:
            raise RuntimeError('could not connect to PyBullet' + (' (GUI)' if self.gui else ''))
        self._urdf_dir = tempfile.mkdtemp(prefix='crawler_hw_sim_')
        from crawler_description.urdf import write_urdf
        self._urdf = write_urdf(model, os.path.join(self._urdf_dir, 'crawler.urdf'))
        self._rng = np.random.default_rng(int(self.params['noise_seed']))
        m = model
        self._q_min = np.tile(m.q_min, 6)
        self._q_max = np.tile(m.q_max, 6)
        self._tau_max = np.tile(m.max_joint_torque, 6)
        self._k_low = np.tile(m.stiffness_low, 6)
        self._k_high = np.tile(m.stiffness_high, 6)
        self._d = np.tile(m.damping, 6)
        self._q_nominal = np.asarray(m.nominal_joint_angles(), float).reshape(18)
        k_start = self._k_high if self.params['startup_stiffness'] == 'high' else self._k_low
        # (5, 18) blocks in COMMAND_FIELDS order: position, velocity, stiffness, damping, torque_ff
        self._startup = np.array([self._q_nominal, np.zeros(18), k_start, self._d, np.zeros(18)])
        self._hold = np.array([self._q_nominal, np.zeros(18), self._k_high,
                               self._d * self.params['hold_damping_scale'], np.zeros(18)])
        lift_q = self._q_nominal.reshape(6, 3).copy()
        lift_q[:, 1:] = np.deg2rad(LIFT_POSTURE_DEG)
        self._lift = np.array([np.clip(lift_q.reshape(18), self._q_min, self._q_max), np.zeros(18),
                               self._k_high, self._d, np.zeros(18)])
        self._sensor_offset = float(m.params.get('base_sensor_offset_m', 0.028))
        self._offset_on = bool(self.params['base_sensor_offset_effect'])
        self._v_nl = np.deg2rad(float(self.params['drive_no_load_speed_dps']))
        self._inv_fade = 1.0 / (0.2 * self._v_nl) if self._v_nl > 0 else 0.0
        self._meas_factor = np.ones(18)
        k_drive = float(self.params['drive_stiffness_nm_per_rad'])
        self._inv_k_drive = 1.0 / k_drive if k_drive > 0 else 0.0     # 0 = rigid drive
        self._ready = False
        self._closed = False
        self.faults = FaultState()
        self.last_rejection = ''
        self.stats = {}
        self._reset_stats()

    # ------------------------------------------------------------------ world
    def _reset_stats(self):
        self.stats = {'steps': 0, 'accepted_commands': 0, 'rejected_commands': 0, 'hold_events': 0,
                      'hold_steps': 0, 'resumes': 0, 'faults_injected': 0, 'max_coupling_error_rad': 0.0}

    def _build(self):
        cid = self._cid
        p.resetSimulation(physicsClientId=cid)
        p.setGravity(0, 0, -GRAVITY_M_S2, physicsClientId=cid)
        p.setPhysicsEngineParameter(fixedTimeStep=DT_S, numSubSteps=0,
                                    numSolverIterations=int(self.params['physics_solver_iterations']),
                                    physicsClientId=cid)
        if self.gui:
            p.configureDebugVisualizer(p.COV_ENABLE_GUI, 0, physicsClientId=cid)
        friction = float(self.model.params.get('friction', 0.8))
        self.terrain = Terrain(cid, self.terrain_spec, friction)
        x0, y0 = self.params['start_x_m'], self.params['start_y_m']
        ground = self.terrain.max_height_near(x0, y0, 0.2)
        foot_r = float(self.model.params.get('foot_radius_m', 0.008))
        z0 = ground + self.model.nominal_body_height + foot_r + 0.005
        orn = p.getQuaternionFromEuler((0, 0, np.deg2rad(self.params['start_yaw_deg'])))
        self.body = p.loadURDF(self._urdf, (x0, y0, z0), orn,
                               flags=p.URDF_USE_INERTIA_FROM_FILE, physicsClientId=cid)
        names = {}
        for i in range(p.getNumJoints(self.body, physicsClientId=cid)):
            info = p.getJointInfo(self.body, i, physicsClientId=cid)
            names[info[1].decode()] = i
            names['link:' + info[12].decode()] = i
        try:
            self._idx = [names[f'{leg}_j{j}'] for leg in LEGS for j in (1, 2, 3)]
            self._idx_j4 = [names[f'{leg}_j4'] for leg in LEGS]
            self._foot_links = [names[f'link:{leg}_foot'] for leg in LEGS]
            link3 = [names[f'link:{leg}_link3'] for leg in LEGS]
            link4 = [names[f'link:{leg}_link4'] for leg in LEGS]
        except KeyError as e:
            raise RuntimeError(f'URDF lacks the joint/link {e}: crawler_description.urdf changed?') from None
        self._idx_all = self._idx + self._idx_j4          # 18 actuated + 6 coupled joints, one state read
        for b in range(-1, p.getNumJoints(self.body, physicsClientId=cid)):
            p.changeDynamics(self.body, b, lateralFriction=friction, linearDamping=0.0, angularDamping=0.0,
                             physicsClientId=cid)
        # Reflected drive inertia (armature) about each actuated joint axis (link frame z = joint axis): the
        # harmonic drives (100:1) make it much larger than the tiny link inertias, and without it the solver
        # lets the gear coupling slip under contact loads.
        arm = float(self.params['joint_armature_kgm2'])
        if arm > 0:
            for leg in LEGS:
                for ln in ('link1', 'link2', 'link3'):
                    i = names[f'link:{leg}_{ln}']
                    inertia = list(p.getDynamicsInfo(self.body, i, physicsClientId=cid)[2])
                    inertia[2] += arm
                    p.changeDynamics(self.body, i, localInertiaDiagonal=inertia, physicsClientId=cid)
        # Disable the default velocity motors: the joints are torque controlled.
        p.setJointMotorControlArray(self.body, self._idx_all, p.VELOCITY_CONTROL,
                                    forces=[0.0] * len(self._idx_all), physicsClientId=cid)
        # Medial/distal 1:1 coupling (DOF 3 of the thesis).
        self._gears = []
        for l3, l4 in zip(link3, link4):
            c = p.createConstraint(self.body, l3, self.body, l4, p.JOINT_GEAR, (0, 0, 1), (0, 0, 0), (0, 0, 0),
                                   physicsClientId=cid)
            p.changeConstraint(c, gearRatio=-1, maxForce=1000, erp=0.2, physicsClientId=cid)
            self._gears.append(c)
        self.thesis_contact = None
        if self.params['contact_model'] == 'thesis':
            from .thesis_contact import SlipLawContacts
            self.thesis_contact = SlipLawContacts(cid, self.body, self._foot_links, self.terrain.bodies, friction,
                                                  self.params['slip_velocity_nominal_mps'], DT_S)
        elif self.params['contact_model'] == 'feet_only':
            from .thesis_contact import feet_only_collision
            feet_only_collision(cid, self.body, self._foot_links, self.terrain.bodies)
        q0 = self._q_nominal.reshape(6, 3)
        for leg in range(6):
            for j in range(3):
                p.resetJointState(self.body, self._idx[3 * leg + j], q0[leg, j], physicsClientId=cid)
            p.resetJointState(self.body, self._idx_j4[leg], q0[leg, 2], physicsClientId=cid)
        self._read_state()

    def reset(self) -> JointSample:
        """Rebuild the world, stand the robot on its legs and let it settle; time restarts at 0."""
        self._build()
        self.faults = FaultState()
        self._cmd_block = None
        self._cmd_time = -np.inf
        self.last_command_stamp_s = None
        self._state = 'waiting'
        self._hold[0] = self._q_nominal
        self._n = 0
        self._tau = np.zeros(18)
        self._ready = True
        for _ in range(int(round(self.params['settle_time_s'] / DT_S))):
            self._physics_step()
        self._n = 0
        self._reset_stats()
        self.last_rejection = ''
        return self._sample()

    def close(self):
        if self._closed:
            return
        self._closed = True
        try:
            p.disconnect(physicsClientId=self._cid)
        except Exception:   # already disconnected (e.g. GUI window closed): nothing left to free
            pass
        shutil.rmtree(self._urdf_dir, ignore_errors=True)

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()

    def __del__(self):
        try:
            self.close()
        except Exception:
            pass

    # ------------------------------------------------------------------ commands
    def accept_command(self, cmd) -> bool:
        """Validate a JointCommand or raw 91-value payload; keep it as the latest valid command, or count the
        rejection (``stats['rejected_commands']``, reason in ``last_rejection``) and keep the previous one."""
        if not self._ready:
            self.reset()
        try:
            block, stamp = command_block(cmd)
        except MessageError as e:
            self.stats['rejected_commands'] += 1
            self.last_rejection = str(e)
            return False
        self._cmd_block = block
        self._cmd_time = self._n * DT_S
        self.last_command_stamp_s = stamp
        self.stats['accepted_commands'] += 1
        return True

    def command_state(self) -> str:
        """'waiting' (no command yet: nominal stance), 'ok', or 'hold' (stream stale: stiff posture hold)."""
        return self._state

    def _select_block(self, t):
        if self._cmd_block is None:
            self._state = 'waiting'
            return self._startup
        if t - self._cmd_time > self.params['command_timeout_s'] + 1e-9:
            if self._state != 'hold':
                self._state = 'hold'
                self.stats['hold_events'] += 1
                self._hold[0] = self._q_measured()   # hold the posture (as measured) of that moment
            self.stats['hold_steps'] += 1
            return self._hold
        if self._state == 'hold':
            self.stats['resumes'] += 1
        self._state = 'ok'
        return self._cmd_block

    # ------------------------------------------------------------------ physics
    def _read_state(self):
        st = p.getJointStates(self.body, self._idx_all, physicsClientId=self._cid)
        pos, vel, _, applied = zip(*st)
        q_all = np.array(pos)
        self._q = q_all[:18]
        self._qd = np.array(vel[:18])
        self._applied = applied
        self._coupling_err = np.empty(6)
        self._worst_coupling = max_coupling_error(q_all, self._coupling_err)

    def _q_measured(self) -> np.ndarray:
        """Motor-side joint angles (noise-free): the link angles plus the drive deflection tau / k."""
        if self._inv_k_drive > 0.0:
            return self._q + self._tau * self._inv_k_drive
        return self._q.copy()

    def _physics_step(self):
        t = self._n * DT_S
        b = self._select_block(t)
        f = self.faults
        if f.any and f.lift.any():
            b = np.where(f.lift, self._lift, b)
        if self._offset_on:
            # The torque loop regulates the under-reading sensor to tau_d, so the joint applies more
            # (sec. 3.2: the base joints are effectively stiffer than commanded).
            self._meas_factor = self._offset_factor()
        # The law acts on the measured (motor-side) angle q + tau / k: tau = K (q_d - q - tau / k) + ...,
        # solved for tau, i.e. tau (m + K / k) = K (q_d - q) + D (qd_d - qd) + tau_ff (series elasticity).
        tau = compliance_torque(b, self._q, self._qd, self._q_min, self._q_max, self._tau_max, self._meas_factor,
                                self._inv_k_drive, self._v_nl, self._inv_fade, np.empty(18))
        if f.any:
            tau[f.limp | f.lock] = 0.0
        p.setJointMotorControlArray(self.body, self._idx, p.TORQUE_CONTROL, forces=tau.tolist(),
                                    physicsClientId=self._cid)
        p.stepSimulation(physicsClientId=self._cid)
        if self.thesis_contact is not None:
            self.thesis_contact.step()
        self._read_state()
        if f.any and f.lock.any():
            tau[f.lock] = np.array(self._applied[:18])[f.lock]
        self._tau = tau
        self._n += 1
        stats = self.stats
        stats['steps'] += 1
        if self._worst_coupling > stats['max_coupling_error_rad']:
            stats['max_coupling_error_rad'] = self._worst_coupling

    def _sample(self) -> JointSample:
        prm = self.params
        pos = self._q_measured()
        vel = self._qd.copy()
        eff = self._tau.copy()
        if self._offset_on:
            eff *= self._meas_factor
        if prm['joint_angle_noise_std_rad'] > 0:
            pos += self._rng.standard_normal(18) * prm['joint_angle_noise_std_rad']
        if prm['joint_velocity_noise_std_rad_s'] > 0:
            vel += self._rng.standard_normal(18) * prm['joint_velocity_noise_std_rad_s']
        if prm['torque_noise_std_nm'] > 0:
            eff += self._rng.standard_normal(18) * prm['torque_noise_std_nm']
        if prm['torque_bias_nm'] != 0.0:
            eff += prm['torque_bias_nm']
        f = self.faults
        if f.any_sensor:
            eff += f.bias
            if f.drop_stale.any():
                s = f.drop_stale
                pos[s], vel[s], eff[s] = f.stale_pos[s], f.stale_vel[s], f.stale_eff[s]
            if f.drop_nan.any():
                s = f.drop_nan
                pos[s] = vel[s] = eff[s] = np.nan
        self._last_meas = (pos, vel, eff)
        return JointSample(self._n * DT_S, pos.reshape(6, 3), vel.reshape(6, 3), eff.reshape(6, 3))

    def _offset_factor(self) -> np.ndarray:
        """Base-joint sensor 2.8 cm distal of the j1/j2 axes (sec. 3.2), force assumed at the foot: the sensor
        reads tau (r - s) / r with r the foot's lever arm about the axis (j1: radial X, j2: planar distance)."""
        # the planar chain of eq. 3.6 in leg frame 0: X = distance from the j1 axis, Z along it
        p0 = self.model.fk_B(self._q.reshape(6, 3)) @ self.model.R_B0
        X, Z = np.hypot(p0[:, 0], p0[:, 1]), p0[:, 2]
        s = self._sensor_offset
        fac = np.ones((6, 3))
        r1 = np.maximum(np.abs(X), 1e-3)
        r2 = np.maximum(np.hypot(X, Z), 1e-3)
        # floor: the foot inside the sensor radius is not a posture the leg reaches; keep the division sane
        fac[:, 0] = np.clip((r1 - s) / r1, 0.25, 1.0)
        fac[:, 1] = np.clip((r2 - s) / r2, 0.25, 1.0)
        return fac.reshape(18)

    def step(self, cmd=None) -> JointSample:
        """One 1 ms step. ``cmd`` (JointCommand or raw payload) is validated first (see accept_command);
        the compliance law uses the latest valid command. Returns the measured sample at the new time."""
        if not self._ready:
            self.reset()
        if cmd is not None:
            self.accept_command(cmd)
        self._physics_step()
        return self._sample()

    @property
    def time_s(self) -> float:
        return self._n * DT_S

    def base_pose(self):  # (position, quaternion_xyzw) tuples straight from PyBullet: the loggers' 3 us read
        return p.getBasePositionAndOrientation(self.body, physicsClientId=self._cid)

    # ------------------------------------------------------------------ ground truth (evaluation only)
    def ground_truth(self) -> dict:
        cid = self._cid
        pos, orn = p.getBasePositionAndOrientation(self.body, physicsClientId=cid)
        lin, ang = p.getBaseVelocity(self.body, physicsClientId=cid)
        return {'stamp_s': self.time_s, 'position': np.array(pos), 'quaternion_xyzw': np.array(orn),
                'linear_velocity': np.array(lin), 'angular_velocity': np.array(ang),
                'rpy': np.array(p.getEulerFromQuaternion(orn))}

    def _feet_touching(self) -> list:
        """[6 bool]: foot sphere touches the terrain (from the last physics step)."""
        body = self.body
        touching = {c[3] for c in p.getContactPoints(bodyA=body, physicsClientId=self._cid) if c[2] != body}
        return [lk in touching for lk in self._foot_links]

    def foot_contacts(self) -> np.ndarray:
        """(6,) bool: foot sphere touches the terrain (from the last physics step)."""
        return np.array(self._feet_touching())

    def link_contacts(self) -> dict:
        """{link name: True} for every robot link touching the terrain (leg-obstacle collisions)."""
        pts = p.getContactPoints(bodyA=self.body, physicsClientId=self._cid)
        out = {}
        for c in pts:
            if c[2] != self.body:
                name = 'base_link' if c[3] < 0 else p.getJointInfo(self.body, c[3],
                                                                     physicsClientId=self._cid)[12].decode()
                out[name] = True
        return out

    @property
    def client_id(self) -> int:
        """The PyBullet physics client of this emulator (for ground-truth probes such as ray casts)."""
        return self._cid

    def foot_positions_world(self) -> np.ndarray:
        st = p.getLinkStates(self.body, self._foot_links, physicsClientId=self._cid)
        return np.array([s[4] for s in st])

    def foot_states_world(self):
        """((6, 3) positions, (6, 3) linear velocities) of the foot sphere centres in the world frame (ground
        truth for the foot-slip evaluation)."""
        st = self._foot_link_states()
        return np.array([s[4] for s in st]), np.array([s[6] for s in st])

    def _foot_link_states(self):
        # link state [4]: world position of the link frame (the foot sphere centre), [6]: its linear velocity
        return p.getLinkStates(self.body, self._foot_links, computeLinkVelocity=1, physicsClientId=self._cid)

    def ground_truth_into(self, position, quaternion_xyzw, foot_contact, foot_position, foot_velocity):
        """Write the ground truth of the last physics step into the given arrays (rows of a log): base position
        (3,) and quaternion (4,) (``base_pose``), foot contacts (6,) (``foot_contacts``), foot sphere centres and
        their velocities (6, 3) (``foot_states_world``). The batch runner logs these every step: written in
        place, without the intermediate arrays of the accessors (about 25 us per step less)."""
        cid = self._cid
        position[:], quaternion_xyzw[:] = p.getBasePositionAndOrientation(self.body, physicsClientId=cid)
        foot_contact[:] = self._feet_touching()
        st = self._foot_link_states()
        foot_position[:] = [s[4] for s in st]
        foot_velocity[:] = [s[6] for s in st]

    def coupling_error(self) -> np.ndarray:
        """(6,) distal minus medial joint angle (should stay ~0: the 1:1 coupling)."""
        return self._coupling_err.copy()

    def true_joint_state(self):
        """(q, qdot, tau) (6, 3) without sensor effects, q = the link angles (evaluation only)."""
        return self._q.reshape(6, 3).copy(), self._qd.reshape(6, 3).copy(), self._tau.reshape(6, 3).copy()

    # ------------------------------------------------------------------ faults
    def inject_fault(self, kind: str, leg: str, joint=None, **kw):
        """kind: 'limp' | 'lock' | 'lift' | 'sensor_dropout' (mode='nan'|'stale') | 'torque_bias' (value_nm);
        joint 1..3 (or 'j1'..'j3'), None = the whole leg. Raises FaultError (a ValueError) on bad input."""
        if kind not in FAULT_KINDS:
            raise FaultError(f'unknown fault kind {kind!r}, expected one of {", ".join(FAULT_KINDS)}')
        allowed = {'sensor_dropout': {'mode'}, 'torque_bias': {'value_nm'}}.get(kind, set())
        extra = set(kw) - allowed
        if extra:
            raise FaultError(f'fault {kind!r} takes no argument {sorted(extra)[0]!r}'
                             + (f' (allowed: {sorted(allowed)})' if allowed else ''))
        if not self._ready:
            self.reset()
        idx = joint_indices(leg, joint)
        f = self.faults
        if kind == 'limp':
            self._unlock(idx)
            f.limp[idx] = True
        elif kind == 'lock':
            f.limp[idx] = False
            f.lock[idx] = True
            f.lock_angle[idx] = self._q[idx]
            for i in idx:
                p.setJointMotorControl2(self.body, self._idx[i], p.POSITION_CONTROL,
                                        targetPosition=float(self._q[i]), targetVelocity=0.0,
                                        force=LOCK_MAX_TORQUE_NM, positionGain=0.5, velocityGain=1.0,
                                        physicsClientId=self._cid)
        elif kind == 'lift':
            if joint is not None:
                raise FaultError('lift applies to a whole leg: give joint=None')
            f.lift[idx] = True
        elif kind == 'sensor_dropout':
            mode = kw.get('mode', 'nan')
            if mode not in DROPOUT_MODES:
                raise FaultError(f'sensor_dropout mode {mode!r}: expected one of {DROPOUT_MODES}')
            if mode == 'nan':
                f.drop_stale[idx] = False
                f.drop_nan[idx] = True
            else:
                pos, vel, eff = getattr(self, '_last_meas', (self._q, self._qd, self._tau))
                f.drop_nan[idx] = False
                f.drop_stale[idx] = True
                f.stale_pos[idx], f.stale_vel[idx], f.stale_eff[idx] = pos[idx], vel[idx], eff[idx]
        elif kind == 'torque_bias':
            if 'value_nm' not in kw:
                raise FaultError('torque_bias needs value_nm')
            v = float(kw['value_nm'])
            if not np.isfinite(v):
                raise FaultError(f'torque_bias value_nm {v!r} is not finite')
            f.bias[idx] = v
        f._update_flags()
        self.stats['faults_injected'] += 1

    def _unlock(self, idx):
        locked = [i for i in np.atleast_1d(idx) if self.faults.lock[i]]
        if locked:
            p.setJointMotorControlArray(self.body, [self._idx[i] for i in locked], p.VELOCITY_CONTROL,
                                        forces=[0.0] * len(locked), physicsClientId=self._cid)
            self.faults.lock[locked] = False

    def clear_faults(self, leg: str = None):
        """Clear all faults, or those of one leg."""
        idx = None if leg is None else joint_indices(leg)
        self._unlock(np.arange(18) if idx is None else idx)
        self.faults.clear(idx)

    def apply_fault_command(self, text: str) -> str:
        """Apply one ``hw_sim/fault`` topic text (see crawler_hw_sim.faults); returns a description."""
        from .faults import parse_fault_command
        c = parse_fault_command(text)
        kind, leg, joint = c.pop('kind'), c.pop('leg'), c.pop('joint')
        if kind == 'clear':
            self.clear_faults(leg)
            return 'cleared ' + (leg or 'all faults')
        self.inject_fault(kind, leg, joint, **c)
        return f'{kind} {leg}' + (f'_j{joint}' if joint else '') + ''.join(f' {v}' for v in c.values())
