"""The replay sensor-log CSV (input of `medportd replay`) and the estimate CSV (its output).

Sensor log: a header line, then rows in time order, columns (any order, extra columns ignored):

    t_s,source,x_m,y_m,z_m,roll_rad,pitch_rad,yaw_rad,p_radps,q_radps,r_radps,ax_mps2,ay_mps2,az_mps2

- `t_s`: sample time [s] (any epoch; the daemon's monotonic clock).
- `source` = `qtm`: x_m..yaw_rad are the pose in the world (QTM) frame, Z-Y-X Euler angles of
  R_world<-body; all six empty or `nan` means an untracked frame (no measurement). The IMU
  fields are empty.
- `source` = `imu`: p_radps..r_radps are body rates, ax_mps2..az_mps2 the body specific force
  (+9.81 on z when level at rest); the pose fields are empty.

Bad rows (unparsable time, unknown source, a partly given or non-finite pose, missing IMU
fields, time going backwards) are dropped and counted, never raised. `format_sensor_row` writes
a row in exactly this format (for `export-log` and tests).

Estimate CSV: one row per tick,
`t_s,x_m,y_m,z_m,vx_mps,vy_mps,vz_mps,roll_rad,pitch_rad,yaw_rad,sx_m,sy_m,sz_m`
(sx.. = 1 sigma of position), plus `px_m,py_m,pz_m` (the prediction `--predict S` ahead) when
asked; `nan` before the filter is initialised.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

SENSOR_LOG_COLUMNS = ("t_s", "source", "x_m", "y_m", "z_m", "roll_rad", "pitch_rad", "yaw_rad",
                      "p_radps", "q_radps", "r_radps", "ax_mps2", "ay_mps2", "az_mps2")
POSE_COLUMNS = SENSOR_LOG_COLUMNS[2:8]
IMU_COLUMNS = SENSOR_LOG_COLUMNS[8:14]
ESTIMATE_COLUMNS = ("t_s", "x_m", "y_m", "z_m", "vx_mps", "vy_mps", "vz_mps", "roll_rad",
                    "pitch_rad", "yaw_rad", "sx_m", "sy_m", "sz_m")
PREDICTION_COLUMNS = ("px_m", "py_m", "pz_m")


class SensorLogFormatError(ValueError):
    """The file is not a sensor log at all (missing header columns)."""


@dataclass(frozen=True)
class SensorRecord:
    """One valid row. `values` is the pose (x, y, z, roll, pitch, yaw) for qtm (None when
    untracked), or (p, q, r, ax, ay, az) for imu."""
    t_s: float
    source: str
    values: tuple[float, ...] | None


@dataclass
class SensorLogCounters:
    rows: int = 0
    qtm: int = 0
    qtm_untracked: int = 0
    imu: int = 0
    malformed: int = 0
    out_of_order: int = 0
    malformed_lines: list[int] = field(default_factory=list)   # first few, for the message

    def as_dict(self) -> dict:
        return {"rows": self.rows, "qtm": self.qtm, "qtm_untracked": self.qtm_untracked,
                "imu": self.imu, "malformed": self.malformed, "out_of_order": self.out_of_order}


def _number(text: str) -> float | None:
    """A field as float; None if empty; raises ValueError if not a number."""
    text = text.strip()
    if text == "":
        return None
    return float(text)


def parse_header(header: list[str]) -> dict[str, int]:
    """Column name -> index. Raises SensorLogFormatError when a required column is absent."""
    index = {name.strip(): i for i, name in enumerate(header)}
    missing = [c for c in SENSOR_LOG_COLUMNS if c not in index]
    if missing:
        raise SensorLogFormatError("not a sensor log: missing column(s) " + ", ".join(missing)
                                   + "; expected header " + ",".join(SENSOR_LOG_COLUMNS))
    return index


def parse_row(row: list[str], index: dict[str, int]) -> SensorRecord | None:
    """One data row -> SensorRecord, or None when it is malformed (never raises)."""
    try:
        fields = [row[index[c]] if index[c] < len(row) else "" for c in SENSOR_LOG_COLUMNS]
        t_s = _number(fields[0])
        if t_s is None or not math.isfinite(t_s):
            return None
        source = fields[1].strip().lower()
        pose = [_number(f) for f in fields[2:8]]
        rates_force = [_number(f) for f in fields[8:14]]
    except (ValueError, TypeError, KeyError):
        return None
    if source == "qtm":
        given = [v for v in pose if v is not None and not math.isnan(v)]
        if not given:
            return SensorRecord(t_s, "qtm", None)                  # untracked
        if len(given) != 6 or not all(math.isfinite(v) for v in given):
            return None
        return SensorRecord(t_s, "qtm", tuple(given))
    if source == "imu":
        if any(v is None or not math.isfinite(v) for v in rates_force):
            return None
        return SensorRecord(t_s, "imu", tuple(rates_force))
    return None


def read_sensor_log(lines, counters: SensorLogCounters):
    """Yield valid SensorRecords in time order from CSV text lines; bad rows are counted in
    `counters` and skipped. Raises SensorLogFormatError if the header is not a sensor log."""
    import csv

    reader = csv.reader(lines)
    header = next(reader, None)
    if header is None:
        raise SensorLogFormatError("empty file: expected header " + ",".join(SENSOR_LOG_COLUMNS))
    index = parse_header(header)
    last_t = -math.inf
    for line_no, row in enumerate(reader, start=2):
        if not row or all(not f.strip() for f in row):
            continue
        counters.rows += 1
        record = parse_row(row, index)
        if record is None:
            counters.malformed += 1
            if len(counters.malformed_lines) < 10:
                counters.malformed_lines.append(line_no)
            continue
        if record.t_s < last_t:
            counters.out_of_order += 1
            continue
        last_t = record.t_s
        if record.source == "qtm":
            counters.qtm += 1
            if record.values is None:
                counters.qtm_untracked += 1
        else:
            counters.imu += 1
        yield record


def _fmt(v) -> str:
    if v is None:
        return ""
    v = float(v)
    return "nan" if math.isnan(v) else repr(v)


def format_sensor_row(t_s: float, source: str, pose=None, imu=None) -> str:
    """One sensor-log line (no newline). `pose`: (x, y, z, roll, pitch, yaw) or None
    (untracked) for qtm; `imu`: (p, q, r, ax, ay, az) for imu."""
    if source == "qtm":
        pose_f = [_fmt(v) for v in pose] if pose is not None else [""] * 6
        return ",".join([repr(float(t_s)), "qtm", *pose_f, *([""] * 6)])
    if source == "imu":
        return ",".join([repr(float(t_s)), "imu", *([""] * 6), *[_fmt(v) for v in imu]])
    raise ValueError(f"source must be qtm or imu, got {source!r}")
