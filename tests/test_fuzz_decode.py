"""Property-based fuzzing of bytes -> framer -> decoder -> validation -> engine.

Each hypothesis example injects a batch of bad inputs (tests/fuzz_inputs.py: random
bytes, truncated and corrupted packets, other systems, NaN / Inf / absurd values in
every field we read, duplicated and late packets) into a clean 2 s stream; the batch
is a list hypothesis draws and shrinks, plus more inputs from a seed it draws. The
invariants: no exception escapes, every trajectory sent has finite numbers only, the
outputs equal those of the clean stream (nothing computed from bad data) and every
injected packet with a valid CRC is dropped under exactly one counter. The number of
inputs tried is counted and must reach 100 000.
"""

from __future__ import annotations

import logging
import os
import random

import pytest
from fuzz_inputs import DUPLICATE, KIND_NAMES, RANDOM, TRUNCATED, Harness, compare
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

N_EXAMPLES = int(os.environ.get("FUZZ_EXAMPLES", "340"))
PER_SEED = 300

_harness: Harness | None = None
_totals = {"inputs": 0, "examples": 0, "diff": 0, "non_finite": 0}


def harness() -> Harness:
    global _harness
    if _harness is None:
        logging.getLogger("companion").setLevel(logging.ERROR)  # "degraded" lines by the 1000
        _harness = Harness(duration_s=2.0)
    return _harness


spec = st.tuples(st.integers(0, len(KIND_NAMES) - 1), st.integers(0, 10_000),
                 st.integers(0, 2**31), st.integers(0, 2**31),
                 st.floats(allow_nan=True, allow_infinity=True),
                 st.binary(min_size=1, max_size=64))


def _batch(h: Harness, specs: list, seed: int) -> tuple[list, int, dict]:
    rng = random.Random(seed)
    n = len(h.records)
    items = list(specs)
    for _ in range(PER_SEED):
        kind = rng.randrange(len(KIND_NAMES))
        blob = rng.randbytes(rng.randrange(1, 300)) if kind == RANDOM else b""
        items.append((kind, rng.randrange(n), rng.getrandbits(31), rng.getrandbits(31),
                      rng.uniform(-1e9, 1e9), blob))
    inj, valid = [], 0
    kinds: dict[str, int] = {}
    for kind, at, a, b, x, blob in items:
        if kind == RANDOM and rng.random() < 0.1:  # bad ATTITUDE_QUATERNION / ORIGIN
            data, ok = h.extra(a, b, x), True
        else:
            data, ok = h.make(kind, at, a, b, x, blob)
        inj.append((at % n, data, kind))
        valid += ok
        kinds[KIND_NAMES[kind]] = kinds.get(KIND_NAMES[kind], 0) + 1
    return inj, valid, kinds


@settings(max_examples=N_EXAMPLES, deadline=None, derandomize=True, database=None,
          suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])
@given(specs=st.lists(spec, max_size=20), seed=st.integers(0, 2**32 - 1))
def test_bad_input_never_changes_the_outputs_and_is_counted(specs, seed) -> None:
    h = harness()
    inj, valid, _ = _batch(h, specs, seed)
    out = h.run([(at, d) for at, d, _ in inj], datagrams=True)
    _totals["inputs"] += len(inj)
    _totals["examples"] += 1
    assert out.non_finite_ok == 0
    assert compare(h.clean, out) == 0
    # each injected packet with a valid CRC: one frame more, dropped once
    assert out.frames - h.clean.frames == valid
    assert out.drops - h.clean.drops == valid
    assert out.counters["resets"] == h.clean.counters["resets"]
    assert out.counters["accepted"]["HIGHRES_IMU"] >= h.clean.counters["accepted"]["HIGHRES_IMU"]


def test_at_least_100k_inputs_were_tried() -> None:
    if _totals["examples"] == 0:
        pytest.skip("the property test did not run in this session")
    print(f"fuzz: {_totals['inputs']} inputs in {_totals['examples']} examples")
    assert _totals["inputs"] >= 100_000, _totals


@settings(max_examples=30, deadline=None, derandomize=True, database=None,
          suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])
@given(seed=st.integers(0, 2**32 - 1))
def test_a_byte_stream_with_bad_input_gives_the_clean_outputs(seed) -> None:
    """Serial/TCP: chunks joined into one stream. Truncated packets are left out here:
    one followed by another packet can pass the 16-bit CRC by chance (signing is the
    defence); every other kind must leave the outputs as they were."""
    h = harness()
    inj, _, _ = _batch(h, [], seed)
    out = h.run([(at, d) for at, d, kind in inj if kind != TRUNCATED], datagrams=False)
    assert out.non_finite_ok == 0
    assert compare(h.clean, out) == 0


def test_truncated_packets_in_a_byte_stream_never_raise_or_send_non_finite() -> None:
    h = harness()
    rng = random.Random(7)
    n = len(h.records)
    inj = []
    for _ in range(2000):
        at = rng.randrange(n)
        inj.append((at, h.make(TRUNCATED if rng.random() < 0.7 else DUPLICATE, at,
                               rng.getrandbits(31), rng.getrandbits(31), 0.0, b"")[0]))
    out = h.run(inj, datagrams=False)
    assert out.non_finite_ok == 0
    ok = sum(1 for p in out.preds if p[0] == "ok")
    assert ok >= sum(1 for p in h.clean.preds if p[0] == "ok") - 2
