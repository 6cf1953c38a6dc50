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

    [sensors.base]
    topic = "/ft_base/wrench"
    xyz = [0.0, 0.0, 0.05]     # T_0^b: origin of the robot base frame F_0 in the sensor frame (m)
    rpy = [0.0, 0.0, 0.0]      # rotation of F_0 relative to F_b (rad, roll-pitch-yaw)

    [alignment]
    accel_window_s = 0.051     # Savitzky-Golay window for acceleration estimation
    accel_polyorder = 3
    max_clock_offset_s = 0.05  # search range of the F/T-vs-joint clock offset
    gap_factor = 3.0           # an interval longer than gap_factor x nominal period is a gap
    time_source = "header"     # "header" (message stamps) or "log" (recorder time)
    clock_offset_s = 0.0       # fix the F/T clock offset (s) instead of estimating it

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


@dataclass(frozen=True)
class BaseSensorConfig:
    """The 6-axis F/T sensor under the base and its pose T_0^b (F_0 in F_b)."""

    topic: str | None = None
    xyz: tuple[float, float, float] = (0.0, 0.0, 0.0)
    rpy: tuple[float, float, float] = (0.0, 0.0, 0.0)
    range: tuple[float, ...] | None = None  # N, N m saturation limits (one value or six)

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
    """Collision detection on the filter's innovations (ftaudit.events)."""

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


_SECTIONS: dict[str, set[str]] = {
    "cell": {"id"},
    "robot": {
        "name",
        "urdf",
        "dh",
        "from_log",
        "ee_frame",
        "locked_joints",
        "joint_map",
        "payload",
        "description_topic",
    },
    "sensors": {"joints", "base"},
    "alignment": {f.name for f in fields(AlignmentConfig)},
    "filter": {"joints", "base", "ext_time_constant_s", "drift_time_s"},
    "detection": {f.name for f in fields(DetectionConfig)},
    "noise": {f.name for f in fields(NoiseConfig)},
}


def load_config(path: Path | None) -> CellConfig:
    """Build the configuration from defaults and, if given, a TOML cell file."""
    if path is None:
        return CellConfig()
    try:
        raw = tomllib.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError as err:
        raise ConfigError(f"cell file '{path}' does not exist; pass an existing --config") from err
    except (OSError, UnicodeDecodeError) as err:
        raise ConfigError(f"cannot read cell file '{path}': {err}") from err
    except tomllib.TOMLDecodeError as err:
        raise ConfigError(f"cell file '{path}' is not valid TOML: {err}") from err
    return _from_dict(raw, path)


def _check_keys(where: str, data: Mapping[str, Any], allowed: set[str], path: Path) -> None:
    unknown = sorted(set(data) - allowed)
    if unknown:
        raise ConfigError(
            f"cell file '{path}': unknown key(s) {unknown} in [{where}]; allowed: {sorted(allowed)}"
        )


def _table(data: Mapping[str, Any], key: str, where: str, path: Path) -> Mapping[str, Any]:
    value = data.get(key, {})
    if not isinstance(value, Mapping):
        raise ConfigError(f"cell file '{path}': [{where}] must be a table, found {value!r}")
    return value


def _vector(value: Any, n: int, where: str, path: Path) -> tuple[float, ...]:
    if (
        not isinstance(value, list | tuple)
        or len(value) != n
        or not all(isinstance(x, int | float) and not isinstance(x, bool) for x in value)
    ):
        raise ConfigError(
            f"cell file '{path}': {where} must be a list of {n} numbers, found {value!r}"
        )
    return tuple(float(x) for x in value)


def _from_dict(raw: Mapping[str, Any], path: Path) -> CellConfig:
    _check_keys("top level", raw, set(_SECTIONS), path)
    base_dir = path.parent
    robot_raw = _table(raw, "robot", "robot", path)
    _check_keys("robot", robot_raw, _SECTIONS["robot"], path)
    payload = None
    if "payload" in robot_raw:
        p = _table(robot_raw, "payload", "robot.payload", path)
        _check_keys("robot.payload", p, {"mass", "com", "inertia"}, path)
        mass = p.get("mass")
        if not isinstance(mass, int | float) or isinstance(mass, bool) or mass < 0:
            raise ConfigError(f"cell file '{path}': robot.payload.mass must be a number >= 0 (kg)")
        payload = PayloadConfig(
            mass=float(mass),
            com=_vector(p.get("com", [0, 0, 0]), 3, "robot.payload.com", path),  # type: ignore[arg-type]
            inertia=_vector(  # type: ignore[arg-type]
                p.get("inertia", [0] * 6), 6, "robot.payload.inertia", path
            ),
        )
    sources = [k for k in ("name", "urdf", "dh") if k in robot_raw] + (
        ["from_log"] if robot_raw.get("from_log") else []
    )
    if len(sources) > 1:
        raise ConfigError(f"cell file '{path}': [robot] sets {sources}; give only one model source")
    robot = RobotConfig(
        name=_opt_str(robot_raw, "name", "robot", path),
        urdf=_opt_path(robot_raw, "urdf", base_dir, path),
        dh=_opt_path(robot_raw, "dh", base_dir, path),
        from_log=bool(robot_raw.get("from_log", False)),
        ee_frame=_opt_str(robot_raw, "ee_frame", "robot", path),
        locked_joints={
            str(k): float(v) for k, v in _table(robot_raw, "locked_joints", "robot", path).items()
        },
        joint_map={
            str(k): str(v) for k, v in _table(robot_raw, "joint_map", "robot", path).items()
        },
        payload=payload,
        description_topic=_opt_str(robot_raw, "description_topic", "robot", path),
    )
    sensors = _table(raw, "sensors", "sensors", path)
    _check_keys("sensors", sensors, _SECTIONS["sensors"], path)
    joints_raw = _table(sensors, "joints", "sensors.joints", path)
    _check_keys("sensors.joints", joints_raw, {"topic", "range"}, path)
    base_raw = _table(sensors, "base", "sensors.base", path)
    _check_keys("sensors.base", base_raw, {"topic", "xyz", "rpy", "range"}, path)
    base = BaseSensorConfig(
        topic=_opt_str(base_raw, "topic", "sensors.base", path),
        xyz=_vector(base_raw.get("xyz", [0, 0, 0]), 3, "sensors.base.xyz", path),  # type: ignore[arg-type]
        rpy=_vector(base_raw.get("rpy", [0, 0, 0]), 3, "sensors.base.rpy", path),  # type: ignore[arg-type]
        range=_numbers(base_raw["range"], "sensors.base.range", path)
        if "range" in base_raw
        else None,
    )
    align_raw = dict(_table(raw, "alignment", "alignment", path))
    _check_keys("alignment", align_raw, _SECTIONS["alignment"], path)
    if "time_source" in align_raw:
        try:
            align_raw["time_source"] = TimeSource(align_raw["time_source"])
        except ValueError as err:
            raise ConfigError(
                f"cell file '{path}': alignment.time_source must be 'header' or 'log', "
                f"found {align_raw['time_source']!r}"
            ) from err
    try:
        alignment = replace(AlignmentConfig(), **align_raw)
    except TypeError as err:
        raise ConfigError(f"cell file '{path}': [alignment]: {err}") from err
    validate_alignment(alignment, f"cell file '{path}'")
    filt = _filter_config(_table(raw, "filter", "filter", path), path)
    detection = _detection_config(_table(raw, "detection", "detection", path), path)
    noise_raw = _table(raw, "noise", "noise", path)
    _check_keys("noise", noise_raw, _SECTIONS["noise"], path)
    d_noise = NoiseConfig()
    noise_cfg = NoiseConfig(
        static_velocity=_positive(
            noise_raw, "static_velocity", "noise", path, d_noise.static_velocity
        ),
        min_static_s=_positive(noise_raw, "min_static_s", "noise", path, d_noise.min_static_s),
        static=bool(noise_raw.get("static", False)),
    )
    cell_raw = _table(raw, "cell", "cell", path)
    _check_keys("cell", cell_raw, _SECTIONS["cell"], path)
    cell_id = _opt_str(cell_raw, "id", "cell", path)
    if cell_id is not None and (cell_id != cell_id.strip() or "/" in cell_id):
        raise ConfigError(
            f"cell file '{path}': cell.id {cell_id!r} must not contain '/' or surrounding spaces"
        )
    return CellConfig(
        robot=robot,
        joints=JointSensorConfig(
            topic=_opt_str(joints_raw, "topic", "sensors.joints", path),
            range=_numbers(joints_raw["range"], "sensors.joints.range", path)
            if "range" in joints_raw
            else None,
        ),
        base=base,
        alignment=alignment,
        filter=filt,
        detection=detection,
        noise=noise_cfg,
        cell_id=cell_id,
        source=path,
    )


def _numbers(value: Any, where: str, path: Path) -> tuple[float, ...]:
    items = value if isinstance(value, list) else [value]
    if not items or not all(
        isinstance(x, int | float) and not isinstance(x, bool) and x > 0 for x in items
    ):
        raise ConfigError(
            f"cell file '{path}': {where} must be a positive number or a list of them, "
            f"found {value!r}"
        )
    return tuple(float(x) for x in items)


def _positive(data: Mapping[str, Any], key: str, where: str, path: Path, default: float) -> float:
    value = data.get(key, default)
    if not isinstance(value, int | float) or isinstance(value, bool) or not value > 0:
        raise ConfigError(f"cell file '{path}': {where}.{key} must be a number > 0")
    return float(value)


def _filter_config(raw: Mapping[str, Any], path: Path) -> FilterConfig:
    _check_keys("filter", raw, _SECTIONS["filter"], path)
    layouts = {}
    for name in ("joints", "base"):
        t = _table(raw, name, f"filter.{name}", path)
        keys = {f.name for f in fields(LayoutNoiseConfig)}
        _check_keys(f"filter.{name}", t, keys, path)
        layouts[name] = LayoutNoiseConfig(
            **{k: _numbers(t[k], f"filter.{name}.{k}", path) for k in keys if k in t}
        )
    d = FilterConfig()
    return FilterConfig(
        joints=layouts["joints"],
        base=layouts["base"],
        ext_time_constant_s=_positive(
            raw, "ext_time_constant_s", "filter", path, d.ext_time_constant_s
        ),
        drift_time_s=_positive(raw, "drift_time_s", "filter", path, d.drift_time_s),
    )


def _detection_config(raw: Mapping[str, Any], path: Path) -> DetectionConfig:
    _check_keys("detection", raw, _SECTIONS["detection"], path)
    d = DetectionConfig()
    out = DetectionConfig(
        false_alarms_per_hour=_positive(
            raw, "false_alarms_per_hour", "detection", path, d.false_alarms_per_hour
        ),
        detection_probability=_positive(
            raw, "detection_probability", "detection", path, d.detection_probability
        ),
        windows_s=_numbers(raw["windows_s"], "detection.windows_s", path)
        if "windows_s" in raw
        else d.windows_s,
        release_probability=_positive(
            raw, "release_probability", "detection", path, d.release_probability
        ),
        margin_s=float(raw.get("margin_s", d.margin_s)),
        passes=int(raw.get("passes", d.passes)),
        window_s=_positive(raw, "window_s", "detection", path, d.window_s),
        target_mdf_N=_positive(raw, "target_mdf_N", "detection", path, 1.0)
        if "target_mdf_N" in raw
        else None,
    )
    if not (0 < out.detection_probability < 1 and 0 < out.release_probability < 1):
        raise ConfigError(
            f"cell file '{path}': detection probabilities must lie strictly between 0 and 1"
        )
    if out.margin_s < 0 or out.passes < 1:
        raise ConfigError(f"cell file '{path}': detection.margin_s >= 0 and passes >= 1")
    return out


def validate_alignment(cfg: AlignmentConfig, where: str) -> None:
    """Reject alignment settings that cannot work."""
    if not cfg.accel_window_s > 0:
        raise ConfigError(f"{where}: alignment.accel_window_s must be > 0 s")
    if not 2 <= cfg.accel_polyorder <= 6:
        raise ConfigError(f"{where}: alignment.accel_polyorder must be 2..6")
    if not cfg.max_clock_offset_s >= 0:
        raise ConfigError(f"{where}: alignment.max_clock_offset_s must be >= 0 s")
    if not cfg.gap_factor > 1:
        raise ConfigError(f"{where}: alignment.gap_factor must be > 1")


def _opt_str(data: Mapping[str, Any], key: str, where: str, path: Path) -> str | None:
    value = data.get(key)
    if value is None:
        return None
    if not isinstance(value, str) or not value:
        raise ConfigError(f"cell file '{path}': {where}.{key} must be a non-empty string")
    return value


def _opt_path(data: Mapping[str, Any], key: str, base_dir: Path, path: Path) -> Path | None:
    value = _opt_str(data, key, "robot", path)
    if value is None:
        return None
    p = Path(value)
    return p if p.is_absolute() else base_dir / p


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
