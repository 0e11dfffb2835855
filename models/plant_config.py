"""What defines a robot plant, as validated configuration: the drive, the pushes, the sensor
noise, and the plant as a whole (the scene, the leader's ``A``, the control period).

These frozen dataclasses hold no MuJoCo state: the scenario reader (scenarios/robots.py) builds
them and robots/ runs them. They live below both so that the reader imports only what lies
under it. Every refusal is a :class:`controllers.errors.BadValue` (a ``ConfigError``, itself a
``ValueError``) naming the field and the valid range.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import mujoco
import numpy as np

from controllers.errors import BadShape, BadValue, UnknownName

from .config import SceneConfig, robot_geometry

#: The leader's default rate a [1/s]: ``A = -a I`` carries the payload to the goal.
DEFAULT_LEADER_RATE = 0.2
#: Largest kv * sim_dt / wheel inertia accepted (explicit Euler is stable below 2).
MAX_SERVO_STEP = 1.5


def _per_robot(value, n: int, name: str) -> np.ndarray:
    arr = np.asarray(value, dtype=float)
    if arr.ndim == 0:
        arr = np.full(n, float(arr))
    if arr.shape != (n,) or not np.all(np.isfinite(arr)):
        raise BadShape(f"{name} must be a finite scalar or have shape ({n},), got {value!r}")
    return arr


@dataclass(frozen=True)
class PushConfig:
    """Sinusoidal pushes. Each field is a scalar (same for all robots) or a length-N sequence.

    Attributes:
        amplitude: a_i [N], >= 0 (0 disables the pushes).
        frequency: w_i [rad/s], >= 0.
        phase: phi_i [rad]; None or "spread" -> 2 pi i / N (robots pushed out of step).
        direction: psi_i, direction of the force in the world x-y plane [rad];
            None -> pi/2 (sideways to a team driving along x).
    """

    amplitude: float | tuple[float, ...] = 0.0
    frequency: float | tuple[float, ...] = 1.0
    phase: float | tuple[float, ...] | str | None = None
    direction: float | tuple[float, ...] | None = None

    def arrays(self, n: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """(amplitude, frequency, phase, direction), each (n,), validated."""
        a = _per_robot(self.amplitude, n, "PushConfig.amplitude")
        w = _per_robot(self.frequency, n, "PushConfig.frequency")
        if np.any(a < 0):
            raise BadValue(f"PushConfig.amplitude must be >= 0 N, got {self.amplitude!r}")
        if np.any(w < 0):
            raise BadValue(f"PushConfig.frequency must be >= 0 rad/s, got {self.frequency!r}")
        spread = self.phase is None or (isinstance(self.phase, str) and self.phase == "spread")
        if isinstance(self.phase, str) and not spread:
            raise BadValue(f"PushConfig.phase must be numbers [rad] or \"spread\" "
                             f"(2 pi i / N), got {self.phase!r}")
        phi = 2 * np.pi * np.arange(n) / n if spread else self.phase
        psi = np.pi / 2 if self.direction is None else self.direction
        return (
            a,
            w,
            _per_robot(phi, n, "PushConfig.phase"),
            _per_robot(psi, n, "PushConfig.direction"),
        )


@dataclass(frozen=True)
class SensorNoise:
    """Standard deviations of the measurement noise (all >= 0; 0 = exact).

    Attributes:
        pos_std: position noise per axis [m].
        vel_std: velocity noise per axis [m/s].
        heading_std: heading noise [rad].
    """

    pos_std: float = 0.0
    vel_std: float = 0.0
    heading_std: float = 0.0

    def __post_init__(self):
        for name in ("pos_std", "vel_std", "heading_std"):
            v = getattr(self, name)
            if not (np.isfinite(v) and v >= 0):
                raise BadValue(f"SensorNoise.{name} must be >= 0, got {v!r}")

    @property
    def any(self) -> bool:
        return bool(self.pos_std or self.vel_std or self.heading_std)


#: Standard gravity [m/s^2], which the datasheets' "g" means.
STANDARD_GRAVITY = 9.80665
#: MuJoCo's sensor type names (``mjtSensor`` without ``mjSENS_``, lower case).
MUJOCO_SENSORS = tuple(n[len("mjSENS_"):].lower() for n in mujoco.mjtSensor.__members__)
#: The MuJoCo sensors an IMU is made of: the accelerometer (required) and the gyro.
IMU_SENSORS = ("accelerometer", "gyro")
#: How the attitude filter is aided against the chassis's motion (robots.imu).
ATTITUDE_AIDS = ("acceleration", "increment")


@dataclass(frozen=True)
class ImuConfig:
    """The chassis IMUs (with [observer] output = "imu"): a named MEMS part's noise.

    A 6-axis MEMS IMU on each chassis: MuJoCo ``accelerometer`` and ``gyro`` sensors on the
    chassis site ``p`` (the controlled point), with the noise of a named consumer part.

    The defaults are the TDK InvenSense ICM-42688-P's typical figures (datasheet DS-000347,
    low-noise mode): accelerometer noise spectral density 70 ug/sqrt(Hz), zero-g offset
    +-20 mg; gyro rate noise spectral density 0.0028 dps/sqrt(Hz), zero-rate output +-0.5 dps.
    The offsets are drawn once per run and robot (a turn-on bias, Gaussian with the typical
    offset as its standard deviation); the white noise is drawn per physics step with the
    standard deviation ``density / sqrt(sim_dt)`` (a sensor sampled at 1 / sim_dt, its noise
    averaged to ``density / sqrt(h)`` over a window h). Bias instability (drift within a run)
    is not modelled. docs/theorems.md, "The IMU", states what the figures give.

    Attributes:
        sensors: MuJoCo sensor names of the IMU, from :data:`IMU_SENSORS` (the accelerometer
            is required; without the gyro the attitude is the accelerometer's low-passed).
        part: the part whose figures these are (a label, reported).
        accel_noise_density: [m/s^2/sqrt(Hz)], >= 0.
        accel_bias: standard deviation of the turn-on bias per axis [m/s^2], >= 0.
        gyro_noise_density: [rad/s/sqrt(Hz)], >= 0.
        gyro_bias: standard deviation of the turn-on bias per axis [rad/s], >= 0; the gyro
            is calibrated at rest over the last ``calibration`` seconds of the settle.
        attitude_time_constant: the complementary filter's time constant tau [s], > 0: the
            gravity direction follows the gyro and is pulled to the accelerometer's at 1/tau.
        calibration: seconds of the settle (at rest) averaged for the gyro's bias and the
            initial gravity direction, > 0 and at most the settle time.
        w0: the observer's nominal gust frequency [rad/s] (``[observer] nominal_frequency``),
            which scales the disturbance's second state ``f' / w0``: the plant's ``E2``
            (:func:`models.paper_form.imu_matrices`) uses it, nothing else.
        bias_gain: the attitude filter's integral gain on the gyro's offset [1/s^2], >= 0
            (0: the offset is the calibration's alone; robots.imu).
        attitude_aid: what the filter's pull compares, from :data:`ATTITUDE_AIDS`:
            ``acceleration``, every physics step the accelerometer's direction less the last
            sample's acceleration from the measured velocity; ``increment``, once per sample
            the IMU's delta-velocity against the measured velocity's change (robots.imu).
    """

    sensors: tuple[str, ...] = IMU_SENSORS
    part: str = "TDK InvenSense ICM-42688-P"
    accel_noise_density: float = 70e-6 * STANDARD_GRAVITY
    accel_bias: float = 20e-3 * STANDARD_GRAVITY
    gyro_noise_density: float = 0.0028 * math.pi / 180.0
    gyro_bias: float = 0.5 * math.pi / 180.0
    attitude_time_constant: float = 2.0
    calibration: float = 0.5
    w0: float = 0.5
    bias_gain: float = 0.0
    attitude_aid: str = "acceleration"

    def __post_init__(self):
        names = (self.sensors,) if isinstance(self.sensors, str) else tuple(self.sensors)
        object.__setattr__(self, "sensors", names)
        for s in names:
            if s not in MUJOCO_SENSORS:
                raise UnknownName(f"ImuConfig.sensors: MuJoCo has no sensor {s!r}; an IMU is "
                                  f"made of {', '.join(IMU_SENSORS)}", name=s,
                                  valid=IMU_SENSORS)
            if s not in IMU_SENSORS:
                raise UnknownName(f"ImuConfig.sensors: {s!r} is a MuJoCo sensor but not one "
                                  f"of an IMU; valid: {', '.join(IMU_SENSORS)}", name=s,
                                  valid=IMU_SENSORS)
        if "accelerometer" not in names or len(set(names)) != len(names):
            raise BadValue(f"ImuConfig.sensors must name the accelerometer (and may name the "
                           f"gyro), each once, got {list(names)}")
        for name in ("accel_noise_density", "accel_bias", "gyro_noise_density", "gyro_bias"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v >= 0):
                raise BadValue(f"ImuConfig.{name} must be finite and >= 0, got {v!r}")
        if self.attitude_aid not in ATTITUDE_AIDS:
            raise UnknownName(f"ImuConfig.attitude_aid: {self.attitude_aid!r}; valid: "
                              f"{', '.join(ATTITUDE_AIDS)}", name=self.attitude_aid,
                              valid=ATTITUDE_AIDS)
        v = self.bias_gain
        if not (isinstance(v, (int, float)) and math.isfinite(v) and v >= 0):
            raise BadValue(f"ImuConfig.bias_gain must be finite and >= 0, got {v!r}")
        for name in ("attitude_time_constant", "calibration", "w0"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                raise BadValue(f"ImuConfig.{name} must be finite and > 0, got {v!r}")

    @property
    def gyro(self) -> bool:
        """Whether the IMU has its gyro."""
        return "gyro" in self.sensors


def steps_per(dt: float, sim_dt: float, name: str = "dt") -> int:
    """Number of physics steps in dt; BadValue unless dt is a positive multiple of sim_dt."""
    k = dt / sim_dt
    n = round(k)
    if not (math.isfinite(k) and n >= 1 and abs(k - n) <= 1e-9 * max(1.0, k)):
        lo = max(1, math.floor(k)) * sim_dt
        raise BadValue(
            f"{name}={dt!r} s must be a positive integer multiple of sim_dt={sim_dt} s "
            f"(e.g. {lo:g} or {lo + sim_dt:g})"
        )
    return n


@dataclass(frozen=True)
class DriveConfig:
    """Optional overrides of robot.xml's wheel servos (None keeps the MJCF value).

    Attributes:
        kv: velocity-servo gain [N m s/rad], > 0 (lower = softer drive, pushes show more).
        max_wheel_speed: command limit [rad/s], > 0.
        max_wheel_torque: torque limit [N m], > 0.
    """

    kv: float | None = None
    max_wheel_speed: float | None = None
    max_wheel_torque: float | None = None

    def __post_init__(self):
        for name in ("kv", "max_wheel_speed", "max_wheel_torque"):
            v = getattr(self, name)
            if v is not None and not (math.isfinite(v) and v > 0):
                raise BadValue(f"DriveConfig.{name} must be > 0 (or None), got {v!r}")


@dataclass(frozen=True)
class PlantConfig:
    """Everything that defines a RobotPlant.

    Attributes:
        scene: the world (team size, terrain, patches, slots, start, goal, sim_dt...).
        A: (2, 2) system matrix of the paper model (the leader's dynamics x0' = A x0), e.g.
            -a I to drive to the goal; the robots command ``A x + u``.
        ctrl_dt: control period [s], a positive integer multiple of ``scene.sim_dt``.
        drive: wheel servo overrides.
        push: sinusoidal pushes on the chassis.
        noise: sensor noise.
        imu: the chassis IMUs (accelerometer and gyro, :class:`ImuConfig`), or None: no IMU
            (the default; the model then has no sensors).
        seed: seed of the sensor noise.
        settle_time: physics time run at construction with the wheels held, so the robots
            and payload rest in contact at t = 0 [s], >= 0 (multiple of sim_dt).
    """

    scene: SceneConfig = field(default_factory=SceneConfig)
    A: tuple[tuple[float, float], tuple[float, float]] = (
        (-DEFAULT_LEADER_RATE, 0.0), (0.0, -DEFAULT_LEADER_RATE))
    ctrl_dt: float = 0.02
    drive: DriveConfig = field(default_factory=DriveConfig)
    push: PushConfig = field(default_factory=PushConfig)
    noise: SensorNoise = field(default_factory=SensorNoise)
    imu: ImuConfig | None = None
    seed: int = 0
    settle_time: float = 1.0

    def __post_init__(self):
        a = np.asarray(self.A, dtype=float)
        if a.shape != (2, 2) or not np.all(np.isfinite(a)):
            raise BadValue(f"A must be a finite 2 x 2 matrix, got {self.A!r}")
        object.__setattr__(self, "A", tuple(map(tuple, a.tolist())))
        steps_per(self.ctrl_dt, self.scene.sim_dt, "ctrl_dt")
        if self.settle_time:
            steps_per(self.settle_time, self.scene.sim_dt, "settle_time")
        elif self.settle_time != 0:
            raise BadValue(f"settle_time must be >= 0 s, got {self.settle_time!r}")
        self.push.arrays(self.scene.n_robots)  # validates shapes and signs
        if self.imu is not None:
            if not isinstance(self.imu, ImuConfig):
                raise BadValue(f"imu must be an ImuConfig or None, got {type(self.imu)}")
            steps_per(self.imu.calibration, self.scene.sim_dt, "imu calibration")
            if self.imu.calibration > self.settle_time + 1e-12:
                raise BadValue(f"imu calibration = {self.imu.calibration} s exceeds the settle "
                               f"time {self.settle_time} s (the gyro is calibrated at rest)")
        if self.drive.kv is not None:
            # The scene integrates with explicit Euler (see models.scene); a free-spinning
            # wheel's servo is stable for kv * sim_dt / I < 2; keep a margin.
            geo = robot_geometry()
            kv_max = MAX_SERVO_STEP * geo.wheel_inertia / self.scene.sim_dt
            if self.drive.kv > kv_max:
                raise BadValue(
                    f"DriveConfig.kv={self.drive.kv} N m s/rad is too stiff for sim_dt="
                    f"{self.scene.sim_dt} s (explicit Euler, wheel inertia "
                    f"{geo.wheel_inertia:.4f} kg m^2): use kv <= {kv_max:.2f} or a smaller sim_dt"
                )
