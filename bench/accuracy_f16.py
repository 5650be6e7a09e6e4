"""Prediction accuracy on the simulated F-16 (issue 3's targets), end to end.

For each maneuver and seed: ``sitl-replay simulate`` -> ``companion replay`` (config
``config/f16.yaml``, gyro mode; and paper mode, Eq. 2 literally, at each smoother lag of
``--paper-lags``) -> ``sitl-replay evaluate --json``. Also the smoother's quality on the
same streams: the pipeline's smoother over the tlog's HIGHRES_IMU against the truth's
noise-free specific force at the IMU and body rates, at the smoothed (delayed) times.

Writes every number to ``bench/results/accuracy_f16.json`` and the tables (markdown) to
``bench/results/accuracy_f16.md``; prints the tables and the target checks.

  python bench/accuracy_f16.py                    # A, B, C; tables for seed 0, checks 0-2
  python bench/accuracy_f16.py --seeds 0 --paper-lags 12
"""

from __future__ import annotations

import argparse
import json
import math
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import yaml

ROOT = Path(__file__).resolve().parent.parent
RESULTS = ROOT / "bench" / "results"
CONFIG = ROOT / "config" / "f16.yaml"
G0 = 9.80665
FT_M = 0.3048
PHASES = ("steady", "maneuvering", "quasi-steady")
PREDICTORS = ("blend", "helix", "series", "straight", "const_accel", "circular")
BASELINES = ("straight", "const_accel", "circular")
STEADY_400FT_PCT = 0.05  # issue 3: steady and quasi-steady, s = 400 ft
STEADY_2000FT_PCT = 1.0  # and s = 2000 ft


def _run(cmd: list[str]) -> None:
    r = subprocess.run(cmd, capture_output=True, text=True)
    if r.returncode != 0:
        raise SystemExit(f"{' '.join(cmd)} failed ({r.returncode}):\n{r.stderr[-2000:]}")


def _config(work: Path, mode: str, lag: int | None) -> Path:
    cfg = yaml.safe_load(CONFIG.read_text())
    cfg.setdefault("prediction", {})["intrinsics"] = mode
    if lag is not None:
        cfg.setdefault("smoother", {})["lag_samples"] = int(lag)
    path = work / f"f16_{mode}_{lag or 'rule'}.yaml"
    path.write_text(yaml.safe_dump(cfg, sort_keys=False))
    return path


def _evaluate(tlog: Path, truth: Path, config: Path, tag: str) -> dict:
    pred = tlog.with_name(f"{tlog.stem}.{tag}.jsonl")
    out = tlog.with_name(f"{tlog.stem}.{tag}.eval.json")
    _run(["companion", "replay", str(tlog), "--config", str(config), "--predictions",
          str(pred), "--quiet"])
    _run(["sitl-replay", "evaluate", "--truth", str(truth), "--predictions", str(pred),
          "--json", str(out)])
    return json.loads(out.read_text())


def smoother_quality(tlog: Path, truth_path: Path, config: Path) -> dict:
    """rms error of the smoothed accelerometer (g) and gyro (deg/s) against the truth at
    the estimates' own (delayed) sample times, after 3 L samples of settling."""
    from companion.estimation import SensorSmoother
    from sitl_replay.evaluate import smoother_params_from_config
    from sitl_replay.report import read_raw_imu
    from sitl_replay.truth import read_truth

    params = smoother_params_from_config(str(config))
    raw = read_raw_imu(tlog)
    truth = read_truth(truth_path)
    ss = SensorSmoother(params)
    acc_s, gyr_s = ss.smooth(raw["accel"], raw["gyro"])
    n = acc_s.shape[0]
    t_us = raw["time_us"][:n]
    idx = np.searchsorted(truth.time_us, t_us)
    ok = (idx < truth.time_us.size)
    ok[ok] &= truth.time_us[idx[ok]] == t_us[ok]
    ok[: 3 * ss.lag] = False
    i = idx[ok]
    f_err = acc_s[ok, :, 0] - truth.f_imu_body_mps2[i]
    w_err = gyr_s[ok, :, 0] - truth.omega_body_radps[i]
    raw_f = raw["accel"][:n][ok] - truth.f_imu_body_mps2[i]
    raw_w = raw["gyro"][:n][ok] - truth.omega_body_radps[i]
    return {
        "samples": int(ok.sum()), "lag_samples": int(ss.lag), "delay_s": float(ss.delay_s),
        "accel_rms_g": float(np.sqrt(np.mean(f_err ** 2)) / G0),
        "accel_noise_rms_g": float(np.sqrt(np.mean(raw_f ** 2)) / G0),
        "gyro_rms_deg_s": float(np.degrees(np.sqrt(np.mean(w_err ** 2)))),
        "gyro_noise_rms_deg_s": float(np.degrees(np.sqrt(np.mean(raw_w ** 2)))),
        "gyro_sigma_v_deg_s": float(math.degrees(params.gyro_noise_radps)),
    }


def _cells(ev: dict, phase: str, name: str) -> list[dict]:
    return ev["stats"].get(phase, {}).get(name, [])


def target_checks(ev: dict) -> list[str]:
    """Issue 3's accuracy targets on one evaluation; the list of failures."""
    fails = []
    h = ev["horizons_s"]
    for phase in ("steady", "quasi-steady"):
        blend, circ = _cells(ev, phase, "blend"), _cells(ev, phase, "circular")
        for j, c in enumerate(blend):
            m = c["mean"]
            if m is None:
                continue
            s_ft = ev["s_median_ft"][j]
            if s_ft is not None and abs(s_ft - 400) < 40 and m > STEADY_400FT_PCT:
                fails.append(f"{phase} h={h[j]:g} s: {m:.4f} % > {STEADY_400FT_PCT} %")
            if s_ft is not None and abs(s_ft - 2000) < 200 and m > STEADY_2000FT_PCT:
                fails.append(f"{phase} h={h[j]:g} s: {m:.4f} % > {STEADY_2000FT_PCT} %")
            if circ[j]["mean"] is not None and m > circ[j]["mean"]:
                fails.append(f"{phase} h={h[j]:g} s: {m:.4f} % > circular {circ[j]['mean']:.4f} %")
    blend = _cells(ev, "maneuvering", "blend")
    for j, c in enumerate(blend):
        if c["mean"] is None:
            continue
        best_name = min(BASELINES, key=lambda b: _cells(ev, "maneuvering", b)[j]["mean"])
        best = _cells(ev, "maneuvering", best_name)[j]["mean"]
        if c["mean"] > best:
            fails.append(f"maneuvering h={h[j]:g} s: {c['mean']:.3f} % > {best_name} {best:.3f} %")
    return fails


def _fmt(x: float | None) -> str:
    if x is None:
        return "–"
    return f"{x:.4f}" if x < 0.1 else f"{x:.3f}" if x < 10 else f"{x:.2f}"


def markdown_table(ev: dict, title: str) -> str:
    """One maneuver and mode: per phase, horizon rows, mean / p95 per predictor."""
    lines = [f"#### {title}", ""]
    h = ev["horizons_s"]
    for phase in PHASES:
        if not _cells(ev, phase, "blend") or all(c["n"] == 0 for c in _cells(ev, phase, "blend")):
            continue
        lines.append(f"*{phase}* (mean / p95, % of s)")
        lines.append("")
        lines.append("| h [s] | s [ft] | " + " | ".join(PREDICTORS) + " |")
        lines.append("|---|---|" + "---|" * len(PREDICTORS))
        for j in range(len(h)):
            s_ft = ev["s_median_ft"][j]
            row = [f"{h[j]:g}", f"{s_ft:.0f}" if s_ft else "–"]
            for name in PREDICTORS:
                cells = _cells(ev, phase, name)
                c = cells[j] if j < len(cells) else {"mean": None, "p95": None}
                row.append(f"{_fmt(c['mean'])} / {_fmt(c['p95'])}")
            lines.append("| " + " | ".join(row) + " |")
        lines.append("")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--maneuvers", default="A,B,C")
    ap.add_argument("--seeds", default="0,1,2",
                    help="seeds checked against the targets (tables for the first)")
    ap.add_argument("--paper-lags", default="12,24,36",
                    help="smoother lags L for paper mode (12 = the paper; 2-3x: Ref. 13)")
    ap.add_argument("--work", default=None, help="keep the streams here (default: temp dir)")
    ap.add_argument("--json", default=str(RESULTS / "accuracy_f16.json"))
    ap.add_argument("--markdown", default=str(RESULTS / "accuracy_f16.md"))
    args = ap.parse_args(argv)
    maneuvers = [m for m in args.maneuvers.split(",") if m]
    seeds = [int(s) for s in args.seeds.split(",") if s]
    lags = [int(s) for s in args.paper_lags.split(",") if s]
    t_start = time.perf_counter()
    tmp = None
    if args.work:
        work = Path(args.work)
        work.mkdir(parents=True, exist_ok=True)
    else:
        tmp = tempfile.TemporaryDirectory(prefix="accuracy_f16_")
        work = Path(tmp.name)
    gyro_cfg = _config(work, "gyro", None)
    paper_cfgs = {L: _config(work, "paper", L) for L in lags}
    results: dict = {"config": str(CONFIG.relative_to(ROOT)), "maneuvers": {}, "checks": {}}
    md = ["# Prediction accuracy on the simulated F-16 (`bench/accuracy_f16.py`)", "",
          f"Streams: `sitl-replay simulate --seed {seeds[0]}`; config `config/f16.yaml`; "
          "error in % of s = |V(t0)| h (paper's metric), phases from the truth "
          "(`sitl-replay evaluate`). *blend* is the mode's prediction; *helix* the Frenet "
          "helix (Eq. 5) and *series* Eq. 6 of the same mode's intrinsics; the last three "
          "are the baselines.", ""]
    smooth_rows = []
    for man in maneuvers:
        results["maneuvers"][man] = {}
        for seed in seeds:
            d = work / f"seed{seed}"
            d.mkdir(exist_ok=True)
            _run(["sitl-replay", "simulate", "--maneuver", man, "--out", str(d),
                  "--seed", str(seed)])
            tlog, truth = d / f"{man}.tlog", d / f"{man}.truth.csv"
            entry: dict = {}
            ev = _evaluate(tlog, truth, gyro_cfg, "gyro")
            entry["gyro"] = {"stats": ev["stats"], "phases": ev["phases"]}
            fails = target_checks(ev)
            results["checks"][f"{man}/seed{seed}"] = fails
            print(f"{man} seed {seed}: gyro mode {'meets every target' if not fails else fails}",
                  flush=True)
            if seed == seeds[0]:
                horizons, s_ft = ev["horizons_s"], ev["s_median_ft"]
                md.append(f"## Maneuver {man}")
                md.append("")
                md.append(markdown_table(ev, f"{man}, gyro mode (default), L by the rule"))
                for L, cfg in paper_cfgs.items():
                    evp = _evaluate(tlog, truth, cfg, f"paper{L}")
                    entry[f"paper_L{L}"] = {"stats": evp["stats"]}
                    md.append(markdown_table(evp, f"{man}, paper mode (Eq. 2), L = {L}"))
                q = smoother_quality(tlog, truth, gyro_cfg)
                entry["smoother"] = q
                smooth_rows.append((man, q))
                entry["horizons_s"], entry["s_median_ft"] = horizons, s_ft
            results["maneuvers"][man][f"seed{seed}"] = entry
    md.append("## Smoother quality (accelerometers m = 2, gyros m = 3, one lag)")
    md.append("")
    md.append("| maneuver | L | delay [ms] | accel rms [g] (raw noise) | gyro rms [deg/s] "
              "(raw noise) | gyro rms / sigma_v |")
    md.append("|---|---|---|---|---|---|")
    for man, q in smooth_rows:
        md.append(f"| {man} | {q['lag_samples']} | {1e3 * q['delay_s']:.0f} | "
                  f"{q['accel_rms_g']:.5f} ({q['accel_noise_rms_g']:.4f}) | "
                  f"{q['gyro_rms_deg_s']:.4f} ({q['gyro_noise_rms_deg_s']:.4f}) | "
                  f"{q['gyro_rms_deg_s'] / q['gyro_sigma_v_deg_s']:.3f} |")
    md.append("")
    md.append("Targets: accel rms <= 0.003 g, gyro rms < sigma_v / 3 (ratio < 0.333), "
              "delay <= 60 ms.")
    md.append("")
    md.append("## Target checks, gyro mode (seeds " + ", ".join(map(str, seeds)) + ")")
    md.append("")
    for k, v in results["checks"].items():
        md.append(f"- {k}: " + ("all met" if not v else "; ".join(v)))
    md.append("")
    results["wall_s"] = time.perf_counter() - t_start
    Path(args.json).parent.mkdir(parents=True, exist_ok=True)
    Path(args.json).write_text(json.dumps(results, indent=1) + "\n")
    Path(args.markdown).write_text("\n".join(md))
    print("\n".join(md))
    print(f"wrote {args.json} and {args.markdown} ({results['wall_s']:.0f} s)")
    if tmp is not None:
        tmp.cleanup()
    return 0 if not any(results["checks"].values()) else 1


if __name__ == "__main__":
    sys.exit(main())
