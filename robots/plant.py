"""RobotPlant: the MuJoCo carrier team seen as the paper's multi-agent linear system.

Paper model of follower i (B = I, task frame = world frame)::

    x_i' = A x_i + u_i + E1 d_i,        y_i = C x_i + E2 d_i

with, for the robots,

- state ``x_i = p_i - c_i - g`` in R^2 (n1 = 2): p_i the robot's controlled point (chassis
  origin = deck centre, l ahead of the wheel axle), c_i its formation slot offset, g the goal;
- disturbance ``d_i = (dx, dy, qx, qy)`` in R^4 (m = 4): (dx, dy) is the velocity
  disturbance (every way the world departs from ``p' = A x + u``: slip, pushes, slopes, the
  payload's pull, servo lag), (qx, qy) the second state of its exosystem (a sinusoid
  needs two states per axis); ``E1 = [I 0]``;
- measurement ``y_i = [x_i ; v_i - u_i]`` in R^4 (n2 = 4), v_i the measured velocity of p_i
  and u_i the last input applied. Since v_i = A x_i + u_i + (dx, dy),
  ``C = [[I], [A]]`` and ``E2 = [[0, 0], [I, 0]]``.

How the robot realises the model: ``apply(u)`` commands ``v_cmd = A x_meas + u`` through the
feedback-linearising drive (robots.drive), so p' = v_cmd up to the disturbance.

Loop (vectorised over robots; only ``advance`` calls into MuJoCo)::

    y = plant.measure()        # (N, 4)
    u = controller(y, ...)     # (N, 2)
    plant.apply(u)
    plant.advance(ctrl_dt)     # writes pushes and wheel frictions, then one mj_step(nstep=k)
"""

from __future__ import annotations

import copy
import math

import mujoco
import numpy as np

from controllers.errors import BadShape, BadValue
from controllers.portable import SmallMatrix, acos_scalar
from controllers.sim.loop import Plant
from models import build_model, make_terrain, robot_geometry, robot_prefix
from models.display import FLASH_RGBA
from models.paper_form import imu_matrices, paper_matrices
from models.plant_config import DriveConfig, PlantConfig, steps_per
from models.scene import PAYLOAD_PLANK, PAYLOAD_PREFIX, payload_prefix

from .disturbances import Disturbances
from .drive import DriveParams, wheel_speeds_fast
from .imu import Imu
from .sensors import Sensors

#: A robot counts as tipped over when its chassis up axis has world z below this.
TIPPED_UP_Z = 0.3
#: Denominator floor of the slip ratio [m/s].
SLIP_EPS = 0.05


def _dot3(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """(K,) row dot products of (K, 3) arrays, summed in order (kernel-independent)."""
    return a[:, 0] * b[:, 0] + a[:, 1] * b[:, 1] + a[:, 2] * b[:, 2]


def payload_qpos_address(model) -> int:
    """Index in ``qpos`` of the payload's free joint: x, y, z [m], then the quaternion
    qw, qx, qy, qz, occupy ``qpos[a : a + 7]``."""
    return int(model.jnt_qposadr[model.joint(PAYLOAD_PREFIX + "root").id])


def _not_finite(u: np.ndarray) -> BadValue:
    """The refusal of an input ``u`` (N, 2) with a non-finite entry, naming the robots."""
    bad = np.flatnonzero(~np.all(np.isfinite(u), axis=1))
    return BadValue(f"u is not finite for robots {bad.tolist()}")


class RobotPlant(Plant):
    """The N-robot carrier team as the paper's plant. See the module docstring.

    Its drive saturates (:attr:`saturates`): :meth:`applied_input` says what the wheels
    realised of the last input.

    Attributes:
        A (2, 2), C (n2, 2), E1 (2, 4), E2 (n2, 4): paper-model matrices
            (:func:`models.paper_form.paper_matrices`, or with the IMU ``imu_matrices``).
        n_agents: N; n1 = 2 (state), n2 = 4 (output; 6 with the IMU), m = 4 (disturbance).
        imu: the chassis IMUs (:class:`robots.imu.Imu`) or None; ``imu_reading`` then holds
            the last measurement's third output, its truth and the attitude error.
        slots: (N, 2) formation offsets c_i [m]; goal: (2,) goal g [m].
        model, data: the MuJoCo model and data (read freely; write through the methods).
        terrain: the terrain (height_at, friction_at).
        drive: drive parameters (l, wheel radius, half track, wheel speed limit).
        ctrl_dt: control period [s]; sim_dt: physics step [s].
    """

    n1 = 2
    m = 4
    saturates = True

    def __init__(self, config: PlantConfig | None = None):
        cfg = PlantConfig() if config is None else config
        self.config = cfg
        sc = cfg.scene
        n = sc.n_robots
        self.n_agents = n
        self.sim_dt = sc.sim_dt
        self.ctrl_dt = cfg.ctrl_dt
        self._ctrl_steps = steps_per(cfg.ctrl_dt, sc.sim_dt, "ctrl_dt")
        self.A = np.array(cfg.A, dtype=float)
        self.A.setflags(write=False)  # A x is cached as x @ _AT
        self._AT = SmallMatrix(self.A.T)  # x -> x @ A^T
        imu = cfg.imu
        form = paper_matrices(self.A) if imu is None else imu_matrices(self.A, imu.w0)
        self.C, self.E1, self.E2 = form.C, form.E1, form.E2
        self.n2 = form.n2
        self.slots = sc.slot_array
        self.goal = np.asarray(sc.goal, dtype=float)
        self._offset = self.slots + self.goal

        self.terrain = make_terrain(sc)
        self.model = build_model(sc, self.terrain, () if imu is None else imu.sensors)
        self.data = mujoco.MjData(self.model)
        self._ctrl = self.data.ctrl  # a view of MuJoCo's buffer (fixed for the data's life)
        self._index(n)
        self._apply_drive_overrides(cfg.drive)
        self.sensors = Sensors(self._qadr, self._dadr, cfg.noise, cfg.seed)
        self.disturbances = Disturbances(
            self.model, self._chassis, self._wheel_geom, self._wheel_body, self.terrain, cfg.push
        )
        self._flash_rgba = self.model.geom_rgba[self._flash_geoms].copy()

        self._u = np.zeros((n, 2))
        self._v_cmd = np.zeros((n, 2))
        self._saturated = np.zeros(n, dtype=bool)
        self._d_true = np.zeros((n, 2))
        self._meas = None  # (step, p, v, heading[, x]) of the last measurement
        self._step = 0
        self.imu = None if imu is None else Imu(self.model, self._chassis, imu, self.sim_dt,
                                                 cfg.seed)
        self._imu_reset()
        self._settle(cfg.settle_time)
        self._snapshot = copy.copy(self.data)
        self._imu_snapshot = copy.deepcopy(self.imu)

    # -- setup ---------------------------------------------------------------------------
    def _index(self, n: int) -> None:
        m = self.model

        def ids(kind, suffix):
            return np.array([getattr(m, kind)(robot_prefix(i) + suffix).id for i in range(n)])

        self._chassis = ids("body", "chassis")
        root_jnt = ids("joint", "root")
        self._qadr = m.jnt_qposadr[root_jnt]
        self._dadr = m.jnt_dofadr[root_jnt]
        self._wheel_geom = np.stack([ids("geom", "wheel_left"), ids("geom", "wheel_right")], 1)
        self._wheel_body = np.stack([ids("body", "wheel_left"), ids("body", "wheel_right")], 1)
        self._act = np.stack([ids("actuator", "wheel_left"), ids("actuator", "wheel_right")], 1)
        self._act_flat = self._act.ravel()
        # the wheel commands as an (N, 2) view of data.ctrl when the actuators are in order
        a0 = int(self._act_flat[0])
        self._wheel_ctrl = (
            self.data.ctrl[a0 : a0 + 2 * n].reshape(n, 2)
            if np.array_equal(self._act_flat, np.arange(a0, a0 + 2 * n)) else None)
        self._deck = ids("geom", "deck")
        self._flash_geoms = np.stack([self._deck, ids("geom", "chassis")], 1)  # (N, 2)
        self._payload_body = m.body(PAYLOAD_PLANK).id
        self._payload_geom = m.geom(PAYLOAD_PLANK).id
        self._payload_qadr = payload_qpos_address(m)
        # every payload (one for most scenes; SceneConfig.payloads): qpos addresses, geoms
        planks = self.config.scene.planks()
        self.n_payloads = len(planks)
        self._payload_qadrs = [int(m.jnt_qposadr[m.joint(payload_prefix(k) + "root").id])
                               for k in range(len(planks))]
        self._payload_geoms = np.array([m.geom(payload_prefix(k) + "plank").id
                                        for k in range(len(planks))])
        self._payload_targets = [self.goal + np.asarray(pl.offset) for pl in planks]
        self._terrain_geom = m.geom("terrain").id

    def _apply_drive_overrides(self, dc: DriveConfig) -> None:
        m, a = self.model, self._act_flat
        if dc.kv is not None:
            m.actuator_gainprm[a, 0] = dc.kv
            m.actuator_biasprm[a, 2] = -dc.kv
        if dc.max_wheel_speed is not None:
            m.actuator_ctrlrange[a] = [-dc.max_wheel_speed, dc.max_wheel_speed]
        if dc.max_wheel_torque is not None:
            m.actuator_forcerange[a] = [-dc.max_wheel_torque, dc.max_wheel_torque]
        geo = robot_geometry()
        self.drive = DriveParams(
            l=geo.axle_offset,
            wheel_radius=geo.wheel_radius,
            half_track=geo.half_track,
            max_wheel_speed=float(m.actuator_ctrlrange[a[0], 1]),
        )

    def _imu_reset(self) -> None:
        """The output's increments start again: no previous sample (y_3 = 0 at first)."""
        n = self.n_agents
        self._u_prev = np.zeros((n, 2))  # the input over the sample before the last
        self._du = np.zeros((n, 2))  # the input's jump at the last sample's start
        self._dv = None  # the IMU's delta-velocity over the last sample (N, 2) [m/s]
        self._dv_true = np.zeros((n, 2))
        self._h_last = self.ctrl_dt
        self._p_prev = None  # the measured and the true position at the last measurement
        self._p_true_prev = None
        self._v_prev = None  # the measured velocity at the last measurement
        self._aid = None  # (N, 2) its difference over the last sample / h [m/s^2]
        self.imu_reading = None

    def _settle(self, settle_time: float) -> None:
        if settle_time:
            self.data.ctrl[:] = 0.0
            self.disturbances.write_friction(self.data)  # no pushes while settling
            total = steps_per(settle_time, self.sim_dt)
            if self.imu is None:
                mujoco.mj_step(self.model, self.data, nstep=total)
            else:  # the last `calibration` seconds at rest, one physics step at a time
                cal = steps_per(self.imu.config.calibration, self.sim_dt)
                if total > cal:
                    mujoco.mj_step(self.model, self.data, nstep=total - cal)
                samples = []
                for _ in range(cal):
                    mujoco.mj_step(self.model, self.data)
                    samples.append(self.imu.readings(self.data))
                self.imu.calibrate(samples)
        self.data.xfrc_applied[:] = 0.0
        self.data.time = 0.0
        mujoco.mj_forward(self.model, self.data)

    def reset(self) -> None:
        """Return to the settled state of t = 0 (same as a fresh plant of the same config)."""
        mujoco.mj_copyData(self.data, self.model, self._snapshot)
        self.model.geom_rgba[self._flash_geoms] = self._flash_rgba
        self._u = np.zeros((self.n_agents, 2))
        self._v_cmd = np.zeros((self.n_agents, 2))
        self._saturated = np.zeros(self.n_agents, dtype=bool)
        self._d_true = np.zeros((self.n_agents, 2))
        self._meas = None
        self._step = 0
        self.sensors = Sensors(self._qadr, self._dadr, self.config.noise, self.config.seed)
        self.imu = copy.deepcopy(self._imu_snapshot)
        self._imu_reset()
        self.disturbances.write_friction(self.data)

    # -- the loop ------------------------------------------------------------------------
    @property
    def time(self) -> float:
        """Simulated time since the settled start [s]."""
        return self._step * self.sim_dt

    def _measurement(self):
        """``(step, p, v, heading)`` of this step's measurement (Sensors.measure), made once
        per step."""
        if self._meas is None or self._meas[0] != self._step:
            p, v, th = self.sensors.measure(self.data)
            self._meas = (self._step, p, v, th)
            if self.imu is not None:
                self._imu_output(p, v)
        return self._meas

    def _imu_output(self, p: np.ndarray, v: np.ndarray) -> None:
        """``y_3 = a - A v - u'`` over the last sample in the increment form
        (docs/theorems.md): ``(dv_imu - A (p - p_prev) - du) / h``, with ``du`` the input's
        jump at the sample's start (the hold's jumps heard in the sample); 0 before the first
        sample. Beside it, the same with the true delta-velocity and positions (the truth
        the log keeps)."""
        p_true = self.sensors.true_position(self.data)
        if self._p_prev is None:  # at rest with the wheels held: v_cmd = 0, u = -A x
            self._u_prev = -self._AT(p - self._offset)
        if self._p_prev is None or self._dv is None:
            y3 = np.zeros((self.n_agents, 2))
            y3_true = acc = acc_true = y3
        else:
            h = self._h_last
            y3 = (self._dv - self._AT(p - self._p_prev) - self._du) / h
            y3_true = (self._dv_true - self._AT(p_true - self._p_true_prev) - self._du) / h
            acc, acc_true = self._dv / h, self._dv_true / h
            self._aid = (v - self._v_prev) / h
            self.imu.correct(v - self._v_prev, h)  # (only with [imu] attitude_aid = "increment")
        self._p_prev, self._p_true_prev, self._v_prev = p.copy(), p_true.copy(), v.copy()
        self._y3 = y3
        self.imu_reading = {"y3": y3, "y3_true": y3_true, "acc": acc, "acc_true": acc_true,
                            "attitude_error": self.imu.last_attitude_error,
                            "du": self._du.copy()}

    def measure(self) -> np.ndarray:
        """What each robot's own sensors give it: y_i = [x_i ; v_i - u_i], and with the IMU
        also ``a_i - A v_i - u_i'`` (:meth:`_imu_output`).

        One noise draw per control step: measure() and apply() at the same time see the
        same measurement.

        Returns:
            (N, n2): x_i = p_i - c_i - g [m] and v_i - u_i [m/s] (u_i the last input applied),
            and with the IMU (n2 = 6) the third output [m/s^2].
        """
        _, p, v, _ = self._measurement()
        y = np.empty((self.n_agents, self.n2))
        np.subtract(p, self._offset, out=y[:, :2])
        np.subtract(v, self._u, out=y[:, 2:4])
        if self.imu is not None:
            y[:, 4:] = self._y3
        return y

    def apply(self, u: np.ndarray) -> None:
        """Set the paper input u (N, 2) [m/s]: the robots command v_cmd = A x_meas + u.

        v_cmd goes through the drive (robots.drive.wheel_speeds_fast, whose plain reference is
        wheel_speeds) into the wheel servos; robots whose wheels would exceed their speed limit
        are slowed keeping direction (see :attr:`saturated`). Held until the next apply().
        """
        u = np.asarray(u, dtype=float)
        if u.shape != (self.n_agents, 2):
            raise BadShape(f"u must have shape ({self.n_agents}, 2), got {u.shape}")
        if np.count_nonzero(np.isfinite(u)) != u.size:  # (no reduction: the common case)
            raise _not_finite(u)
        _, p, _, heading = self._measurement()
        ax = self._AT(p - self._offset)  # A x_meas
        self._v_cmd = ax + u
        w, peak, self._saturated = wheel_speeds_fast(self._v_cmd, heading, self.drive,
                                                     out=self._wheel_ctrl)
        if self._wheel_ctrl is None:
            self._ctrl[self._act_flat] = w.ravel()
        # saturation scales a robot's command keeping its direction: what is realised is
        # scale * v_cmd, i.e. the input actually applied is scale * v_cmd - A x_meas
        if True in self._saturated.tolist():
            scale = np.where(self._saturated, np.maximum(np.abs(w[:, 0]), np.abs(w[:, 1]))
                             / np.maximum(peak, 1e-300),
                             1.0)
            self._u = scale[:, None] * self._v_cmd - ax
        else:
            self._u = self._v_cmd - ax

    def applied_input(self) -> np.ndarray:
        """(N, 2) the paper input the wheels realise after saturation [m/s].

        Equal to the u of :meth:`apply` unless robot i saturated, in which case its command
        was scaled down and ``u_applied = scale * v_cmd - A x_meas``. The robot knows its own
        actuator, so the control loop feeds this to its observer (anti-windup), and
        ``measure`` reports ``v - u_applied``.
        """
        return self._u.copy()

    def advance(self, dt: float | None = None) -> None:
        """Simulate dt seconds (default ctrl_dt) with the held input.

        Writes the pushes (at the interval's start time) and the wheel frictions once, then
        runs ``mj_step(model, data, nstep=dt/sim_dt)`` in one call. Afterwards
        :meth:`ground_truth_disturbance` holds the disturbance felt over the interval.

        Raises:
            ValueError: dt is not a positive integer multiple of sim_dt.
        """
        if dt is None or dt == self.ctrl_dt:
            k = self._ctrl_steps
        else:
            k = steps_per(dt, self.sim_dt)
        d = self.data
        self.disturbances.write(d, self.time, (self._step, k, self.sim_dt))
        p0 = self._start_position()
        if self.imu is None:
            mujoco.mj_step(self.model, d, nstep=k)
        else:  # the IMU integrates every physics step of the sample (never the small path)
            v0 = self.sensors.true_velocity(d)
            for _ in range(k):
                mujoco.mj_step(self.model, d)
                self.imu.step(d, self._aid)
            self._dv = self.imu.take()
            self._dv_true = self.sensors.true_velocity(d) - v0
            self._du = self._u - self._u_prev
            self._u_prev = self._u
            self._h_last = k * self.sim_dt
        self._step += k
        # the ground truth is computed when asked for (u is replaced, never changed in place)
        self._d_true = None
        self._d_true_from = (p0, self.sensors.true_position(d), self._held_input(),
                             k * self.sim_dt)

    def _start_position(self):
        """(N, 2) the noise-free positions at the start of an advance [m]."""
        return self.sensors.true_position(self.data)

    def _held_input(self):
        """(N, 2) the input held over an advance (replaced, never changed in place)."""
        return self._u

    def ground_truth_disturbance(self) -> np.ndarray:
        """The disturbance actually felt over the last advance(): p' - (A x + u).

        p' is the finite difference (p(t + dt) - p(t)) / dt of the true (noise-free)
        controlled point over the interval and x is taken at the interval's midpoint, so
        this is the interval average of the lumped (dx, dy) to second order in dt.

        Returns:
            (N, 2) [m/s]; zeros before the first advance().
        """
        if self._d_true is None:
            p0, p1, u, dt = self._d_true_from
            p0 = np.asarray(p0, dtype=float)
            x_mid = 0.5 * (p0 + p1) - self._offset
            self._d_true = (p1 - p0) / dt - (self._AT(x_mid) + np.asarray(u, dtype=float))
        return self._d_true.copy()

    # -- ground truth and diagnostics --------------------------------------------------------
    def true_state(self) -> np.ndarray:
        """(N, 2) noise-free x_i = p_i - c_i - g [m]."""
        return self.sensors.true_position(self.data) - self._offset

    def positions(self) -> np.ndarray:
        """(N, 2) noise-free controlled-point positions p_i [m]."""
        return self.sensors.true_position(self.data)

    def velocities(self) -> np.ndarray:
        """(N, 2) noise-free velocities of the controlled points [m/s]."""
        return self.sensors.true_velocity(self.data)

    def headings(self) -> np.ndarray:
        """(N,) noise-free headings [rad]."""
        return self.sensors.true_heading(self.data)

    @property
    def chassis_ids(self) -> np.ndarray:
        """(N,) body ids of the robots' chassis (e.g. for a tracking camera)."""
        return self._chassis.copy()

    @property
    def v_cmd(self) -> np.ndarray:
        """(N, 2) the velocity commanded to the drive, A x_meas + u, before saturation."""
        return np.array(self._v_cmd, dtype=float)  # (a copy; a list on the small path)

    @property
    def saturated(self) -> np.ndarray:
        """(N,) bool: robot's wheel command was scaled down at the last apply()."""
        return np.array(self._saturated, dtype=bool)  # (a copy; a list on the small path)

    def payload_xy(self) -> np.ndarray:
        """(2,) payload centre x, y [m]."""
        return self.data.qpos[self._payload_qadr : self._payload_qadr + 2].copy()

    def payload_goal_distance(self) -> float:
        """Planar distance of the payload centre from the goal [m]."""
        dx, dy = (self.payload_xy() - self.goal).tolist()
        return math.sqrt(dx * dx + dy * dy)

    def payload_tilt_deg(self) -> float:
        """Angle between the payload's normal and the vertical [deg]."""
        w, x, y, z = self.data.qpos[self._payload_qadr + 3 : self._payload_qadr + 7]
        nz = float((w * w + z * z - x * x - y * y) / (w * w + x * x + y * y + z * z))
        return acos_scalar(nz) * (180.0 / math.pi)

    def payloads_xy(self) -> np.ndarray:
        """(P,) x (2,): every payload's centre x, y [m] (P = 1 but for several payloads)."""
        q = self.data.qpos
        return np.array([q[a : a + 2] for a in self._payload_qadrs])

    def payloads_goal_distance(self) -> np.ndarray:
        """(P,) each payload's planar distance from its target, ``goal + offset`` [m]."""
        out = []
        for xy, target in zip(self.payloads_xy(), self._payload_targets, strict=True):
            dx, dy = (xy - target).tolist()
            out.append(math.sqrt(dx * dx + dy * dy))
        return np.array(out)

    def payloads_tilt_deg(self) -> np.ndarray:
        """(P,) each payload's tilt from the vertical [deg]."""
        out = []
        for a in self._payload_qadrs:
            w, x, y, z = self.data.qpos[a + 3 : a + 7]
            nz = float((w * w + z * z - x * x - y * y) / (w * w + x * x + y * y + z * z))
            out.append(acos_scalar(nz) * (180.0 / math.pi))
        return np.array(out)

    def wheel_friction(self) -> np.ndarray:
        """(N, 2) friction coefficient in force at each wheel [left, right]."""
        return self.disturbances.wheel_friction()

    def slip_ratio(self) -> np.ndarray:
        """Longitudinal slip of each wheel, (N, 2) [left, right], in [-2, 2].

        ``(w r - v) / max(|w r|, |v|, SLIP_EPS)`` with w r the wheel's surface speed
        relative to its centre (absolute spin about the axle times radius) and v the
        ground speed of the wheel centre along the heading. 0 = rolling, > 0 = spinning
        (traction slip), < 0 = skidding. From ``cvel``/``xpos`` (one physics step old).
        """
        d = self.data
        wb = self._wheel_body.ravel()
        root = self.model.body_rootid[wb]
        cv = d.cvel[wb]
        r_off = d.xpos[wb] - d.subtree_com[root]
        v_lin = cv[:, 3:] + np.cross(cv[:, :3], r_off)
        rot = d.xmat[wb].reshape(-1, 3, 3)
        axis = rot[:, :, 1]  # wheel axle (body y) in world
        fwd = np.cross(axis, [0.0, 0.0, 1.0])  # heading direction, horizontal
        fwd /= np.maximum(np.sqrt(_dot3(fwd, fwd)), 1e-12)[:, None]
        surf = _dot3(cv[:, :3], axis) * self.drive.wheel_radius
        ground = _dot3(v_lin, fwd)
        den = np.maximum(np.maximum(np.abs(surf), np.abs(ground)), SLIP_EPS)
        return ((surf - ground) / den).reshape(self.n_agents, 2)

    def status(self) -> str | None:
        """None while healthy, else a message: non-finite state, a robot tipped over, or the
        payload on the ground (touching the terrain, or its centre below the wheel axles)."""
        d = self.data
        if not (np.isfinite(d.qpos).all() and np.isfinite(d.qvel).all()):
            return f"non-finite simulation state at t={self.time:.3f} s"
        up_z = d.xmat[self._chassis, 8]
        bad = np.flatnonzero(up_z < TIPPED_UP_Z)
        if len(bad):
            return (
                f"robot {bad[0]} tipped over at t={self.time:.3f} s "
                f"(chassis up-axis z = {up_z[bad[0]]:.2f} < {TIPPED_UP_Z})"
            )
        nc = d.ncon
        if nc:
            g1, g2 = d.contact.geom1[:nc], d.contact.geom2[:nc]
            tg = self._terrain_geom
            for k, pg in enumerate(self._payload_geoms.tolist()):
                if np.any(((g1 == pg) & (g2 == tg)) | ((g1 == tg) & (g2 == pg))):
                    return f"{self._which(k)}payload touches the ground at t={self.time:.3f} s"
        geo = robot_geometry()
        for k, a in enumerate(self._payload_qadrs):
            pxy = d.qpos[a : a + 3]
            ground = self.terrain.height_at_point(float(pxy[0]), float(pxy[1]))
            if pxy[2] - ground < geo.ride_height:
                return (
                    f"{self._which(k)}payload fell off the decks at t={self.time:.3f} s "
                    f"(centre {pxy[2] - ground:.3f} m above ground, below the wheel axles at "
                    f"{geo.ride_height:.3f} m; decks at ~{geo.ride_height + geo.deck_top:.2f} "
                    "m)"
                )
        return None

    def _which(self, k: int) -> str:
        """"" with one payload, else "payload k: " to say which one."""
        return "" if self.n_payloads == 1 else f"payload {k}: "

    def set_flash(self, mask: np.ndarray) -> None:
        """Light up the robots in mask (N,) bool (e.g. those that broadcast this step):
        their deck and chassis turn FLASH_RGBA, the others keep their own colours (the
        chassis shows under the payload from any side). Affects rendering only."""
        mask = np.asarray(mask, dtype=bool).reshape(self.n_agents, 1, 1)
        self.model.geom_rgba[self._flash_geoms] = np.where(mask, FLASH_RGBA, self._flash_rgba)
