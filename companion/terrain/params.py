"""Parameters of the ground-proximity logic (config section ``gpws``), SI units."""

from __future__ import annotations

import math
from dataclasses import dataclass, fields


def path_horizon_s(caution_lookahead_steady_s: float, caution_lookahead_transient_s: float,
                   escape_search_s: float, reaction_delay_s: float) -> float:
    """How far the predicted path handed to ``assess`` should reach: the longest
    look-ahead, and far enough for the latest searched escape to be checked."""
    return max(caution_lookahead_steady_s, caution_lookahead_transient_s,
               escape_search_s + reaction_delay_s)


def path_steps(horizon_s: float, path_dt_s: float) -> int:
    """Steps of ``path_dt_s`` in a path of ``horizon_s`` (the last one may be short)."""
    return math.ceil(horizon_s / path_dt_s - 1e-9)


def escape_starts(search_s: float, delay_step_s: float) -> int:
    """Escape start delays searched: 0, ``delay_step_s``, ... up to ``search_s``."""
    return math.floor(search_s / delay_step_s + 1e-9) + 1


def escape_steps(escape_duration_s: float, path_dt_s: float) -> int:
    """Steps of ``path_dt_s`` along one escape path, at least one."""
    return max(math.ceil(escape_duration_s / path_dt_s), 1)


@dataclass(frozen=True, slots=True)
class GpwsParams:
    """Ground-proximity alerting: buffers, look-aheads, escape model, hysteresis.

    Look-aheads follow the maneuver state K_W of the blend (the paper: long horizons in
    steady flight, short in transients): T = K_W T_steady + (1 - K_W) T_transient.
    Angles in rad, rates in rad/s; the config gives them in degrees (``*_deg``,
    ``*_dps``) and the loader converts.
    """

    clearance_buffer_m: float = 30.0  # alert when the path comes closer than this to terrain
    # the buffer grows along the predicted path as 1/2 a t^2 (t after the state): the drift
    # of an unmodelled normal acceleration a, the prediction's uncertainty (5 m at 14 s)
    buffer_growth_mps2: float = 0.05
    caution_lookahead_steady_s: float = 22.0
    caution_lookahead_transient_s: float = 15.0
    warning_lookahead_steady_s: float = 15.0
    warning_lookahead_transient_s: float = 12.0
    path_dt_s: float = 0.25  # step of the predicted path and of the escape paths
    reaction_delay_s: float = 1.0  # pilot/autopilot delay before an escape starts
    n_max: float = 4.0  # escape pull load factor
    load_onset_per_s: float = 5.0  # load-factor rise rate at the start of the pull, 1/s
    roll_rate_radps: float = math.radians(60.0)  # escape roll-rate limit
    bank_limit_rad: float = math.radians(45.0)  # bank of the climbing-turn escapes
    escape_climb_rad: float = math.radians(20.0)  # the pull stops at this climb angle
    escape_duration_s: float = 10.0  # each escape is checked this long after it starts
    escape_search_s: float = 15.0  # latest escape start delay searched
    escape_delay_step_s: float = 1.0  # step of the escape start-delay search
    escape_margin_s: float = 2.0  # WARNING when the last escape is this close or closed
    # the escape search runs at most this often; between, its time to the last escape is
    # carried forward (less the time since), except near escape_margin_s. 0: every output
    escape_interval_s: float = 0.25
    alert_hold_s: float = 3.0  # an alert level holds at least this long
    alert_clear_s: float = 2.0  # and lowers only after its cause has been absent this long
    mode1_enabled: bool = True
    mode2_enabled: bool = True
    envelope_scale: float = 1.0  # scale of the mode 1/2 envelopes' heights and speeds
    mode2_pull_up_after_s: float = 2.0  # mode 2 caution becomes a warning after this
    # upper limit of the mode 2 envelope (times envelope_scale) while the predicted path
    # is checked against known terrain. EGPWS lowers mode 2 "to the TSO minimums" when its
    # terrain alerting is available (965-1176-601 Rev D, 1.3.1.2; the mode 2B top is
    # 789 ft, 240 m). Here the closure rate comes from the same terrain model as the path
    # check (no radio altimeter), so with a valid prediction mode 2 adds no independent
    # information, only nuisances over steep ridges that the path clears: default 0, mode 2
    # only while there is no prediction; >= 747 m: the full envelope always.
    mode2_top_with_prediction_m: float = 0.0

    def __post_init__(self) -> None:
        checks: dict[str, tuple[float, float]] = {
            "clearance_buffer_m": (0.0, 2000.0),
            "buffer_growth_mps2": (0.0, 10.0),
            "caution_lookahead_steady_s": (0.5, 300.0),
            "caution_lookahead_transient_s": (0.5, 300.0),
            "warning_lookahead_steady_s": (0.5, 300.0),
            "warning_lookahead_transient_s": (0.5, 300.0),
            "path_dt_s": (0.01, 2.0),
            "reaction_delay_s": (0.0, 10.0),
            "n_max": (1.05, 15.0),
            "load_onset_per_s": (0.1, 100.0),
            "roll_rate_radps": (math.radians(1.0), math.radians(720.0)),
            "bank_limit_rad": (0.0, math.radians(85.0)),
            "escape_climb_rad": (math.radians(1.0), math.radians(80.0)),
            "escape_duration_s": (0.5, 120.0),
            "escape_search_s": (0.0, 300.0),
            "escape_delay_step_s": (0.05, 10.0),
            "escape_margin_s": (0.0, 60.0),
            "escape_interval_s": (0.0, 5.0),
            "alert_hold_s": (0.0, 60.0),
            "alert_clear_s": (0.0, 60.0),
            "envelope_scale": (0.01, 10.0),
            "mode2_pull_up_after_s": (0.0, 60.0),
            "mode2_top_with_prediction_m": (0.0, 2000.0),
        }
        for f in fields(self):
            value = getattr(self, f.name)
            if f.name in checks:
                lo, hi = checks[f.name]
                if not isinstance(value, (int, float)) or isinstance(value, bool) \
                        or not math.isfinite(value) or not lo <= value <= hi:
                    raise ValueError(f"{f.name}: must be within [{lo:g}, {hi:g}], got {value!r}")
            elif not isinstance(value, bool):
                raise ValueError(f"{f.name}: must be true or false, got {value!r}")
        if self.warning_lookahead_steady_s > self.caution_lookahead_steady_s:
            raise ValueError("warning_lookahead_steady_s: must not exceed "
                             "caution_lookahead_steady_s")
        if self.warning_lookahead_transient_s > self.caution_lookahead_transient_s:
            raise ValueError("warning_lookahead_transient_s: must not exceed "
                             "caution_lookahead_transient_s")

    def lookaheads_s(self, kw: float) -> tuple[float, float]:
        """(caution, warning) look-aheads for the maneuver state K_W (1 steady, 0 transient)."""
        w = min(max(float(kw), 0.0), 1.0) if math.isfinite(kw) else 0.0
        caution = (w * self.caution_lookahead_steady_s
                   + (1.0 - w) * self.caution_lookahead_transient_s)
        warning = (w * self.warning_lookahead_steady_s
                   + (1.0 - w) * self.warning_lookahead_transient_s)
        return caution, warning

    @property
    def path_horizon_s(self) -> float:
        """``path_horizon_s`` of these look-aheads and this escape search."""
        return path_horizon_s(self.caution_lookahead_steady_s,
                              self.caution_lookahead_transient_s, self.escape_search_s,
                              self.reaction_delay_s)
