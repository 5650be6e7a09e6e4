"""Build the numeric core a config describes, and name its keys when that fails.

The validator's ranges and checks between keys (``companion.service.config``) keep every
accepted config cheap to build and run; this is the defence behind them. A numeric
failure while the core is built from an accepted config (``BUILD_ERRORS``: a ValueError,
ZeroDivisionError, FloatingPointError, numpy's LinAlgError, a MemoryError) is a problem
of the config, not of the machine: reported as config errors are, one line each naming
the keys and their values, exit status 2 (systemd does not restart on it).

``build_errors(config)`` builds the parts (the IMU clock, the smoother, the pipeline, the
ground-proximity check) and returns those lines, [] when everything builds: for
``check-config``, and for ``replay`` before it opens its files. ``failure_lines(config,
exc)`` gives them for an exception that building raised elsewhere (``run`` builds inside
the daemon): the parts are built again to find the one that fails.
"""

from __future__ import annotations

import warnings

from companion.service.config import Config

# numpy.linalg.LinAlgError is a ValueError, ZeroDivisionError and FloatingPointError are
# ArithmeticErrors (numpy's _ArrayMemoryError a MemoryError)
BUILD_ERRORS: tuple[type[BaseException], ...] = (ArithmeticError, ValueError, MemoryError)

_CLOCK_KEYS = ("imu.rate_hz", "link.max_gap_s", "link.max_jitter_s",
               "link.regularise_imu_clock", "link.clock_alpha")
_SMOOTHER_KEYS = ("imu.rate_hz", "smoother.accel_noise_mps2", "smoother.gyro_noise_radps",
                  "smoother.accel_q", "smoother.gyro_q", "smoother.lag_samples")


def _value_text(config: Config, key: str) -> str:
    section, _, name = key.partition(".")
    v = config[section][name]
    if v is None:
        return "null"
    if isinstance(v, bool):
        return "true" if v else "false"
    return f"{v:g}" if isinstance(v, float) else str(v)


def _why(exc: BaseException) -> str:
    return f"{type(exc).__name__}: {exc}" if str(exc) else type(exc).__name__


def _line(config: Config, what: str, keys: tuple[str, ...], exc: BaseException) -> str:
    values = ", ".join(f"{k} {_value_text(config, k)}" for k in keys)
    return (f"{config.source}: {what}: cannot be built from {values} ({_why(exc)}); each value "
            "is within its range, not all together: move them toward the defaults of "
            "companion.yaml")


def _pipeline(config: Config, ground_proximity: bool) -> None:
    from companion.pipeline import Pipeline

    terrain = None
    if ground_proximity:
        from companion.terrain.grid import FlatTerrain
        from companion.terrain.ned import NedTerrain

        # flat ground stands in for the terrain files (check-config opens those itself):
        # what the pipeline builds for the ground-proximity check does not depend on them
        terrain = NedTerrain(FlatTerrain(0.0), None)
    Pipeline(config.pipeline_params(), terrain)


def _clock(config: Config) -> None:
    from companion.link.timebase import ImuClock

    v = config.values
    ImuClock(float(v["imu"]["rate_hz"]), max_gap_s=float(v["link"]["max_gap_s"]),
             max_jitter_s=float(v["link"]["max_jitter_s"]),
             regularise=bool(v["link"]["regularise_imu_clock"]),
             alpha=float(v["link"]["clock_alpha"]))


def _smoother(config: Config) -> None:
    from companion.estimation import SensorSmoother

    SensorSmoother(config.pipeline_params().smoother)


def _builds_without_gpws(config: Config) -> bool:
    try:
        _pipeline(config, False)
    except BUILD_ERRORS:
        return False
    return True


def build_errors(config: Config) -> list[str]:
    """Build each part of the core from ``config``: [] when all build, else the line of
    the first that fails (each is built on the ones before)."""
    gpws = config["gpws"]["enabled"]
    gpws_keys = tuple(f"gpws.{k}" for k in config["gpws"])
    # the pipeline's own numbers: the gyro-mode estimator, scaled by the smoother's noise
    other_keys = (*_SMOOTHER_KEYS, "imu.offset_body_m", "prediction.horizons_s",
                  "prediction.intrinsics")
    parts = (("link.clock_alpha", _CLOCK_KEYS, _clock),
             ("gpws", gpws_keys, lambda c: c.gpws_params()),
             ("smoother", _SMOOTHER_KEYS, _smoother),
             ("pipeline", (), lambda c: _pipeline(c, gpws)))
    with warnings.catch_warnings():  # a failing solve warns on its way: the line says it
        warnings.simplefilter("ignore", RuntimeWarning)
        for what, keys, build in parts:
            try:
                build(config)
            except BUILD_ERRORS as exc:
                if what == "pipeline":  # which of its parts fails: the gpws, or the rest
                    what, keys = "smoother", other_keys
                    if gpws and _builds_without_gpws(config):
                        what, keys = "gpws", gpws_keys
                return [_line(config, what, keys, exc)]
    return []


def failure_lines(config: Config, exc: BaseException) -> list[str]:
    """The config errors for ``exc`` (one of ``BUILD_ERRORS``), raised while something was
    built from ``config``: the failing part's keys and values when building the parts
    again fails too, else one line with ``exc`` naming the keys to look at."""
    lines = build_errors(config)
    if lines:
        return lines
    return [f"{config.source}: smoother, gpws: the pipeline cannot be built from this "
            f"config ({_why(exc)}); move their values toward the defaults of companion.yaml"]
