"""JSBSim driver: fly a maneuver and return the c.g. kinematics on the record grid.

The aircraft (JSBSim's ``f16`` by default) is flown by ``autopilot.Autopilot`` at the
simulation rate. ``settle_s`` seconds are flown first with the commands frozen at their
t = 0 values; then the record starts. During the record the raw state is logged at
every sim step: ECEF position and velocity (JSBSim's, relative to the rotating Earth),
the local-NED Euler angles, the body rates relative to the Earth, geodetic position.

Frames of the result (the truth): the NED origin is a fixed point on the WGS-84
ellipsoid (quantised to 1e-7 deg and 1 mm, as GPS_GLOBAL_ORIGIN carries it) and the NED
axes are those of the local level frame at the origin; positions are exactly
``pymap3d.geodetic2ned`` of the geodetic positions (the flat-Earth NED frame the
service uses). The frame is fixed to the Earth; the service treats it as inertial with
g = (0, 0, 9.80665) m/s^2, and so do the derived columns here: the accelerations,
jerks, angular accelerations are time derivatives in this frame (centred differences
at the sim rate), and the IMU specific force is built from them by the rigid-body
formula (sensors.py). Earth rotation (Coriolis ~0.002 g at 120 m/s) and the true
gravity field are thereby left out of the IMU on purpose: the stream is exactly
consistent with the flat-Earth model the predictor assumes.
"""

from __future__ import annotations

import math
import os
import sys
import time
from dataclasses import dataclass

import numpy as np

from sitl_replay.autopilot import GAINS_BY_AIRCRAFT, Autopilot, Gains, State
from sitl_replay.maneuvers import G_MPS2, Maneuver

FT_M = 0.3048

# WGS-84
_A = 6378137.0
_F = 1.0 / 298.257223563
_E2 = _F * (2.0 - _F)


def geodetic2ecef(lat_deg: np.ndarray, lon_deg: np.ndarray, alt_m: np.ndarray) -> np.ndarray:
    """WGS-84 geodetic -> ECEF (m), (N, 3). Same formula as pymap3d.geodetic2ecef."""
    lat = np.radians(lat_deg)
    lon = np.radians(lon_deg)
    n = _A / np.sqrt(1.0 - _E2 * np.sin(lat) ** 2)
    return np.stack([(n + alt_m) * np.cos(lat) * np.cos(lon),
                     (n + alt_m) * np.cos(lat) * np.sin(lon),
                     (n * (1.0 - _E2) + alt_m) * np.sin(lat)], axis=-1)


def R_ecef_from_ned(lat_rad: np.ndarray, lon_rad: np.ndarray) -> np.ndarray:
    """Rotation from local NED at geodetic (lat, lon) to ECEF; (..., 3, 3)."""
    sl, cl = np.sin(lat_rad), np.cos(lat_rad)
    so, co = np.sin(lon_rad), np.cos(lon_rad)
    z = np.zeros_like(sl)
    return np.stack([np.stack([-sl * co, -so, -cl * co], -1),
                     np.stack([-sl * so, co, -cl * so], -1),
                     np.stack([cl, z, -sl], -1)], -2)


def R_ned_from_body_euler(phi: np.ndarray, theta: np.ndarray, psi: np.ndarray) -> np.ndarray:
    """3-2-1 Euler angles -> R_ned_from_body, (..., 3, 3)."""
    cf, sf = np.cos(phi), np.sin(phi)
    ct, st = np.cos(theta), np.sin(theta)
    cp, sp = np.cos(psi), np.sin(psi)
    return np.stack([
        np.stack([ct * cp, sf * st * cp - cf * sp, cf * st * cp + sf * sp], -1),
        np.stack([ct * sp, sf * st * sp + cf * cp, cf * st * sp - sf * cp], -1),
        np.stack([-st, sf * ct, cf * ct], -1)], -2)


def euler_from_R(R: np.ndarray) -> np.ndarray:
    """R_ned_from_body (..., 3, 3) -> 3-2-1 Euler (roll, pitch, yaw) (..., 3)."""
    roll = np.arctan2(R[..., 2, 1], R[..., 2, 2])
    pitch = -np.arcsin(np.clip(R[..., 2, 0], -1.0, 1.0))
    yaw = np.arctan2(R[..., 1, 0], R[..., 0, 0])
    return np.stack([roll, pitch, yaw], -1)


@dataclass(frozen=True)
class FlightConfig:
    sim_rate_hz: float = 800.0
    out_rate_hz: float = 200.0
    gains: Gains | None = None   # None: the aircraft's entry of GAINS_BY_AIRCRAFT


@dataclass(frozen=True)
class Flight:
    """Kinematics on the output grid (time-first arrays), SI, NED at the origin."""

    t_s: np.ndarray                 # (N,) record time, 0 at the first sample
    pos_ned_m: np.ndarray
    vel_ned_mps: np.ndarray
    acc_ned_mps2: np.ndarray
    jerk_ned_mps3: np.ndarray
    euler_rad: np.ndarray
    omega_body_radps: np.ndarray
    omega_dot_body_radps2: np.ndarray
    omega_ddot_body_radps3: np.ndarray
    alt_msl_m: np.ndarray
    lat_deg: np.ndarray
    lon_deg: np.ndarray
    airspeed_mps: np.ndarray
    psidot_radps: np.ndarray        # Euler yaw rate (turn rate)
    # JSBSim's own view, for checks: specific force at the c.g. from its force model
    # (aero + thrust) / mass, and its angular accelerations (relative to the Earth)
    jsbsim_f_cg_body_mps2: np.ndarray
    jsbsim_omega_dot_body_radps2: np.ndarray
    origin: tuple[float, float, float]   # lat deg, lon deg, alt m (quantised)
    impact_index: int | None        # first output sample below the (analytic) terrain
    track0_rad: float               # ground-track azimuth at t = 0 (NED, from north)
    jsbsim_s: float                 # wall time spent in JSBSim + controller
    rate_hz: float


def _make_fdm(aircraft: str, dt_s: float):
    import jsbsim

    # JSBSim prints its banner from C++; keep the console clean.
    sys.stdout.flush()
    fd_out = os.dup(1)
    devnull = os.open(os.devnull, os.O_WRONLY)
    try:
        os.dup2(devnull, 1)
        fdm = jsbsim.FGFDMExec(jsbsim.get_default_root_dir())
        fdm.set_debug_level(0)
        ok = fdm.load_model(aircraft)
    finally:
        os.dup2(fd_out, 1)
        os.close(devnull)
        os.close(fd_out)
    if not ok:
        raise RuntimeError(f"JSBSim could not load aircraft {aircraft!r}")
    fdm.set_dt(dt_s)
    return fdm


class _Nodes:
    """Cached JSBSim property nodes (a node read is ~20x faster than a name look-up)."""

    def __init__(self, fdm, names: dict[str, str]) -> None:
        pm = fdm.get_property_manager()
        self.nodes = {}
        for key, prop in names.items():
            node = pm.get_node(prop, False)
            if node is None:
                raise RuntimeError(f"JSBSim property {prop} missing")
            self.nodes[key] = node
        for key, node in self.nodes.items():
            setattr(self, key, node.get_double_value if not key.startswith("set_")
                    else node.set_double_value)


_READ = {
    "phi": "attitude/phi-rad", "theta": "attitude/theta-rad", "psi": "attitude/psi-rad",
    "p": "velocities/p-rad_sec", "q": "velocities/q-rad_sec", "r": "velocities/r-rad_sec",
    "vt": "velocities/vt-fps", "hdot": "velocities/h-dot-fps", "h": "position/geod-alt-ft",
    "nz": "accelerations/n-pilot-z-norm", "beta": "aero/beta-rad",
    "psidot": "velocities/psidot-rad_sec", "alpha": "aero/alpha-rad",
    "ex": "position/ecef-x-ft", "ey": "position/ecef-y-ft", "ez": "position/ecef-z-ft",
    "vx": "velocities/ecef-x-fps", "vy": "velocities/ecef-y-fps", "vz": "velocities/ecef-z-fps",
    "lat": "position/lat-geod-rad", "lon": "position/long-gc-rad",
    "fbx": "forces/fbx-total-lbs", "fby": "forces/fby-total-lbs", "fbz": "forces/fbz-total-lbs",
    "mass": "inertia/mass-slugs", "pdot": "accelerations/pdot-rad_sec2",
    "qdot": "accelerations/qdot-rad_sec2", "rdot": "accelerations/rdot-rad_sec2",
    "set_ail": "fcs/aileron-cmd-norm", "set_elev": "fcs/elevator-cmd-norm",
    "set_rud": "fcs/rudder-cmd-norm", "set_thr": "fcs/throttle-cmd-norm",
}
_F16_EXTRA = {"set_yawtrim": "fcs/yaw-trim-cmd-norm", "set_brake": "fcs/speedbrake-cmd-norm"}


def fly(m: Maneuver, cfg: FlightConfig = FlightConfig(), terrain_fn=None,
        progress=None, origin_alt_m: float = 0.0) -> Flight:
    """Fly ``m`` and return its kinematics at ``cfg.out_rate_hz``.

    ``terrain_fn(along_m, cross_m) -> height_msl_m`` (offsets from the record start along
    and across the initial ground track) enables the impact stop when ``m.stop_at_impact``:
    the flight goes on 0.5 s past the first sample below it, and ``impact_index`` is that
    sample. The NED origin is the c.g. position at t = 0 at altitude ``origin_alt_m``.
    ``progress(fraction)`` is called now and then."""
    ratio = cfg.sim_rate_hz / cfg.out_rate_hz
    if abs(ratio - round(ratio)) > 1e-9 or round(ratio) < 1:
        raise ValueError("sim_rate_hz must be an integer multiple of out_rate_hz")
    ratio = round(ratio)
    dt = 1.0 / cfg.sim_rate_hz
    fdm = _make_fdm(m.aircraft, dt)
    is_f16 = m.aircraft == "f16"
    names = dict(_READ)
    if is_f16:
        names.update(_F16_EXTRA)

    v = m.speed_mps
    phi0 = m.phi0_rad * m.bank_sign.eval(0.0)[0]
    omega = G_MPS2 * math.tan(phi0) / v
    gamma0 = math.radians(m.gamma_deg.eval(0.0)[0])
    h_ic = m.alt_msl_m - v * math.sin(gamma0) * m.settle_s
    # Order matters to JSBSim's initial-condition solver: attitude first, then the
    # air-relative velocity (alpha, beta), then the flight path.
    n0 = 1.0 / math.cos(phi0)
    fdm["ic/lat-geod-deg"] = 36.80
    fdm["ic/long-gc-deg"] = -121.95
    fdm["ic/h-sl-ft"] = h_ic / FT_M
    fdm["ic/phi-rad"] = phi0
    fdm["ic/psi-true-deg"] = (m.heading_deg - math.degrees(omega) * m.settle_s) % 360.0
    fdm["ic/vt-fps"] = v / FT_M
    fdm["ic/alpha-deg"] = 4.5 * n0 if is_f16 else 3.0 * n0
    fdm["ic/beta-deg"] = 0.0
    fdm["ic/gamma-deg"] = math.degrees(gamma0)
    fdm["ic/q-rad_sec"] = omega * math.sin(phi0)
    fdm["ic/r-rad_sec"] = omega * math.cos(phi0)
    # JSBSim's own ground far below: the scenarios' terrain is ours, not JSBSim's
    fdm["ic/terrain-elevation-ft"] = -20000.0
    fdm.run_ic()
    fdm["propulsion/set-running"] = -1
    if is_f16:
        fdm["fcs/fbw-override"] = 1
        # the model starts with its gear down; up unless the maneuver wants the drag
        gear = 1.0 if m.gear_down else 0.0
        fdm["gear/gear-cmd-norm"] = gear
        fdm["gear/gear-pos-norm"] = gear
    nd = _Nodes(fdm, names)

    gains = cfg.gains if cfg.gains is not None else GAINS_BY_AIRCRAFT.get(m.aircraft, Gains())
    ap = Autopilot(gains, dt, v, h_ic, yaw_damper=is_f16)

    n_settle = round(m.settle_s * cfg.sim_rate_hz)
    # Margin of sim steps before and after the record, for centred differences.
    margin = 4 * ratio
    n_rec = round(m.duration_s * cfg.out_rate_hz) * ratio + 1
    n_total = n_settle + n_rec + margin
    t_first = -(n_settle) * dt
    log = np.empty((n_rec + 2 * margin, 23))
    i_log = 0
    rec_start = n_settle - margin
    omega_ref = omega
    t0_wall = time.perf_counter()
    stop_at = None
    track0 = 0.0
    c_tr = s_tr = 0.0
    # fly on a little after the analytic impact: the caller locates it on the terrain grid
    after_impact = max(margin, round(0.5 * cfg.sim_rate_hz))
    origin_q = None
    ecef0 = None
    R_on_from_ecef = None
    tp = max(1, n_total // 50)
    st = State(0, 0, 0, 0, 0, 0, 0, 0, 1, 0, 0)
    phidot_scale = m.phi0_rad
    for k in range(n_total):
        t = t_first + k * dt
        tc = max(t, 0.0)
        bs, bsdot = m.bank_sign.eval(tc)
        gm, gmdot = m.gamma_deg.eval(tc)
        st.phi = nd.phi()
        st.theta = nd.theta()
        st.p = nd.p()
        st.q = nd.q()
        st.r = nd.r()
        st.vt_mps = nd.vt() * FT_M
        st.h_m = nd.h() * FT_M
        st.hdot_mps = nd.hdot() * FT_M
        st.n_z = -nd.nz()
        st.beta = nd.beta()
        st.psidot = nd.psidot()
        st.alpha = nd.alpha()
        if k >= rec_start:
            lat, lon = nd.lat(), nd.lon()
            if origin_q is None and k >= n_settle:
                origin_q = (round(math.degrees(lat), 7), round(math.degrees(lon), 7),
                            round(origin_alt_m, 3))
            mass = nd.mass()
            log[i_log] = (nd.ex(), nd.ey(), nd.ez(), nd.vx(), nd.vy(), nd.vz(),
                          st.phi, st.theta, nd.psi(), st.p, st.q, st.r, lat, lon,
                          st.vt_mps, st.psidot, nd.fbx() / mass, nd.fby() / mass,
                          nd.fbz() / mass, nd.pdot(), nd.qdot(), nd.rdot(), 0.0)
            i_log += 1
            if ecef0 is None and origin_q is not None:
                ecef0 = geodetic2ecef(np.array(origin_q[0]), np.array(origin_q[1]),
                                      np.array(origin_q[2]))
                R_on_from_ecef = R_ecef_from_ned(np.radians(origin_q[0]),
                                                 np.radians(origin_q[1])).T
                v_on = R_on_from_ecef @ (np.array(log[i_log - 1, 3:6]) * FT_M)
                track0 = math.atan2(v_on[1], v_on[0])
                c_tr, s_tr = math.cos(track0), math.sin(track0)
            if (terrain_fn is not None and ecef0 is not None and m.stop_at_impact
                    and stop_at is None and (i_log - 1 - margin) % ratio == 0):
                ned = R_on_from_ecef @ (np.array(log[i_log - 1, :3]) * FT_M - ecef0)
                along = ned[0] * c_tr + ned[1] * s_tr
                cross = -ned[0] * s_tr + ned[1] * c_tr
                if st.h_m < float(terrain_fn(along, cross)):
                    stop_at = i_log - 1
            if stop_at is not None and i_log - 1 >= stop_at + after_impact:
                break
        c = ap.step(st, phidot_scale * bs, phidot_scale * bsdot, math.radians(gm),
                    math.radians(gmdot), omega_ref * bs)
        nd.set_ail(c.aileron)
        nd.set_elev(c.elevator)
        nd.set_rud(c.rudder)
        nd.set_thr(c.throttle)
        if is_f16:
            nd.set_yawtrim(c.yaw_trim)
            nd.set_brake(c.speedbrake)
        fdm.run()
        if progress is not None and k % tp == 0:
            progress(k / n_total)
    jsbsim_s = time.perf_counter() - t0_wall
    if progress is not None:
        progress(1.0)
    raw = log[:i_log]
    return _derive(raw, dt, ratio, margin, origin_q, stop_at, jsbsim_s, cfg.out_rate_hz,
                   track0)


def _derive(raw: np.ndarray, dt: float, ratio: int, margin: int, origin, stop_at,
            jsbsim_s: float, out_rate_hz: float, track0: float) -> Flight:
    lat0, lon0, alt0 = origin
    ecef0 = geodetic2ecef(np.array(lat0), np.array(lon0), np.array(alt0))
    R_on_from_ecef = R_ecef_from_ned(np.radians(lat0), np.radians(lon0)).T
    ecef = raw[:, 0:3] * FT_M
    vecef = raw[:, 3:6] * FT_M
    pos = (ecef - ecef0) @ R_on_from_ecef.T
    vel = vecef @ R_on_from_ecef.T
    R_loc_from_body = R_ned_from_body_euler(raw[:, 6], raw[:, 7], raw[:, 8])
    R_ecef_from_loc = R_ecef_from_ned(raw[:, 12], raw[:, 13])
    R_on_from_body = np.einsum("ij,njk,nkl->nil", R_on_from_ecef, R_ecef_from_loc,
                               R_loc_from_body)
    euler = euler_from_R(R_on_from_body)
    omega = raw[:, 9:12]
    acc = np.gradient(vel, dt, axis=0)
    jerk = np.gradient(acc, dt, axis=0)
    wdot = np.gradient(omega, dt, axis=0)
    wddot = np.gradient(wdot, dt, axis=0)
    # geodetic altitude and lat/lon of the c.g. (WGS-84; ellipsoid taken as MSL)
    import pymap3d

    lat, lon, alt = pymap3d.ecef2geodetic(ecef[:, 0], ecef[:, 1], ecef[:, 2])
    n_raw = raw.shape[0]
    last = n_raw - margin - 1
    idx = np.arange(margin, last + 1, ratio)
    impact_index = None
    if stop_at is not None:
        impact_index = int((stop_at - margin) // ratio)
    t = (idx - margin) * dt
    return Flight(
        t_s=t, pos_ned_m=pos[idx], vel_ned_mps=vel[idx], acc_ned_mps2=acc[idx],
        jerk_ned_mps3=jerk[idx], euler_rad=euler[idx], omega_body_radps=omega[idx],
        omega_dot_body_radps2=wdot[idx], omega_ddot_body_radps3=wddot[idx],
        alt_msl_m=np.asarray(alt)[idx], lat_deg=np.asarray(lat)[idx],
        lon_deg=np.asarray(lon)[idx], airspeed_mps=raw[idx, 14], psidot_radps=raw[idx, 15],
        jsbsim_f_cg_body_mps2=raw[idx, 16:19] * FT_M,
        jsbsim_omega_dot_body_radps2=raw[idx, 19:22],
        origin=(lat0, lon0, alt0), impact_index=impact_index, track0_rad=track0,
        jsbsim_s=jsbsim_s,
        rate_hz=out_rate_hz)
