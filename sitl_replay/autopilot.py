"""Closed-loop controller flying JSBSim aircraft through stick, rudder and throttle.

Runs at every simulation step (so the commands, and hence the angular accelerations,
stay continuous at the sim rate). Loops, outer to inner:

- altitude: a reference altitude h_ref(t) integrated from V sin(gamma_ref); the
  flight-path command is gamma_c = gamma_ref + K_h (h_ref - h) / ... (clipped);
- flight path -> normal load factor: n_ref = cos gamma / cos phi_c + V/g (gamma_dot_ref +
  K_gamma (gamma_c - gamma)) / cos phi (phi_c the commanded bank);
- load factor -> pitch rate: q_c = q_ff + K_n (n_ref - n), q_ff = g/V (n_ref - cos gamma cos phi),
  and a PI pitch-rate loop on the elevator (the F-16 is flown with its FBW override on);
- bank: p_c = phi_dot_ref + K_phi (phi_ref - phi) - tan(theta) (q sin phi + r cos phi),
  and a PI roll-rate loop on the aileron;
- yaw: the aircraft's own yaw damper, with the coordinated-turn yaw rate removed from
  its input (so it damps Dutch roll and sideslip, not the turn), plus a sideslip PI;
- speed: PI on true airspeed through the throttle, and the speed brake (on/off with
  hysteresis) when idle thrust is not enough (steep dives).

In the steady segments (no bank transition under way) a slow integrator trims the bank
so that the turn rate is the one asked for; it holds its value through a reversal and
acts with the sign of the bank on either side.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

G = 9.80665


@dataclass(frozen=True)
class Gains:
    """Controller gains (SI, rad). Defaults tuned on JSBSim's F-16 at 400 ft/s."""

    k_h_per_s: float = 0.25          # altitude error -> climb-rate command (1/s)
    gamma_max_rad: float = 0.15      # clip of the altitude correction
    k_gamma_per_s: float = 1.0       # flight-path error -> flight-path rate
    k_n_radps: float = 0.5           # load-factor error -> pitch-rate command (rad/s per g)
    k_q: float = 2.0                 # pitch-rate error -> elevator (norm per rad/s)
    k_qi: float = 2.0                # integral (norm per rad)
    k_phi_per_s: float = 4.0         # bank error -> roll-rate command
    k_p: float = 0.6                 # roll-rate error -> aileron (norm per rad/s)
    k_pi: float = 1.0
    p_ff: float = 0.25               # roll-rate command feedforward (norm per rad/s)
    k_beta: float = -5.0             # sideslip -> rudder (norm per rad; + rudder gives + beta)
    k_betai: float = -20.0
    k_ari: float = 0.0               # aileron-rudder interconnect (rudder per aileron)
    yaw_damper_r_gain: float = 100.0  # the F-16 yaw damper's r gain (fcs/yaw-rate-norm)
    k_v_per_mps: float = 0.1         # airspeed error -> throttle (norm per m/s)
    k_vi_per_m: float = 0.05
    k_trim_bank: float = 0.3         # turn-rate error -> bank trim rate (1/s)
    trim_holdoff_s: float = 4.0      # bank trim waits this long after a bank transition
    bank_trim_max_rad: float = 0.1
    actuator_tau_s: float = 0.05
    brake_open_mps: float = 1.5      # speed brake opens this far above the speed asked for
    elevator_min: float = -1.0
    elevator_max: float = 0.44
    throttle_max: float = 1.0


GAINS_BY_AIRCRAFT: dict[str, Gains] = {
    "f16": Gains(),
    # Cessna 172 (JSBSim c172x), ~50 m/s: no sideslip loop (its rudder loop rings without
    # a yaw damper; the airframe is directionally stable), gentler throttle loop.
    "c172x": Gains(k_beta=0.0, k_betai=0.0, k_v_per_mps=0.1, k_vi_per_m=0.01),
}


@dataclass
class State:
    """The flight model state the controller reads (SI, rad, local NED)."""

    phi: float
    theta: float
    p: float
    q: float
    r: float
    vt_mps: float
    h_m: float
    hdot_mps: float
    n_z: float        # normal load factor (positive up, 1 in level flight)
    beta: float
    psidot: float
    alpha: float = 0.0


@dataclass(frozen=True)
class Commands:
    aileron: float
    elevator: float
    rudder: float
    yaw_trim: float
    throttle: float
    speedbrake: float


class Autopilot:
    """Speed, altitude / flight-path, bank and sideslip control."""

    def __init__(self, gains: Gains, dt_s: float, speed_mps: float, h0_m: float,
                 elevator0: float = -0.05, throttle0: float = 0.4,
                 yaw_damper: bool = True) -> None:
        if dt_s <= 0.0:
            raise ValueError("dt_s must be > 0")
        self.g = gains
        self.dt = dt_s
        self.v_ref = speed_mps
        self.h_ref = h0_m
        self.e_int = elevator0
        self.a_int = 0.0
        self.b_int = 0.0
        self.t_int = throttle0
        self.bank_trim = 0.0
        self.trim_active = True
        self.since_transition_s = 0.0
        self.yaw_damper = yaw_damper
        self.act_a = 0.0
        self.brake = 0.0
        self.act_e = elevator0
        self.act_r = 0.0

    def step(self, s: State, phi_ref: float, phidot_ref: float, gamma_ref: float,
             gammadot_ref: float, turn_rate_ref: float) -> Commands:
        g = self.g
        dt = self.dt
        v = max(s.vt_mps, 1.0)
        self.h_ref += v * math.sin(gamma_ref) * dt
        sg = max(-1.0, min(1.0, s.hdot_mps / v))
        gam = math.asin(sg)
        corr = g.k_h_per_s * (self.h_ref - s.h_m) / v
        corr = max(-g.gamma_max_rad, min(g.gamma_max_rad, corr))
        gamma_c = gamma_ref + corr
        if phidot_ref != 0.0:
            self.since_transition_s = 0.0
        else:
            self.since_transition_s += dt
        if (self.trim_active and turn_rate_ref != 0.0
                and self.since_transition_s >= g.trim_holdoff_s):
            sgn = 1.0 if phi_ref >= 0.0 else -1.0
            self.bank_trim += g.k_trim_bank * sgn * (turn_rate_ref - s.psidot) * dt
            self.bank_trim = max(-g.bank_trim_max_rad, min(g.bank_trim_max_rad, self.bank_trim))
        phi_c = phi_ref + (self.bank_trim if phi_ref >= 0.0 else -self.bank_trim)
        cphi = math.cos(s.phi)
        # The load factor of the commanded bank (not the measured one: a bank overshoot
        # must not become a pull), plus the flight-path correction.
        n_ref = (math.cos(gam) / max(0.25, math.cos(phi_c))
                 + v / G * (gammadot_ref + g.k_gamma_per_s * (gamma_c - gam)) / max(0.25, cphi))
        q_ff = G / v * (n_ref - math.cos(gam) * cphi)
        q_c = q_ff + g.k_n_radps * (n_ref - s.n_z)
        eq = s.q - q_c
        e_int = self.e_int + g.k_qi * eq * dt
        elevator = e_int + g.k_q * eq
        if g.elevator_min < elevator < g.elevator_max:
            self.e_int = e_int
        elevator = min(g.elevator_max, max(g.elevator_min, elevator))

        tth = math.tan(s.theta)
        sphi = math.sin(s.phi)
        p_c = (phidot_ref + g.k_phi_per_s * (phi_c - s.phi)
               - tth * (s.q * sphi + s.r * cphi))
        ep = p_c - s.p
        a_int = self.a_int + g.k_pi * ep * dt
        aileron = g.p_ff * p_c + a_int + g.k_p * ep
        if -1.0 < aileron < 1.0:
            self.a_int = a_int          # integrate only when not saturated (anti-windup)
        aileron = max(-1.0, min(1.0, aileron))

        # yaw rate of a coordinated turn plus that of a roll about the velocity vector
        r_turn = G / v * sphi * math.cos(s.theta) + s.p * math.tan(s.alpha)
        self.b_int = max(-1.0, min(1.0, self.b_int + g.k_betai * s.beta * dt))
        rud = g.k_beta * s.beta + self.b_int + g.k_ari * aileron
        if self.yaw_damper:
            rudder = -g.yaw_damper_r_gain * r_turn + rud
            yaw_trim = g.yaw_damper_r_gain * r_turn
        else:
            rudder = max(-1.0, min(1.0, rud))
            yaw_trim = 0.0

        ev = self.v_ref - s.vt_mps
        self.t_int = min(g.throttle_max, max(0.0, self.t_int + g.k_vi_per_m * ev * dt))
        throttle = min(g.throttle_max, max(0.0, self.t_int + g.k_v_per_mps * ev))
        # speed brake (on/off, with hysteresis) when idle thrust cannot hold the speed
        if self.brake == 0.0 and throttle <= 0.0 and ev < -g.brake_open_mps:
            self.brake = 1.0
        elif self.brake == 1.0 and ev > 0.0:
            self.brake = 0.0
        # First-order actuator lag on the surface commands (the F-16's servos, 20 rad/s):
        # keeps the surfaces, hence the angular accelerations, smooth at the sim rate
        # (a rate-limited surface driven straight from a rate loop chatters at Nyquist).
        k = dt / (g.actuator_tau_s + dt)
        self.act_a += k * (aileron - self.act_a)
        self.act_e += k * (elevator - self.act_e)
        self.act_r += k * (rudder - self.act_r)
        return Commands(self.act_a, self.act_e, self.act_r, yaw_trim, throttle, self.brake)
