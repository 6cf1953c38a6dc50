"""The cell configuration: defaults, then the TOML cell file, then CLI flags; frozen and validated.

A cell file (all sections optional)::

    [cell]
    id = "cell-07"             # the cell's id in a fleet batch (default: the log's folder name)

    [robot]
    name = "lwa4d"            # or: urdf = "arm.urdf" | dh = "arm_dh.toml" | from_log = true
    ee_frame = "ee"
    locked_joints = { finger_joint1 = 0.0 }
    joint_map = { log_joint_name = "model_joint_name" }
    description_topic = "/robot_description"   # of several URDFs in the log, the arm's

    [robot.payload]
    mass = 1.5                 # kg
    com = [0.0, 0.0, 0.05]     # m, EE frame
    inertia = [0.002, 0.002, 0.001, 0.0, 0.0, 0.0]   # kg m^2 about COM: ixx iyy izz ixy ixz iyz

    [sensors.joints]
    topic = "/joint_states"
    sign = [1, -1, 1, 1, 1, 1, 1]   # measured effort x sign x scale (one value or one per joint,
    scale = 1.0                     # model joint order): a sensor wired or geared differently

    [sensors.base]
    topic = "/ft_base/wrench"
    xyz = [0.0, 0.0, 0.05]     # T_0^b: origin of the robot base frame F_0 in the sensor frame (m)
    rpy = [0.0, 0.0, 0.0]      # rotation of F_0 relative to F_b (rad, roll-pitch-yaw)
    sign = 1                   # measured wrench x sign x scale (one value or six: fx..mz)
    scale = 1.0

    [alignment]
    accel_window_s = 0.051     # Savitzky-Golay window for acceleration estimation
    accel_polyorder = 3
    max_clock_offset_s = 0.05  # search range of the F/T-vs-joint clock offset
    gap_factor = 3.0           # an interval longer than gap_factor x nominal period is a gap
    time_source = "header"     # "header" (message stamps) or "log" (recorder time)
    clock_offset_s = 0.0       # fix the F/T clock offset (s) instead of estimating it
    velocity_lag_s = 0.0       # fix the joint velocities' lag behind the efforts (s) instead

    [filter]                   # residual Kalman filter; noise is estimated from the log unless set
    ext_time_constant_s = 0.005
    drift_time_s = 600.0
    [filter.base]
    noise_std = [0.3, 0.3, 0.3, 0.02, 0.02, 0.02]   # N, N m (one value or one per channel)
    bias_rw = 0.01             # unit/sqrt(s)
    drift_rw = 1e-5            # unit/s/sqrt(s)

    [detection]
    false_alarms_per_hour = 1.0
    detection_probability = 0.99
    windows_s = [0.005, 0.02, 0.1, 0.5, 2.0]
    window_s = 0.1             # contact duration assumed for the minimum detectable force
    target_mdf_N = 50.0        # what sensor noise reaches this p95 MDF? (default: 65 N, ISO face)

Only TOML is parsed (tomllib); nothing is evaluated.
"""

from __future__ import annotations

import enum
import tomllib
from collections.abc import Mapping
from dataclasses import dataclass, field, fields, replace
from pathlib import Path
from typing import Any

import numpy as np

from ftaudit.errors import ConfigError
from ftaudit.safe_read import read_text
from ftaudit.validation import (
    Choice,
    Flag,
    Map,
    Number,
    Numbers,
    Sign,
    Table,
    Text,
    Vector,
    check,
)


class TimeSource(enum.Enum):
    """Which clock defines a sample's time on the common grid."""

    HEADER = "header"
    LOG = "log"


@dataclass(frozen=True)
class PayloadConfig:
    """A rigid payload on the EE frame: kg, m (EE frame), kg m^2 about the COM."""

    mass: float
    com: tuple[float, float, float] = (0.0, 0.0, 0.0)
    inertia: tuple[float, float, float, float, float, float] = (0.0, 0.0, 0.0, 0.0, 0.0, 0.0)

    def inertia_matrix(self) -> np.ndarray:
        ixx, iyy, izz, ixy, ixz, iyz = self.inertia
        return np.array([[ixx, ixy, ixz], [ixy, iyy, iyz], [ixz, iyz, izz]])


@dataclass(frozen=True)
class RobotConfig:
    """Where the robot model comes from; exactly one of name/urdf/dh/from_log (or none: auto)."""

    name: str | None = None
    urdf: Path | None = None
    dh: Path | None = None
    from_log: bool = False
    ee_frame: str | None = None
    locked_joints: Mapping[str, float] = field(default_factory=dict)
    joint_map: Mapping[str, str] = field(default_factory=dict)
    payload: PayloadConfig | None = None
    description_topic: str | None = None  # the log's robot description to use, of several


@dataclass(frozen=True)
class JointSensorConfig:
    """Output-side joint torque sensors: the JointState topic whose effort field they fill."""

    topic: str | None = None
    range: tuple[float, ...] | None = None  # N m, saturation limit (one value or per joint)
    sign: tuple[float, ...] | None = None  # +-1: measured effort x sign x scale (one or per joint)
    scale: tuple[float, ...] | None = None  # > 0 (a gear ratio, a unit)


@dataclass(frozen=True)
class BaseSensorConfig:
    """The 6-axis F/T sensor under the base and its pose T_0^b (F_0 in F_b)."""

    topic: str | None = None
    xyz: tuple[float, float, float] = (0.0, 0.0, 0.0)
    rpy: tuple[float, float, float] = (0.0, 0.0, 0.0)
    range: tuple[float, ...] | None = None  # N, N m saturation limits (one value or six)
    sign: tuple[float, ...] | None = None  # +-1: measured wrench x sign x scale (one or six)
    scale: tuple[float, ...] | None = None  # > 0 (a unit)

    def pose(self) -> np.ndarray:
        """T_0^b as a 4x4 homogeneous matrix (R = Rz(yaw) Ry(pitch) Rx(roll), URDF convention)."""
        return pose_matrix(self.xyz, self.rpy)


@dataclass(frozen=True)
class AlignmentConfig:
    """Time-grid, clock-offset and acceleration-estimation settings."""

    accel_window_s: float = 0.051
    accel_polyorder: int = 3
    max_clock_offset_s: float = 0.05
    gap_factor: float = 3.0
    time_source: TimeSource = TimeSource.HEADER
    clock_offset_s: float | None = None  # None: estimate; a number fixes the F/T clock offset
    velocity_lag_s: float | None = None  # None: estimate; a number fixes the velocities' lag


@dataclass(frozen=True)
class LayoutNoiseConfig:
    """Noise of one layout's residual, overriding the estimate from the log (one value for all
    channels, or one per channel). noise_std: white measurement noise sigma (channel unit);
    bias_rw: bias random-walk intensity sqrt(q_b) (unit/sqrt(s)); drift_rw: drift-rate
    random-walk intensity sqrt(q_d) (unit/s/sqrt(s))."""

    noise_std: tuple[float, ...] | None = None
    bias_rw: tuple[float, ...] | None = None
    drift_rw: tuple[float, ...] | None = None


@dataclass(frozen=True)
class FilterConfig:
    """The residual Kalman filter (ftaudit.kalman) and its noise model."""

    joints: LayoutNoiseConfig = field(default_factory=LayoutNoiseConfig)
    base: LayoutNoiseConfig = field(default_factory=LayoutNoiseConfig)
    ext_time_constant_s: float = 0.005  # time constant of the external-effect estimate in events
    drift_time_s: float = 600.0  # default q_d = q_b / drift_time_s^2


@dataclass(frozen=True)
class DetectionConfig:
    """Collision detection on the filter's innovations (ftaudit.detect)."""

    false_alarms_per_hour: float = 1.0
    detection_probability: float = 0.99
    windows_s: tuple[float, ...] = (0.005, 0.02, 0.1, 0.5, 2.0)
    release_probability: float = 0.99  # an event ends when the statistic is below this quantile
    margin_s: float = 0.02  # the bias stays frozen this long around each event
    passes: int = 4
    window_s: float = 0.1  # contact duration assumed for the minimum detectable force
    target_mdf_N: float | None = None  # target p95 minimum detectable force; None: the lowest
    # ISO/TS 15066 quasi-static limit (65 N, face)


@dataclass(frozen=True)
class NoiseConfig:
    """The sensor-noise study (ftaudit.noise)."""

    static_velocity: float = 0.01  # rad/s: every joint slower than this is at rest
    min_static_s: float = 1.0  # shortest static segment used
    static: bool = False  # the whole log is static (a sensor-noise recording)


@dataclass(frozen=True)
class CellConfig:
    """The whole resolved configuration of one analysis."""

    robot: RobotConfig = field(default_factory=RobotConfig)
    joints: JointSensorConfig = field(default_factory=JointSensorConfig)
    base: BaseSensorConfig = field(default_factory=BaseSensorConfig)
    alignment: AlignmentConfig = field(default_factory=AlignmentConfig)
    filter: FilterConfig = field(default_factory=FilterConfig)
    detection: DetectionConfig = field(default_factory=DetectionConfig)
    noise: NoiseConfig = field(default_factory=NoiseConfig)
    cell_id: str | None = None  # [cell] id; batch takes the log's folder name when None
    source: Path | None = None

    def as_dict(self) -> dict[str, Any]:
        """The resolved configuration as plain JSON data (the report's reproduction block)."""
        out: dict[str, Any] = _plain(self)
        return out


def pose_matrix(xyz: tuple[float, float, float], rpy: tuple[float, float, float]) -> np.ndarray:
    """Homogeneous 4x4 from a translation and URDF roll-pitch-yaw (R = Rz Ry Rx)."""
    r, p, y = rpy
    cr, sr, cp, sp, cy, sy = np.cos(r), np.sin(r), np.cos(p), np.sin(p), np.cos(y), np.sin(y)
    rot = np.array(
        [
            [cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
            [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
            [-sp, cp * sr, cp * cr],
        ]
    )
    out = np.eye(4)
    out[:3, :3] = rot
    out[:3, 3] = xyz
    return out


def _plain(obj: Any) -> Any:
    if hasattr(obj, "__dataclass_fields__"):
        return {f.name: _plain(getattr(obj, f.name)) for f in fields(obj)}
    if isinstance(obj, enum.Enum):
        return obj.value
    if isinstance(obj, Path):
        return str(obj)
    if isinstance(obj, Mapping):
        return {str(k): _plain(v) for k, v in obj.items()}
    if isinstance(obj, tuple | list):
        return [_plain(v) for v in obj]
    return obj


_POSITIVE = Number(gt=0)
_PROBABILITY = Number(gt=0, lt=1)
_LAYOUT_NOISE = Table({k.name: Numbers() for k in fields(LayoutNoiseConfig)})
_SIGN = Numbers(Sign())
_SCALE = Numbers(Number(gt=0, le=1e6))
SCHEMA = Table(
    {
        "cell": Table(
            {
                "id": Text(
                    lambda s: s == s.strip() and "/" not in s and s.isprintable(),
                    "without '/', control characters or end spaces",
                    most=200,
                )
            }
        ),
        "robot": Table(
            {
                "name": Text(),
                "urdf": Text(),
                "dh": Text(),
                "from_log": Flag(),
                "ee_frame": Text(),
                "locked_joints": Map(Number(unit="rad or m")),
                "joint_map": Map(Text()),
                "description_topic": Text(),
                "payload": Table(
                    {"mass": Number(ge=0, unit="kg"), "com": Vector(3), "inertia": Vector(6)},
                    required=frozenset({"mass"}),
                ),
            }
        ),
        "sensors": Table(
            {
                "joints": Table(
                    {"topic": Text(), "range": Numbers(), "sign": _SIGN, "scale": _SCALE}
                ),
                "base": Table(
                    {
                        "topic": Text(),
                        "xyz": Vector(3),
                        "rpy": Vector(3),
                        "range": Numbers(),
                        "sign": _SIGN,
                        "scale": _SCALE,
                    }
                ),
            }
        ),
        "alignment": Table(
            {
                "accel_window_s": Number(gt=0, unit="s"),
                "accel_polyorder": Number(ge=2, le=6, integer=True),
                "max_clock_offset_s": Number(ge=0, unit="s"),
                "gap_factor": Number(gt=1),
                "time_source": Choice(tuple(t.value for t in TimeSource), TimeSource),
                "clock_offset_s": Number(unit="s"),
                "velocity_lag_s": Number(unit="s"),
            }
        ),
        "filter": Table(
            {
                "joints": _LAYOUT_NOISE,
                "base": _LAYOUT_NOISE,
                "ext_time_constant_s": Number(gt=0, unit="s"),
                "drift_time_s": Number(gt=0, unit="s"),
            }
        ),
        "detection": Table(
            {
                "false_alarms_per_hour": _POSITIVE,
                "detection_probability": _PROBABILITY,
                "windows_s": Numbers(Number(gt=0, unit="s")),
                "release_probability": _PROBABILITY,
                "margin_s": Number(ge=0, unit="s"),
                "passes": Number(ge=1, le=100, integer=True),
                "window_s": Number(gt=0, unit="s"),
                "target_mdf_N": Number(gt=0, unit="N"),
            }
        ),
        "noise": Table(
            {
                "static_velocity": Number(gt=0, unit="rad/s"),
                "min_static_s": Number(gt=0, unit="s"),
                "static": Flag(),
            }
        ),
    }
)
"""The cell file's keys: each a rule (type, range, finiteness) checked by ftaudit.validation;
a key left out takes the default of its dataclass field above."""


MAX_CELL_BYTES = 1024 * 1024


def load_config(path: Path | None) -> CellConfig:
    """Build the configuration from defaults and, if given, a TOML cell file."""
    if path is None:
        return CellConfig()
    if not path.exists():
        raise ConfigError(f"cell file '{path}' does not exist; pass an existing --config")
    text = read_text(path, "cell file", limit=MAX_CELL_BYTES, error=ConfigError)
    try:
        raw = tomllib.loads(text)
    except tomllib.TOMLDecodeError as err:
        raise ConfigError(f"cell file '{path}' is not valid TOML: {err}") from err
    except RecursionError as err:
        raise ConfigError(
            f"cell file '{path}' nests arrays or tables too deeply to parse; flatten it"
        ) from err
    return _from_dict(raw, path)


def _from_dict(raw: Mapping[str, Any], path: Path) -> CellConfig:
    def bad(msg: str) -> ConfigError:
        return ConfigError(f"cell file '{path}': {msg}")

    c = check(raw, SCHEMA, bad)
    robot = dict(c.get("robot", {}))
    sources = [k for k in ("name", "urdf", "dh") if k in robot] + (
        ["from_log"] if robot.get("from_log") else []
    )
    if len(sources) > 1:
        raise bad(f"[robot] sets {sources}; give only one model source")
    for key in ("urdf", "dh"):
        if key in robot:
            robot[key] = path.parent / robot[key]  # relative to the cell file; absolute kept
    if "payload" in robot:
        robot["payload"] = PayloadConfig(**robot["payload"])
    sensors = c.get("sensors", {})
    filt = dict(c.get("filter", {}))
    for layout in ("joints", "base"):
        filt[layout] = LayoutNoiseConfig(**filt.get(layout, {}))
    return CellConfig(
        robot=RobotConfig(**robot),
        joints=JointSensorConfig(**sensors.get("joints", {})),
        base=BaseSensorConfig(**sensors.get("base", {})),
        alignment=AlignmentConfig(**c.get("alignment", {})),
        filter=FilterConfig(**filt),
        detection=DetectionConfig(**c.get("detection", {})),
        noise=NoiseConfig(**c.get("noise", {})),
        cell_id=c.get("cell", {}).get("id"),
        source=path,
    )


def with_overrides(cfg: CellConfig, **robot: Any) -> CellConfig:
    """Apply CLI flags on top of the file configuration (robot source, topics)."""
    robot_cfg = cfg.robot
    base_cfg = cfg.base
    joints_cfg = cfg.joints
    if robot.get("robot"):
        spec = str(robot["robot"])
        if spec.endswith(".urdf") or spec.endswith(".xml"):
            robot_cfg = replace(robot_cfg, name=None, urdf=Path(spec), dh=None, from_log=False)
        elif spec.endswith(".toml"):
            robot_cfg = replace(robot_cfg, name=None, urdf=None, dh=Path(spec), from_log=False)
        elif spec == "log":
            robot_cfg = replace(robot_cfg, name=None, urdf=None, dh=None, from_log=True)
        else:
            robot_cfg = replace(robot_cfg, name=spec, urdf=None, dh=None, from_log=False)
    if robot.get("joint_topic"):
        joints_cfg = replace(joints_cfg, topic=str(robot["joint_topic"]))
    if robot.get("base_topic"):
        base_cfg = replace(base_cfg, topic=str(robot["base_topic"]))
    return replace(cfg, robot=robot_cfg, base=base_cfg, joints=joints_cfg)


def check_joint_map(cfg: CellConfig, log_joints: tuple[str, ...], where: str) -> None:
    """Every ``[robot] joint_map`` key names a joint of the log (``where``: its topic and file);
    a key that matches none is a typo or a map for another log, so it is refused (ConfigError)."""
    unknown = [k for k in cfg.robot.joint_map if k not in log_joints]
    if unknown:
        cell = f" in {cfg.source}" if cfg.source is not None else ""
        raise ConfigError(
            f"[robot] joint_map{cell} maps {unknown[0]!r}, which is no joint of {where}; its "
            f"joints: {list(log_joints)}; use a log joint name as the key or remove the entry"
        )
