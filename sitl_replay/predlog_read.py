"""Read a prediction log (JSON lines, one object per Prediction) into arrays.

Lines whose ``status`` is not ``"ok"`` are counted by status and skipped: their
arrays are null by contract. A line that is not JSON, or an ``ok`` line whose arrays
are missing or of the wrong shape, is an error naming the file and line
(``PredlogError``), except a cut-short last line (the writer was killed mid-line),
which is skipped and counted as ``truncated last line``.
"""

from __future__ import annotations

import json
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

BASELINE_NAMES: tuple[str, ...] = ("straight", "const_accel", "circular")
# predictor column -> JSON field ("baselines_ned_m" entries are added by name)
PREDICTOR_FIELDS: dict[str, str] = {
    "blend": "pred_ned_m", "helix": "helix_pred_ned_m", "series": "series_pred_ned_m"}
SCALARS: tuple[str, ...] = ("k1_per_m", "k2_per_m", "dk1_ds_per_m2", "kw", "jerk_mps3")


class PredlogError(ValueError):
    """A malformed prediction log; the message is ``FILE:LINE: what is wrong``."""


@dataclass
class PredictionLog:
    """The ``ok`` lines of a prediction log as time-first arrays (N lines, H horizons).

    ``predictors`` maps "blend", "helix", "series" and each baseline name found to an
    (N, H, 3) array (NaN rows where a line lacks it). ``scalars`` maps the k1, k2,
    dk1/ds, K_W and jerk fields to (N,) arrays. ``vectors`` holds any other per-line
    3-vector field (e.g. filtered signals), (N, 3) with NaN where absent.
    ``cones`` is a list of (index, (C, E, H, 3) array) for lines with cones.
    ``alerts`` counts the alert level over every line, ``skipped`` the lines not used.
    """

    path: str
    horizons_s: np.ndarray
    t0_us: np.ndarray
    t_us: np.ndarray
    pos_ned_m: np.ndarray
    vel_ned_mps: np.ndarray
    predictors: dict[str, np.ndarray]
    pred_body_m: np.ndarray | None
    scalars: dict[str, np.ndarray]
    vectors: dict[str, np.ndarray]
    cones: list[tuple[int, np.ndarray]]
    lines_total: int
    skipped: Counter = field(default_factory=Counter)
    alerts: Counter = field(default_factory=Counter)
    alert_transitions: list[tuple[int, str]] = field(default_factory=list)
    gpws_lines: int = 0  # lines whose ``gpws`` object is not empty

    def __len__(self) -> int:
        return int(self.t0_us.shape[0])


def _err(path: str, lineno: int, msg: str) -> PredlogError:
    return PredlogError(f"{path}:{lineno}: {msg}")


def _vec_array(obj: object, shape_tail: tuple[int, ...], path: str, lineno: int,
               name: str) -> np.ndarray:
    try:
        a = np.asarray(obj, dtype=np.float64)
    except (TypeError, ValueError):
        raise _err(path, lineno, f"{name}: not an array of numbers") from None
    if a.shape[-len(shape_tail):] != shape_tail or a.ndim != len(shape_tail):
        raise _err(path, lineno, f"{name}: shape {a.shape}, expected {shape_tail}")
    return a


def read_predictions(path: str | Path) -> PredictionLog:
    """Read ``path``; raises FileNotFoundError, or PredlogError naming file and line."""
    path = Path(path)
    name = str(path)
    text = path.read_text(encoding="utf-8", errors="replace")
    lines = text.split("\n")
    complete_end = text.endswith("\n")
    if lines and lines[-1] == "":
        lines.pop()
    skipped: Counter = Counter()
    alerts: Counter = Counter()
    transitions: list[tuple[int, str]] = []
    rows: list[dict] = []
    linenos: list[int] = []
    horizons: np.ndarray | None = None
    horizons_line = 0
    last_alert = "none"
    n_total = 0
    n_gpws = 0
    for k, line in enumerate(lines):
        lineno = k + 1
        if not line.strip():
            continue
        n_total += 1
        try:
            obj = json.loads(line)
        except json.JSONDecodeError as exc:
            if k == len(lines) - 1 and not complete_end:
                skipped["truncated last line"] += 1
                continue
            raise _err(name, lineno, f"not valid JSON ({exc.msg} at column {exc.colno})"
                       ) from None
        if not isinstance(obj, dict):
            raise _err(name, lineno, f"expected a JSON object, got {type(obj).__name__}")
        for key in ("t0_us", "status"):
            if key not in obj:
                raise _err(name, lineno, f"missing field {key!r}")
        if not isinstance(obj["t0_us"], int) or isinstance(obj["t0_us"], bool):
            raise _err(name, lineno, f"t0_us: expected an integer (µs), got {obj['t0_us']!r}")
        if obj.get("gpws"):
            n_gpws += 1
        alert = obj.get("alert") or "none"
        alerts[str(alert)] += 1
        if alert != last_alert:
            transitions.append((int(obj["t0_us"]), str(alert)))
            last_alert = alert
        status = obj["status"]
        if status != "ok":
            skipped[f"status {status}"] += 1
            continue
        for key in ("horizons_s", "pos_ned_m", "vel_ned_mps", "pred_ned_m"):
            if obj.get(key) is None:
                raise _err(name, lineno, f"status ok but {key!r} is missing or null")
        h = _vec_array(obj["horizons_s"], (len(obj["horizons_s"]),), name, lineno,
                       "horizons_s")
        if horizons is None:
            horizons, horizons_line = h, lineno
        elif h.shape != horizons.shape or not np.array_equal(h, horizons):
            raise _err(name, lineno, f"horizons_s {h.tolist()} differ from line "
                       f"{horizons_line}'s {horizons.tolist()}")
        rows.append(obj)
        linenos.append(lineno)
    if horizons is None:
        horizons = np.zeros(0)
    H = horizons.shape[0]
    N = len(rows)
    t0 = np.array([r["t0_us"] for r in rows], dtype=np.int64)
    t_us = np.array([r.get("t_us", r["t0_us"]) for r in rows], dtype=np.int64)
    pos = np.full((N, 3), np.nan)
    vel = np.full((N, 3), np.nan)
    preds: dict[str, np.ndarray] = {}
    body = None
    scalars = {s: np.full(N, np.nan) for s in SCALARS}
    vectors: dict[str, np.ndarray] = {}
    cones: list[tuple[int, np.ndarray]] = []
    known = {"t0_us", "t_us", "status", "horizons_s", "pos_ned_m", "vel_ned_mps",
             "pred_body_m", "baselines_ned_m", "cones_ned_m", "alert", "gpws",
             "pred_vel_ned_mps", *PREDICTOR_FIELDS.values(), *SCALARS}
    for i, (r, lineno) in enumerate(zip(rows, linenos, strict=True)):
        pos[i] = _vec_array(r["pos_ned_m"], (3,), name, lineno, "pos_ned_m")
        vel[i] = _vec_array(r["vel_ned_mps"], (3,), name, lineno, "vel_ned_mps")
        fields = {col: r.get(f) for col, f in PREDICTOR_FIELDS.items()}
        base = r.get("baselines_ned_m") or {}
        if not isinstance(base, dict):
            raise _err(name, lineno, "baselines_ned_m: expected an object name -> array")
        fields.update(base)
        for col, val in fields.items():
            if val is None:
                continue
            arr = preds.get(col)
            if arr is None:
                arr = preds[col] = np.full((N, H, 3), np.nan)
            arr[i] = _vec_array(val, (H, 3), name, lineno,
                                PREDICTOR_FIELDS.get(col, f"baselines_ned_m.{col}"))
        if r.get("pred_body_m") is not None:
            if body is None:
                body = np.full((N, H, 3), np.nan)
            body[i] = _vec_array(r["pred_body_m"], (H, 3), name, lineno, "pred_body_m")
        for s in SCALARS:
            v = r.get(s)
            if isinstance(v, int | float) and not isinstance(v, bool):
                scalars[s][i] = float(v)
        if r.get("cones_ned_m") is not None:
            c = np.asarray(r["cones_ned_m"], dtype=np.float64)
            if c.ndim != 4 or c.shape[2:] != (H, 3):
                raise _err(name, lineno, f"cones_ned_m: shape {c.shape}, expected "
                           f"(C, E, {H}, 3)")
            cones.append((i, c))
        for key, v in r.items():
            if key in known or not isinstance(v, list) or len(v) != 3:
                continue
            if not all(isinstance(x, int | float) and not isinstance(x, bool) for x in v):
                continue
            arr = vectors.get(key)
            if arr is None:
                arr = vectors[key] = np.full((N, 3), np.nan)
            arr[i] = v
    order = ["blend", "helix", "series", *BASELINE_NAMES]
    preds = {k: preds[k] for k in sorted(preds, key=lambda k: (
        order.index(k) if k in order else len(order), k))}
    return PredictionLog(path=name, horizons_s=horizons, t0_us=t0, t_us=t_us, pos_ned_m=pos,
                         vel_ned_mps=vel, predictors=preds, pred_body_m=body, scalars=scalars,
                         vectors=vectors, cones=cones, lines_total=n_total, skipped=skipped,
                         alerts=alerts, alert_transitions=transitions, gpws_lines=n_gpws)


__all__ = ["BASELINE_NAMES", "PREDICTOR_FIELDS", "PredictionLog", "PredlogError",
           "read_predictions"]
