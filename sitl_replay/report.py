"""Figures in the spirit of the paper's, and a markdown summary, for ``evaluate --report``.

- ``fig2_signals.png``: accelerometers and gyros (raw from the tlog, filtered, true),
  angular accelerations (filtered, true), k1 and k2 (the service's, from the prediction log,
  and the truth's: k1 = |V x a| / |V|^3, k2 = det(V, a, A) / |V x a|^2). "Filtered" is
  the service's own smoother (``companion.estimation.SensorSmoother`` with the
  ``--config`` file's smoother section, or the core's defaults) run over the tlog's
  HIGHRES_IMU, drawn at the time it is available (sample time + L T), as the paper does.
- ``fig3_error_vs_s0.png``: error in % of s against the arc length s0 at t0, helix,
  series and blend, one panel per horizon.
- ``fig4_trajectory.png``: the true 3-D path with the predicted paths (and the cones
  of feasible positions when the log has ``cones_ned_m``) at four t0.
- ``fig5_cockpit.png``: the pilot's view along x_B at the same t0: predicted path
  ``pred_body_m`` and the true path projected on the image plane (y/x, z/x), horizon.
- ``summary.md``: the tables of ``evaluate`` and the figure list.

matplotlib (Agg) is imported here only, so evaluation without ``--report`` never loads it.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from sitl_replay import scoring
from sitl_replay.evaluate import Evaluation, format_header, format_tables
from sitl_replay.predlog_read import PredictionLog

FT_M = 0.3048
G0 = 9.80665
COLORS = {"helix": "tab:blue", "series": "tab:orange", "blend": "black",
          "straight": "tab:gray", "const_accel": "tab:green", "circular": "tab:purple"}
CONE_COLORS = ("tab:green", "tab:purple", "tab:cyan")


def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def read_raw_imu(tlog_path: str | Path) -> dict[str, np.ndarray]:
    """HIGHRES_IMU of a tlog: time_us (N,), accel (N, 3) m/s^2, gyro (N, 3) rad/s."""
    from pymavlink.dialects.v20 import common

    from sitl_replay.tlog import iter_tlog, packet_msgid

    mav = common.MAVLink(None)
    mav.robust_parsing = True
    t, acc, gyr = [], [], []
    imu_id = common.MAVLINK_MSG_ID_HIGHRES_IMU
    for _, pkt in iter_tlog(tlog_path):
        if packet_msgid(pkt) != imu_id:
            continue
        try:
            m = mav.decode(bytearray(pkt))
        except Exception:  # a corrupt packet is skipped, as a receiver would
            continue
        t.append(m.time_usec)
        acc.append((m.xacc, m.yacc, m.zacc))
        gyr.append((m.xgyro, m.ygyro, m.zgyro))
    return {"time_us": np.array(t, dtype=np.int64), "accel": np.array(acc).reshape(-1, 3),
            "gyro": np.array(gyr).reshape(-1, 3)}


def _smooth(raw: dict[str, np.ndarray], smoother_params=None) -> dict[str, np.ndarray] | None:
    """The service's smoother over the raw IMU: estimates at their availability time.
    ``smoother_params`` (a SmootherParams) defaults to the core's defaults at the
    tlog's IMU rate."""
    try:
        from companion.estimation import SensorSmoother
        from companion.params import SmootherParams
    except ImportError:
        return None
    n = raw["time_us"].size
    if n < 100:
        return None
    dt_us = float(np.median(np.diff(raw["time_us"])))
    params = smoother_params or SmootherParams(imu_rate_hz=1e6 / dt_us)
    ss = SensorSmoother(params)
    acc, gyr = ss.smooth(raw["accel"], raw["gyro"])
    m = acc.shape[0]
    return {"time_us": raw["time_us"][:m] + round(ss.lag * dt_us), "acc": acc,
            "gyro": gyr, "lag": ss.lag, "delay_s": ss.delay_s}


def _t_rel(time_us: np.ndarray, t0_us: int) -> np.ndarray:
    return (np.asarray(time_us) - t0_us) * 1e-6


def _shade(ax, ev: Evaluation, scale: float = 1.0, use_s0: bool = False, truth=None) -> None:
    if ev.span.start_s is None:
        return
    a, b = ev.span.start_s, ev.span.end_s
    if use_s0 and truth is not None:
        ts = _t_rel(truth.time_us, ev.truth_start_us)
        s0 = scoring.arc_length_m(ts, truth.vel_ned_mps)
        a, b = np.interp(a, ts, s0), np.interp(b, ts, s0)
    ax.axvspan(a * scale, b * scale, color="0.9", zorder=0)


def fig2_signals(path: Path, ev: Evaluation, truth, log: PredictionLog,
                 tlog_path: str | Path | None, smoother_params=None) -> None:
    plt = _plt()
    t_start = ev.truth_start_us
    tt = _t_rel(truth.time_us, t_start)
    fig, axes = plt.subplots(4, 2, figsize=(12, 13), sharex=True)
    f_true = truth.f_imu_body_mps2 / FT_M
    raw = read_raw_imu(tlog_path) if tlog_path else None
    filt = _smooth(raw, smoother_params) if raw is not None else None
    panels = [(axes[0, 0], [0, 2], "accelerometer x, z [ft/s^2]"),
              (axes[0, 1], [1], "accelerometer y [ft/s^2]")]
    names = "xyz"
    for ax, idx, label in panels:
        for k in idx:
            if raw is not None and raw["time_us"].size:
                ax.plot(_t_rel(raw["time_us"], t_start), raw["accel"][:, k] / FT_M, ":",
                        lw=0.5, color="0.6", label=f"raw {names[k]}" if k == idx[0] else None)
            ax.plot(tt, f_true[:, k], ":", lw=2.2, label=f"true {names[k]}")
            if filt is not None:
                ax.plot(_t_rel(filt["time_us"], t_start), filt["acc"][:, k, 0] / FT_M, "-",
                        lw=1.0, label=f"filtered {names[k]}")
        ax.set_ylabel(label)
        ax.legend(fontsize=7, loc="best")
    w_true = np.rad2deg(truth.omega_body_radps)
    for ax, idx, label in [(axes[1, 0], [0], "p [deg/s]"), (axes[1, 1], [1, 2], "q, r [deg/s]")]:
        for k in idx:
            if raw is not None and raw["time_us"].size:
                ax.plot(_t_rel(raw["time_us"], t_start), np.rad2deg(raw["gyro"][:, k]), ":",
                        lw=0.5, color="0.6", label=f"raw {'pqr'[k]}" if k == idx[0] else None)
            ax.plot(tt, w_true[:, k], ":", lw=2.2, label=f"true {'pqr'[k]}")
            if filt is not None:
                ax.plot(_t_rel(filt["time_us"], t_start), np.rad2deg(filt["gyro"][:, k, 0]),
                        "-", lw=1.0, label=f"filtered {'pqr'[k]}")
        ax.set_ylabel(label)
        ax.legend(fontsize=7, loc="best")
    wdot_true = np.rad2deg(truth.omega_dot_body_radps2)
    for ax, idx, label in [(axes[2, 0], [0], "dp/dt [deg/s^2]"),
                           (axes[2, 1], [1, 2], "dq/dt, dr/dt [deg/s^2]")]:
        for k in idx:
            ax.plot(tt, wdot_true[:, k], ":", lw=2.2, label=f"true {'pqr'[k]}dot")
            if filt is not None:
                ax.plot(_t_rel(filt["time_us"], t_start), np.rad2deg(filt["gyro"][:, k, 1]),
                        "-", lw=1.0, label=f"filtered {'pqr'[k]}dot")
        ax.set_ylabel(label)
        ax.legend(fontsize=7, loc="best")
    k1_true, k2_true = scoring.curvature_torsion(truth.vel_ned_mps, truth.acc_ned_mps2,
                                                 truth.jerk_ned_mps3)
    t_log = _t_rel(log.t_us, t_start)  # drawn when the service had it (t = t0 + lag)
    for ax, true, key, label in [(axes[3, 0], k1_true, "k1_per_m", "k1 [1/ft]"),
                                 (axes[3, 1], k2_true, "k2_per_m", "k2 [1/ft]")]:
        ax.plot(tt, true * FT_M, ":", lw=2.2, label="true")
        est = log.scalars.get(key)
        if est is not None and np.isfinite(est).any():
            ax.plot(t_log, est * FT_M, "-", lw=1.0, label="service (at t0 + lag)")
        ax.set_ylabel(label)
        ax.set_xlabel("t [s] from the truth's start")
        ax.legend(fontsize=7, loc="best")
    finite = k2_true[np.isfinite(k2_true)]
    if finite.size:
        lo, hi = np.percentile(finite * FT_M, [1, 99])
        pad = 0.2 * max(hi - lo, 1e-5)
        axes[3, 1].set_ylim(lo - pad, hi + pad)
    for ax in axes.flat:
        _shade(ax, ev)
        ax.grid(alpha=0.3)
    title = "Fig. 2: signals"
    if filt is not None:
        title += f" (smoother lag L = {filt['lag']}, {filt['delay_s'] * 1e3:.0f} ms)"
    elif raw is None:
        title += " (no --tlog: raw and filtered signals not drawn)"
    fig.suptitle(title)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def _pick_horizons(h: np.ndarray, s_m: np.ndarray, n: int = 3) -> list[int]:
    """Indices of up to n horizons near s = 400, 1200, 2000 ft (the paper's panels)."""
    s_med = np.nanmedian(s_m, axis=0) if s_m.size else h
    picks: list[int] = []
    for target in (400 * FT_M, 1200 * FT_M, 2000 * FT_M):
        j = int(np.nanargmin(np.abs(s_med - target)))
        if j not in picks:
            picks.append(j)
    return picks[:n] if picks else list(range(min(n, h.size)))


def fig3_error_vs_s0(path: Path, ev: Evaluation, truth) -> None:
    plt = _plt()
    picks = _pick_horizons(ev.horizons_s, ev.s_m)
    fig, axes = plt.subplots(len(picks), 1, figsize=(10, 3.2 * len(picks)), sharex=True,
                             squeeze=False)
    s0_ft = ev.s0_m / FT_M
    for ax, j in zip(axes[:, 0], picks, strict=True):
        for name, style in (("helix", ":"), ("series", "--"), ("blend", "-")):
            e = ev.err_pct.get(name)
            if e is None:
                continue
            ax.semilogy(s0_ft, np.maximum(e[:, j], 1e-6), style, color=COLORS[name], lw=1.2,
                        label=name)
        s_ft = float(np.nanmedian(ev.s_m[:, j])) / FT_M
        ax.set_ylabel("error [% of s]")
        ax.set_title(f"h = {ev.horizons_s[j]:g} s, s = {s_ft:.0f} ft", fontsize=10)
        _shade(ax, ev, scale=1 / FT_M, use_s0=True, truth=truth)
        ax.grid(alpha=0.3, which="both")
        ax.legend(fontsize=8)
    axes[-1, 0].set_xlabel("s0 [ft] (arc length at t0; grey: maneuvering span)")
    fig.suptitle("Fig. 3: prediction error against s0")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def _pick_t0(ev: Evaluation, n: int = 4) -> list[int]:
    """Indices of n prediction times: the paper's 6, 12, 15, 20 s into a 30 s run,
    scaled to the span of the scored predictions."""
    if ev.t0_s.size == 0:
        return []
    full = ev.t0_s[ev.t0_s + float(ev.horizons_s.max()) <= ev.truth_duration_s]
    pool = full if full.size else ev.t0_s
    lo, hi = float(pool.min()), float(pool.max())
    targets = [lo + f * (hi - lo) for f in (0.2, 0.4, 0.5, 0.67)][:n]
    if ev.span.start_s is not None:  # around the maneuver, as the paper's C frames are
        a, b = ev.span.start_s, ev.span.end_s
        targets = [max(lo, a - 0.2 * (b - a) - 2.0), a + 0.1 * (b - a), 0.5 * (a + b),
                   min(hi, b)][:n]
    out: list[int] = []
    for t in targets:
        i = int(np.argmin(np.abs(ev.t0_s - t)))
        if i not in out:
            out.append(i)
    return out


def _log_index(ev: Evaluation, log: PredictionLog, i: int) -> int:
    """Index in the log's ok lines of the evaluation's prediction i."""
    del log
    return int(ev.log_index[i])


def fig4_trajectory(path: Path, ev: Evaluation, truth, log: PredictionLog) -> None:
    plt = _plt()
    fig = plt.figure(figsize=(10, 8))
    ax = fig.add_subplot(projection="3d")
    pos = truth.pos_ned_m / FT_M
    ax.plot(pos[:, 1], pos[:, 0], -pos[:, 2], color="0.6", lw=1.5, label="true path")
    cones = dict(log.cones)
    blend = log.predictors.get("blend")
    for n_pick, i in enumerate(_pick_t0(ev)):
        k = _log_index(ev, log, i)
        p0 = log.pos_ned_m[k] / FT_M
        path_ft = np.vstack([p0, blend[k] / FT_M])
        ax.plot(path_ft[:, 1], path_ft[:, 0], -path_ft[:, 2], "-o", color="black", lw=2.2,
                ms=3, label="predicted (blend)" if n_pick == 0 else None)
        ax.text(p0[1], p0[0], -p0[2], f" t0 = {ev.t0_s[i]:.1f} s", fontsize=8)
        if k in cones:
            c = cones[k] / FT_M
            for ci in range(c.shape[0]):
                for e in range(c.shape[1]):
                    edge = np.vstack([p0, c[ci, e]])
                    ax.plot(edge[:, 1], edge[:, 0], -edge[:, 2], "-",
                            color=CONE_COLORS[ci % 3], lw=0.6,
                            alpha=0.7, label=(f"cone {ci + 1}" if n_pick == 0 and e == 0
                                              else None))
    span = np.ptp(pos, axis=0)
    ax.set_box_aspect((max(span[1], 1.0), max(span[0], 1.0), max(span[2], 0.15 * span.max())))
    ax.set_xlabel("east [ft]")
    ax.set_ylabel("north [ft]")
    ax.set_zlabel("height [ft]")
    ax.legend(fontsize=8)
    note = "" if log.cones else " (log has no cones_ned_m: set output.log_cones)"
    ax.set_title("Fig. 4: trajectory, predicted paths" + (" and cones" if log.cones else "")
                 + note, fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def _project(p_body: np.ndarray) -> np.ndarray:
    """Image-plane coordinates (right, up) = (y/x, -z/x) of body points ahead (x > 0)."""
    x = p_body[..., 0]
    with np.errstate(divide="ignore", invalid="ignore"):
        out = np.stack([p_body[..., 1] / x, -p_body[..., 2] / x], axis=-1)
    out[x <= 1.0] = np.nan
    return out


def fig5_cockpit(path: Path, ev: Evaluation, truth, log: PredictionLog) -> None:
    plt = _plt()
    picks = _pick_t0(ev)
    fig, axes = plt.subplots(1, max(len(picks), 1), figsize=(4 * max(len(picks), 1), 4.3),
                             squeeze=False)
    tt = _t_rel(truth.time_us, ev.truth_start_us)
    cones = dict(log.cones)
    h_max = float(ev.horizons_s.max()) if ev.horizons_s.size else 5.0
    for ax, i in zip(axes[0], picks, strict=False):
        k = _log_index(ev, log, i)
        t0 = ev.t0_s[i]
        i0 = int(np.clip(np.searchsorted(tt, t0), 0, tt.size - 1))
        R_nb = scoring.R_ned_from_body(truth.euler_rad[i0:i0 + 1])[0]
        p0 = truth.pos_ned_m[i0]
        sel = (tt >= t0) & (tt <= t0 + h_max)
        true_body = (truth.pos_ned_m[sel] - p0) @ R_nb  # rows: R_nb.T @ (p - p0)
        uv = _project(true_body)
        ax.plot(uv[:, 0], uv[:, 1], "-", color="0.5", lw=1.0, label="true path")
        if log.pred_body_m is not None:
            pb = np.vstack([[[1e-3, 0, 0]], log.pred_body_m[k]])
            uvp = _project(pb[1:])
            ax.plot(uvp[:, 0], uvp[:, 1], "-o", color="black", lw=2.2, ms=3, label="predicted")
        rings: list[np.ndarray] = []
        if k in cones:  # each cone's cross-section at every horizon, a ring round its edges
            c = cones[k]
            for ci in range(c.shape[0]):
                uvc = _project((c[ci] - log.pos_ned_m[k]) @ R_nb)  # (E, H, 2)
                for j in range(uvc.shape[1]):
                    ring = uvc[:, j]
                    ring = ring[np.isfinite(ring).all(axis=1)]
                    if ring.shape[0] < 2:
                        continue
                    ctr = ring.mean(axis=0)
                    ring = ring[np.argsort(np.arctan2(*(ring - ctr).T[::-1]))]
                    ring = np.vstack([ring, ring[:1]])
                    rings.append(ring)
                    ax.plot(ring[:, 0], ring[:, 1], "-", lw=0.7, color=CONE_COLORS[ci % 3],
                            label=(f"cone {ci + 1}" if j == 0 else None))
        az = np.linspace(-np.pi, np.pi, 721)
        far = np.column_stack([np.cos(az), np.sin(az), np.zeros_like(az)]) * 1e5
        hz = _project(far @ R_nb)
        ax.plot(hz[:, 0], hz[:, 1], "-", color="tab:brown", lw=0.8, label="horizon")
        pts = [uv]
        if log.pred_body_m is not None:
            pts.append(uvp)
        pts.extend(rings)
        finite = np.concatenate([p[np.isfinite(p).all(axis=1)] for p in pts])
        lim = float(np.clip(1.15 * np.abs(finite).max(), 0.4, 3.0)) if finite.size else 1.0
        ax.set_xlim(-lim, lim)
        ax.set_ylim(-lim, lim)
        ax.set_aspect("equal")
        ax.axhline(0, color="0.85", lw=0.5)
        ax.axvline(0, color="0.85", lw=0.5)
        ax.set_title(f"t0 = {t0:.1f} s", fontsize=10)
        ax.set_xlabel("y_B / x_B")
    axes[0, 0].set_ylabel("-z_B / x_B")
    axes[0, 0].legend(fontsize=7, loc="lower left")
    fig.suptitle("Fig. 5: cockpit view along x_B")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def write_summary(path: Path, ev: Evaluation, figures: list[str]) -> None:
    text = ["# Prediction evaluation", "",
            "Error = |R_est - R_true| / s in % of s, s = |V_true(t0)| h.", "",
            "```", format_header(ev), "```", "", "```", format_tables(ev), "```", ""]
    for f in figures:
        text += [f"![{f}]({f})", ""]
    path.write_text("\n".join(text))


def write_report(out_dir: str | Path, ev: Evaluation, truth, log: PredictionLog,
                 tlog_path: str | Path | None = None, smoother_params=None) -> list[str]:
    """Write the four figures and summary.md into ``out_dir``; returns the paths.
    ``smoother_params`` (SmootherParams) is the smoother Fig. 2 re-runs on the raw IMU."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    if tlog_path is not None and not Path(tlog_path).is_file():
        raise ValueError(f"--tlog {tlog_path}: no such file")
    figs = {"fig2_signals.png": lambda p: fig2_signals(p, ev, truth, log, tlog_path,
                                                       smoother_params),
            "fig3_error_vs_s0.png": lambda p: fig3_error_vs_s0(p, ev, truth),
            "fig4_trajectory.png": lambda p: fig4_trajectory(p, ev, truth, log),
            "fig5_cockpit.png": lambda p: fig5_cockpit(p, ev, truth, log)}
    written = []
    for name, draw in figs.items():
        draw(out / name)
        written.append(str(out / name))
    write_summary(out / "summary.md", ev, list(figs))
    written.append(str(out / "summary.md"))
    return written


__all__ = ["read_raw_imu", "write_report"]
