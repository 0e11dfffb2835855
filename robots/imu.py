"""The chassis IMUs: MuJoCo accelerometer and gyro readings with a MEMS noise model, gravity
removed with a complementary-filter attitude estimate, integrated over a control sample.

Each robot carries an accelerometer (and a gyro) on its chassis site ``p``, the controlled
point (:func:`models.scene.build_spec`). After ``mj_step`` the sensordata hold the values of
the state the step started from, so summing ``h`` times the gravity-free acceleration over the
physics steps of a control sample gives the IMU's delta-velocity over the sample, which is
what the output ``y_3 = a - A v - u'`` needs in its increment form (docs/theorems.md).

Per physics step of length ``h``, for every robot (body-frame vectors, (N, 3)):

- readings: ``s = accelerometer + b_a + n_a``, ``w = gyro + b_g + n_g - w_cal`` with the turn-on
  biases ``b`` (drawn once), the white noises ``n`` of standard deviation ``density / sqrt(h)``
  (:class:`models.plant_config.ImuConfig`) and ``w_cal`` the gyro's mean at rest over the
  settle's last ``calibration`` seconds, across the gravity direction (:meth:`Imu.calibrate`);
- the gravity direction ``up`` (the world's z axis in the body frame, unit) estimated by a
  complementary filter: the specific force less gravity is ``a_b = s - g up``; then ``up``
  turns with the gyro, ``up <- up - h w x up + (h^2 / 2) w x (w x up)`` (the rotation to
  second order; MuJoCo's semi-implicit Euler step turns the body by the angular velocity at
  the step's end, which is the reading of the next step, so a step's reading turns ``up``
  first), the specific force less gravity is ``a_b = s - g up``, and ``up`` is pulled towards
  the accelerometer's direction, ``up <- up + (h / tau) (r / |r| - up)``, and normalised,
  where ``r = s - a_aid`` is the reading less the horizontal acceleration known from the
  measured velocity (its difference over the last control sample, in the body frame): a
  velocity-aided filter, so that the motion does not read as a tilt (without the aid, the
  filter takes the part of the acceleration slower than ``1 / tau`` for gravity: 64 % of a
  0.6 rad/s gust at ``tau = 2 s``). Its error against MuJoCo's true orientation is logged
  (:attr:`Imu.attitude_error`);
- or, with ``attitude_aid = "increment"``, no pull per physics step: once per control
  sample (:meth:`Imu.correct`, called by the plant when it measures), the IMU's gravity-free
  delta-velocity over the sample less the measured velocity's change over the same sample is
  ``g T (up_true - up)`` in the world's horizontal (the gravity the estimate leaves in), so
  ``up <- normalize(up + (T / tau) tilt)`` with ``tilt`` that difference over ``g T`` turned
  into the body frame. The chassis's motion is in both increments over the same window, so
  its vibration (on slush or bumps, 1-2 m/s^2 RMS at tens of Hz) cancels, where the
  per-step aid, the last sample's acceleration, cannot follow it: that pull's error, low-passed
  at ``1 / tau``, left a slowly wandering tilt of up to 1 degree (0.17 m/s^2) in the episodes;
- the gyro's offset tracked by the pull (an integral term, as in Mahony's filter): with
  ``k_b = bias_gain`` [1/s^2], ``w_cal <- w_cal - h k_b (r / |r|) x up`` per step (or
  ``- T k_b tilt x up`` per sample), the rotation rate that turns ``up`` towards the
  accelerometer's direction integrated into the offset. The calibration at rest cannot tell
  the gyro's offset from the chassis's own rotation across the gravity direction while the
  robots creep in yaw on a slope (up to 0.005 rad/s, the size of the ICM-42688-P's offset); a
  steady offset error ``b`` holds ``up`` off by about ``b tau`` (0.3 degrees, 0.05 m/s^2 of
  gravity, at ``b = 0.003 rad/s``, ``tau = 2 s``), which the integral removes
  (docs/theorems.md, "The IMU");
- the world-horizontal acceleration: the heading direction in the body frame is the body x
  axis made horizontal, ``e = normalize(x - (x . up) up)``, its left ``l = up x e``, so the
  acceleration along the heading and to its left are ``e . a_b`` and ``l . a_b``, turned to
  world x, y by the heading ``(cos theta, sin theta)`` (the body x axis's yaw, the same heading
  the drive uses).

Only ``+ - * /`` and ``sqrt`` on numpy arrays (the same bits on every machine), and numpy's
normal draws from the run's seed.
"""

from __future__ import annotations

import numpy as np

from models.plant_config import ImuConfig
from models.scene import imu_sensor_name


def _dot(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """(N,) row dot products of (N, 3) arrays, in order."""
    return a[:, 0] * b[:, 0] + a[:, 1] * b[:, 1] + a[:, 2] * b[:, 2]


def _cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """(N, 3) row cross products of (N, 3) arrays."""
    return np.stack([a[:, 1] * b[:, 2] - a[:, 2] * b[:, 1],
                     a[:, 2] * b[:, 0] - a[:, 0] * b[:, 2],
                     a[:, 0] * b[:, 1] - a[:, 1] * b[:, 0]], axis=1)


def _unit(a: np.ndarray) -> np.ndarray:
    """(N, 3) rows of ``a`` over their lengths (a zero row stays zero)."""
    r = np.sqrt(_dot(a, a))
    return a / np.where(r > 0.0, r, 1.0)[:, None]


def sensor_addresses(model, n: int, sensor: str) -> np.ndarray:
    """(n, 3) the sensordata indices of every robot's IMU ``sensor``.

    Raises:
        KeyError: the model has no such sensor (it was built without the IMU).
    """
    adr = [int(model.sensor_adr[model.sensor(imu_sensor_name(i, sensor)).id]) for i in range(n)]
    return np.asarray(adr)[:, None] + np.arange(3)


class Imu:
    """The N robots' IMUs and their attitude filters (module docstring).

    Args:
        model: the MuJoCo model, built with the IMU's sensors.
        chassis: (N,) body ids of the chassis (for the truth: their orientation).
        config: the IMU's noise and filter.
        sim_dt: the physics step [s].
        seed: the run's seed (the IMU's draws are a stream of their own).

    Attributes:
        up: (N, 3) the estimated gravity direction (world z) in each body frame.
        gravity: |g| [m/s^2] of the model.
        attitude_error: (N,) the largest angle [rad] between ``up`` and MuJoCo's true one over
            the last control sample (``sqrt |up x up_true|^2``, the sine, exact to 1e-5 rad
            below 2 degrees).
    """

    def __init__(self, model, chassis, config: ImuConfig, sim_dt: float, seed: int):
        self.config = config
        self.n = n = len(chassis)
        self._chassis = np.asarray(chassis)
        self._acc = sensor_addresses(model, n, "accelerometer")
        self._gyr = sensor_addresses(model, n, "gyro") if config.gyro else None
        self.h = float(sim_dt)
        self.gravity = float(np.sqrt(np.sum(np.square(model.opt.gravity))))
        self._rng = np.random.default_rng([int(seed), 0x1A0])
        self._b_acc = config.accel_bias * self._rng.standard_normal((n, 3))
        self._b_gyr = config.gyro_bias * self._rng.standard_normal((n, 3))
        self._sd_acc = config.accel_noise_density / np.sqrt(self.h)
        self._sd_gyr = config.gyro_noise_density / np.sqrt(self.h)
        self._gain = self.h / config.attitude_time_constant
        self._bias_gain = self.h * config.bias_gain
        self._w_cal = np.zeros((n, 3))
        self.up = np.tile([0.0, 0.0, 1.0], (n, 1))
        self._dv = np.zeros((n, 2))
        self._increment = config.attitude_aid == "increment"
        self._dv_last = None  # (N, 2) the last sample's delta-velocity (the increment aid)
        self._heading = np.tile([1.0, 0.0], (n, 1))  # (N, 2) cos, sin of the last step's yaw
        self.attitude_error = np.zeros(n)

    def readings(self, data) -> tuple[np.ndarray, np.ndarray | None]:
        """The noisy accelerometer [m/s^2] and gyro [rad/s] of the last physics step, (N, 3)
        each in the body frame (gyro None without one), before the gyro's calibration."""
        sd = data.sensordata
        s = sd[self._acc] + self._b_acc + self._sd_acc * self._rng.standard_normal((self.n, 3))
        if self._gyr is None:
            return s, None
        w = sd[self._gyr] + self._b_gyr + self._sd_gyr * self._rng.standard_normal((self.n, 3))
        return s, w

    def calibrate(self, samples: list[tuple[np.ndarray, np.ndarray | None]]) -> None:
        """At rest: the gravity direction is the accelerometer's mean direction (its bias then
        reads as a tilt of the estimate, which the gravity removal takes out again) and the
        gyro's offset its mean reading across that direction. The robots creep in yaw while
        they settle (the wheels' soft velocity servo: up to 0.04 rad/s), so the component
        along the gravity direction is left alone; it does not turn that direction."""
        up = self.up = _unit(np.mean([s for s, _ in samples], axis=0))
        if self._gyr is not None:
            w = np.mean([w for _, w in samples], axis=0)
            self._w_cal = w - _dot(w, up)[:, None] * up
        self._dv[:] = 0.0
        self._dv_last = None

    def step(self, data, aid: np.ndarray | None = None) -> None:
        """One physics step: read, remove gravity, add ``h a`` to the sample's delta-velocity,
        update the filter. ``aid`` (N, 2): a world-horizontal acceleration [m/s^2] known
        from elsewhere (the last sample's difference of the measured velocity), taken out of
        the accelerometer's reading before it corrects the gravity direction (a
        velocity-aided filter; None: no aid). The heading is the chassis x axis's yaw, from
        ``data.xmat``, which ``mj_step`` leaves at the step's start like the sensordata."""
        s, w = self.readings(data)
        up = self.up
        if w is not None:  # the rotation by h w to second order (its error is O((h w)^3))
            hw = self.h * (w - self._w_cal)
            turn = _cross(hw, up)
            up = _unit(up - turn + 0.5 * _cross(hw, turn))
        a_b = s - self.gravity * up
        xm = data.xmat[self._chassis]  # (N, 9) row-major body-to-world rotation
        c, sn = xm[:, 0], xm[:, 3]
        r = np.sqrt(c * c + sn * sn)
        r = np.where(r > 0.0, r, 1.0)
        c, sn = c / r, sn / r
        # the body x axis made horizontal, in the body frame, and its left
        e = _unit(np.stack([1.0 - up[:, 0] * up[:, 0], -up[:, 0] * up[:, 1],
                            -up[:, 0] * up[:, 2]], axis=1))
        left = _cross(up, e)
        ah, al = _dot(e, a_b), _dot(left, a_b)
        self._dv[:, 0] += self.h * (c * ah - sn * al)
        self._dv[:, 1] += self.h * (sn * ah + c * al)
        if self._increment:  # the pull comes once per sample, from correct()
            self._heading = np.stack([c, sn], axis=1)
            self.up = up
            self._track(true_up=xm[:, 6:9])
            return
        # pull towards the accelerometer's direction, the known acceleration taken out
        ref = s
        if aid is not None:
            fwd, lft = c * aid[:, 0] + sn * aid[:, 1], c * aid[:, 1] - sn * aid[:, 0]
            ref = s - fwd[:, None] * e - lft[:, None] * left
        ref = _unit(ref)
        if self._bias_gain and w is not None:  # the gyro's offset, integrated from the pull
            self._w_cal -= self._bias_gain * _cross(ref, up)
        self.up = _unit(up + self._gain * (ref - up))
        self._track(true_up=xm[:, 6:9])  # the world z axis in the body frame: R^T e_z

    def _track(self, true_up: np.ndarray) -> None:
        """The sample's largest angle between the estimate and MuJoCo's gravity direction."""
        cr = _cross(self.up, true_up)
        self.attitude_error = np.maximum(self.attitude_error, np.sqrt(_dot(cr, cr)))

    def correct(self, dv_measured: np.ndarray, T: float) -> None:
        """The increment aid (``attitude_aid = "increment"``): the pull from the last sample's
        delta-velocities. Over a sample of length ``T`` the IMU's gravity-free delta-velocity
        less the measured velocity's change is the gravity the estimate leaves in,
        ``g T (up_true - up)`` in the world's horizontal, whatever the chassis's motion (its
        vibration is in both, aligned); so ``up`` moves by ``T / tau`` of that tilt towards
        the truth, and the gyro's offset by ``T k_b`` of its rotation."""
        if not self._increment or self._dv_last is None:
            return
        d = (self._dv_last - dv_measured) / (self.gravity * T)  # (N, 2) world-horizontal tilt
        c, sn = self._heading[:, 0], self._heading[:, 1]
        up = self.up
        e = _unit(np.stack([1.0 - up[:, 0] * up[:, 0], -up[:, 0] * up[:, 1],
                            -up[:, 0] * up[:, 2]], axis=1))
        left = _cross(up, e)
        fwd, lft = c * d[:, 0] + sn * d[:, 1], c * d[:, 1] - sn * d[:, 0]
        tilt = fwd[:, None] * e + lft[:, None] * left  # up_true - up, in the body frame
        if self.config.bias_gain and self._gyr is not None:
            self._w_cal -= (T * self.config.bias_gain) * _cross(tilt, up)
        self.up = _unit(up + (T / self.config.attitude_time_constant) * tilt)

    def take(self) -> np.ndarray:
        """(N, 2) the world-horizontal delta-velocity [m/s] since the last call, which
        starts the next sample (and the next sample's attitude error)."""
        dv = self._dv.copy()
        self._dv_last = dv
        self._dv[:] = 0.0
        self._last_error = self.attitude_error.copy()
        self.attitude_error = np.zeros(self.n)
        return dv

    @property
    def last_attitude_error(self) -> np.ndarray:
        """(N,) the largest attitude error [rad] over the sample :meth:`take` closed."""
        return getattr(self, "_last_error", np.zeros(self.n)).copy()
