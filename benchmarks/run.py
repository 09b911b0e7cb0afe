#!/usr/bin/env python
"""onepedal benchmarks: speed and scale against what a user would pick instead.

    .venv/bin/python benchmarks/run.py            # full run (see benchmarks/README.md for its duration)
    .venv/bin/python benchmarks/run.py --quick    # smoke version, about 2-3 minutes on 2 cores
    .venv/bin/python benchmarks/run.py --out benchmarks/results.json

Workloads (benchmarks/README.md explains the method):

  (a) one paper maneuver (paper-speed, FCTS, metrics only) against SciPy solve_ivp (RK45, LSODA,
      Radau), odeint, CasADi CVODES and numba (fixed-step RK4, adaptive Dormand-Prince) on the same
      equations, each at the loosest setting that reaches the accuracy of onepedal; the C core alone
      (benchmarks/bench_core.c) and the Python-call overhead;
  (b) a batch of 10,000 maneuvers (mass, tire.D, grade offset, initial speed varied);
  (c) cost against maneuver length (x1, x10, x100 of a periodic paper-speed profile);
  (d) cost against batch size (1e2 .. 1e4, 1e5 in full mode);
  (e) peak memory per run with and without traces (subprocesses: tracemalloc + ru_maxrss);
  (f) long runs, metrics only: onepedal.simulate for 120 s, 12,000 s and 100,000 s (paper-speed with
      sim.t_end raised; WLTC 3b repeated as a CSV speed profile): cost per simulated second and peak
      memory (fresh subprocess each), and simulate vs the C core for paper-speed in the same process;
  (h) the harder peers: the single run from v0 = 15 m/s against numba RK4 at its equal-accuracy step (1 step
      per tick converges there), and 4,000 paper-speed-wind runs against a numba prange RK4 at 2 steps per tick.

The maneuvers reach the core as knots (onepedal.compile.compile_scenario -> Compiled.profiles);
the peers, which take per-tick arrays, get them from Compiled.sampled() (the core's own evaluation).

Every comparison is a ratio measured in the same process, repetitions interleaved, medians taken.
"""
from __future__ import annotations

import argparse
import gc
import json
import math
import os
import platform
import re
import resource
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
sys.path.insert(0, str(HERE))

import numpy as np  # noqa: E402

import onepedal  # noqa: E402
from onepedal.compile import compile_scenario  # noqa: E402
from onepedal.scenario import load_scenario  # noqa: E402
from onepedal.simulate import run_compiled  # noqa: E402

import machine  # noqa: E402
import peers  # noqa: E402

#: Equal accuracy: largest relative difference of the compared metrics.
REL_TOL = 1e-3
#: Converged reference of onepedal itself (checked in README: identical to 9 digits to 64 substeps, tol 1e-9).
CONVERGED = {"sim.substeps": 16, "sim.tol": 1e-8}
if "jac_every" in onepedal.Scenario.model_fields["sim"].annotation.model_fields:
    CONVERGED["sim.jac_every"] = 1  # a fresh Jacobian at every tick for the reference
RTOL_LADDER = [1e-2, 1e-3, 1e-4, 1e-5, 1e-6, 1e-7, 1e-8, 1e-9]
NSUB_LADDER = [1, 2, 4, 8, 16, 32, 64, 128, 256, 512]
WORKERS = 2
TARGETS = {
    "single_run_ms": 3.0,
    "batch_10k_s": 3.0,
    "batch_1e6_min": 30.0,
    "speedup_single": 3.0,
    "speedup_batch": 3.0,
}


# ----------------------------------------------------------------------------- helpers

def now() -> float:
    return time.perf_counter()


def median(xs):
    return float(statistics.median(xs))


def time_calls(f, n: int) -> list[float]:
    out = []
    for _ in range(n):
        t = now()
        f()
        out.append(now() - t)
    return out


def rel_errors(m: dict, ref: dict, keys=peers.METRIC_KEYS) -> dict:
    return {k: abs(float(m[k]) - float(ref[k])) / max(abs(float(ref[k])), 1e-300) for k in keys}


def max_rel(m: dict, ref: dict) -> float:
    return max(rel_errors(m, ref).values())


def log(msg: str) -> None:
    print(msg, file=sys.stderr, flush=True)


def fmt_s(t: float) -> str:
    if t is None or not math.isfinite(t):
        return "-"
    if t < 1e-3:
        return f"{t * 1e6:.0f} us"
    if t < 1.0:
        return f"{t * 1e3:.2f} ms"
    if t < 120:
        return f"{t:.2f} s"
    return f"{t / 60:.1f} min"


def scenario_raw(name: str = "paper-speed") -> dict:
    return load_scenario(name).model_dump(by_alias=True, exclude_none=True, mode="json")


def periodic_scenario(reps: int, trace_every: int = 0) -> dict:
    """paper-speed repeated ``reps`` times. Each 120 s period has the paper's segments and a
    -1 m/s^2 return over 110-120 s, so every period starts again at 10 m/s (the paper's profile
    gains 10 m/s per period and cannot be repeated as is)."""
    raw = scenario_raw()
    acc, grade, aero = [], [], []
    for r in range(reps):
        o = 120.0 * r
        acc += [{"start": 20 + o, "end": 30 + o, "value": 2.5}, {"start": 100 + o, "end": 110 + o, "value": -1.5},
                {"start": 110 + o, "end": 120 + o, "value": -1.0}]
        grade.append({"start": 50 + o, "end": 60 + o, "value": 11.0})
        aero.append({"start": 70 + o, "end": 80 + o, "value": 1.3})
    raw["name"] = f"paper-speed-periodic-x{reps}"
    raw["reference"]["acceleration"]["segments"] = acc
    raw["road"]["grade"]["segments"] = grade
    raw["wind"]["aero_factor"]["segments"] = aero
    raw["sim"]["t_end"] = 120.0 * reps
    raw["sim"]["trace_every"] = trace_every
    return raw


def batch_inputs(n: int, seed: int = 20240501) -> dict:
    """The batch: mass +-20 %, peak friction tire.D 0.2-1.0, grade offset +-3 deg, v0 5-15 m/s."""
    rng = np.random.default_rng(seed)
    m0 = load_scenario("paper-speed").vehicle.mass
    return {"vehicle.mass": m0 * rng.uniform(0.8, 1.2, n), "tire.D": rng.uniform(0.2, 1.0, n),
            "road.grade_offset": rng.uniform(-3.0, 3.0, n), "initial.v0": rng.uniform(5.0, 15.0, n)}


def take(params: dict, idx) -> dict:
    return {k: np.asarray(v)[idx] for k, v in params.items()}


# ----------------------------------------------------------------------------- peers of the single run

class Peer:
    """One peer: a runner taking a setting, a ladder of settings (loose -> tight)."""

    def __init__(self, key, label, ladder, run, fmt, preset, prepare=None, note=""):
        self.key, self.label, self.ladder, self._run, self.fmt = key, label, ladder, run, fmt
        self.preset, self.prepare, self.note = preset, prepare, note
        self.setting = None
        self.ctx = None
        self.tried = []
        self.equal = False
        self.best_err = math.inf

    def run(self, deadline=None):
        return self._run(self.setting, self.ctx, deadline)

    def use(self, s):
        self.setting = s
        self.ctx = self.prepare(s) if self.prepare else None


def make_peers(prob: peers.Problem) -> list[Peer]:
    dt = prob.dt
    rt = lambda s: f"rtol={s:.0e}, atol={s * 1e-2:.0e}"  # noqa: E731
    return [
        Peer("scipy_rk45", "SciPy solve_ivp RK45, per tick", RTOL_LADDER,
             lambda s, c, d: peers.scipy_solve_ivp(prob, "RK45", s, s * 1e-2, deadline=d), rt, 1e-5),
        Peer("scipy_lsoda", "SciPy solve_ivp LSODA (max_step=dt), per tick", RTOL_LADDER,
             lambda s, c, d: peers.scipy_solve_ivp(prob, "LSODA", s, s * 1e-2, max_step=dt, deadline=d), rt, 1e-4),
        Peer("scipy_radau", "SciPy solve_ivp Radau, per tick", RTOL_LADDER,
             lambda s, c, d: peers.scipy_solve_ivp(prob, "Radau", s, s * 1e-2, deadline=d), rt, 1e-4),
        Peer("scipy_odeint", "SciPy odeint (LSODA), per tick", RTOL_LADDER,
             lambda s, c, d: peers.scipy_odeint(prob, s, s * 1e-2, deadline=d), rt, 1e-4),
        Peer("casadi_cvodes", "CasADi integrator('cvodes'), built once, per tick", RTOL_LADDER,
             lambda s, c, d: peers.casadi_cvodes(prob, s, s * 1e-2, F=c, deadline=d), rt, 1e-4,
             prepare=lambda s: peers.casadi_integrator(prob, s, s * 1e-2)),
        Peer("numba_rk4", "numba RK4 fixed step, whole run jitted", NSUB_LADDER,
             lambda s, c, d: peers.numba_rk4(prob, s), lambda s: f"{s} steps/tick (h = {dt / s * 1e3:.3g} ms)", 2),
        Peer("numba_dopri", "numba Dormand-Prince 5(4) adaptive, whole run jitted", RTOL_LADDER,
             lambda s, c, d: peers.numba_dopri(prob, s, s * 1e-2), rt, 1e-5,
             note="not asked for: the adaptive explicit scheme a careful user writes next"),
    ]


def tune_peer(p: Peer, ref: dict, conv: dict, quick: bool, max_run_s: float) -> None:
    """Loosest setting on the ladder whose metrics are within REL_TOL of onepedal's."""
    ladder = p.ladder
    if quick and p.preset in ladder:
        ladder = ladder[ladder.index(p.preset):]
    for s in ladder:
        p.use(s)
        t = now()
        try:
            m = p.run(deadline=t + max_run_s)
        except peers.PeerTimeout as exc:
            p.tried.append({"setting": p.fmt(s), "error": f"timeout after {max_run_s:.0f} s ({exc})"})
            log(f"  {p.key:14s} {p.fmt(s):32s} timeout")
            break
        except Exception as exc:  # a solver that fails at a setting is reported, not fatal
            p.tried.append({"setting": p.fmt(s), "error": f"{type(exc).__name__}: {exc}"})
            log(f"  {p.key:14s} {p.fmt(s):32s} failed: {exc}")
            continue
        el = now() - t
        err = max_rel(m, ref) if m.get("status") == "ok" else math.inf
        p.best_err = min(p.best_err, err)
        p.tried.append({"setting": p.fmt(s), "max_rel_err_vs_onepedal": err,
                        "max_rel_err_vs_converged": max_rel(m, conv), "time_s": el,
                        "per_metric": rel_errors(m, ref)})
        log(f"  {p.key:14s} {p.fmt(s):32s} err {err:.2e}  {fmt_s(el)}")
        if err <= REL_TOL:
            p.equal = True
            p.metrics = m
            return


def bench_core_build(tmp: Path, debug: bool = False, project_flags: bool = False) -> Path | None:
    """gcc -O2 (as asked), or the core's own CMake Release flags (-O3 -fno-math-errno, C99)."""
    gcc = shutil.which("gcc")
    if not gcc:
        return None
    exe = tmp / ("bench_core_g" if debug else "bench_core_o3" if project_flags else "bench_core")
    flags = ["-O3", "-fno-math-errno", "-std=c99", "-D_XOPEN_SOURCE=600"] if project_flags else ["-O2", "-std=gnu99"]
    cmd = [gcc, *flags, "-I", str(ROOT / "core" / "include"), *map(str, sorted((ROOT / "core" / "src").glob("*.c"))),
           str(HERE / "bench_core.c"), "-lm", "-o", str(exe)]
    if debug:
        cmd.insert(2, "-g")
    subprocess.run(cmd, check=True, capture_output=True, text=True)
    return exe


#: Signals of a compiled scenario in the order of bench_core's profile file.
KNOT_SIGNALS = ("ref", "grade", "wind", "aero", "mu")


def knot_bytes(c) -> int:
    """Bytes of the knots a compiled scenario hands to the core (what a run's inputs weigh now)."""
    return int(sum(v.nbytes for v in c.profiles.values() if isinstance(v, np.ndarray)))


def write_profiles_bin(c, path: Path) -> None:
    """The knots of a compiled scenario for bench_core (format in bench_core.c): a header of 19
    little-endian doubles (version 2, n_steps, dt_s, v_max_mps, ref_kind, ref_x0_m, ref_v0_mps,
    grade_offset_rad, initial x and v, the knot counts of ref/grade/wind/aero/mu, the `by` of
    grade/wind/aero/mu), then each signal's s and y."""
    pr = c.profiles
    sig = {k: (np.asarray(pr[f"{k}_s"], dtype=float), np.asarray(pr[f"{k}_y"], dtype=float)) for k in KNOT_SIGNALS}
    head = [2.0, float(c.config["n_steps"]), float(c.config["dt_s"]), float(c.config["v_max_mps"]),
            float(pr["ref_kind"]), float(pr["ref_x0_m"]), float(pr["ref_v0_mps"]), float(pr["grade_offset_rad"]),
            float(c.x0[0]), float(c.x0[1])]
    head += [float(len(sig[k][0])) for k in KNOT_SIGNALS]
    head += [float(pr[f"{k}_by"]) for k in KNOT_SIGNALS[1:]]
    body = [a for k in KNOT_SIGNALS for a in sig[k]]
    np.concatenate([np.array(head), *body]).astype("<f8").tofile(path)


#: Run settings of the compiled paper-speed scenario that bench_core must share (set by workload_single).
CORE_CFG: dict = {"substeps": 1, "tol_mps": 1e-4}


def _core_args_env(reps: int, prof_bin: Path):
    env = dict(os.environ)
    if "jac_every" in CORE_CFG:  # the core reuses the Jacobian for N ticks (bench_core reads OP_JAC_EVERY)
        env["OP_JAC_EVERY"] = str(int(CORE_CFG["jac_every"]))
    return ["0", "0", str(int(CORE_CFG["substeps"])), str(reps), repr(float(CORE_CFG["tol_mps"])), str(prof_bin)], env


def bench_core_run(exe: Path, prof_bin: Path, reps: int) -> dict:
    args, env = _core_args_env(reps, prof_bin)
    out = subprocess.run([str(exe), *args], check=True, capture_output=True, text=True, env=env).stdout
    m = re.search(r"status (\d+)\s+mean ([\d.]+) ms\s+best ([\d.]+) ms\s+median ([\d.]+) ms", out)
    metrics = {}
    for line in out.splitlines()[1:]:
        parts = line.split()
        if len(parts) == 2:
            metrics[parts[0]] = float(parts[1])
    return {"status": int(m.group(1)), "mean_ms": float(m.group(2)), "best_ms": float(m.group(3)),
            "median_ms": float(m.group(4)), "metrics": metrics}


def callgrind_profile(tmp: Path, prof_bin: Path) -> dict | None:
    """Instruction counts per function inside op_sim_run (3 runs of paper-speed)."""
    if not (shutil.which("valgrind") and shutil.which("callgrind_annotate")):
        return None
    exe = bench_core_build(tmp, debug=True)
    out = tmp / "callgrind.out"
    reps = 3
    args, env = _core_args_env(reps, prof_bin)
    subprocess.run(["valgrind", "--tool=callgrind", "--toggle-collect=op_sim_run", f"--callgrind-out-file={out}",
                    str(exe), *args], check=True, capture_output=True, env=env)
    res = {}
    for incl in ("no", "yes"):
        txt = subprocess.run(["callgrind_annotate", f"--inclusive={incl}", str(out)], capture_output=True,
                             text=True).stdout
        rows, seen = [], set()
        for line in txt.splitlines():
            mm = re.match(r"\s*([\d,]+) \(\s*([\d.]+)%\)\s+(\S+):(\S+)", line)
            if mm and "PROGRAM TOTALS" not in line:
                fn = mm.group(4)
                src = mm.group(3).split("/")[-1]
                if fn in seen or fn in ("main", "(below") or fn.startswith("__libc_start") or fn.startswith("0x"):
                    continue
                seen.add(fn)
                rows.append({"function": fn, "file": src, "instr_per_run": int(mm.group(1).replace(",", "")) // reps,
                             "percent": float(mm.group(2))})
        res["self" if incl == "no" else "inclusive"] = rows[:16]
    tot = re.search(r"([\d,]+) \(100.0%\)\s+PROGRAM TOTALS", subprocess.run(
        ["callgrind_annotate", str(out)], capture_output=True, text=True).stdout)
    if tot:
        res["instr_per_run"] = int(tot.group(1).replace(",", "")) // reps
    return res


def workload_single(R: dict, rows: list, quick: bool, tmp: Path) -> None:
    log("(a) single run: paper-speed, FCTS, metrics only")
    sc = load_scenario("paper-speed")
    c = compile_scenario(sc, trace=False)
    CORE_CFG.update({k: c.config[k] for k in ("substeps", "tol_mps", "jac_every") if k in c.config})
    prob = peers.problem_from_compiled(c)
    ref = onepedal.simulate("paper-speed", trace=False).metrics
    conv = onepedal.simulate("paper-speed", trace=False, overrides=CONVERGED).metrics
    op_err_conv = max_rel(ref, conv)

    # onepedal timings (also warms everything up)
    sim = lambda: onepedal.simulate("paper-speed", trace=False)  # noqa: E731
    raw = lambda: run_compiled(c)  # noqa: E731
    time_calls(sim, 5)
    time_calls(raw, 5)

    exe = bench_core_build(tmp)
    try:
        exe3 = bench_core_build(tmp, project_flags=True)
    except subprocess.CalledProcessError:
        exe3 = None
    prof_bin = tmp / "paper_speed_profiles.bin"
    write_profiles_bin(c, prof_bin)
    core = bench_core_run(exe, prof_bin, 20) if exe else None
    core_err = max_rel(core["metrics"], ref) if core else None

    log("  numba JIT compile ...")
    t = now()
    peers.numba_funcs()
    peers.numba_rk4(prob, 2)
    peers.numba_dopri(prob, 1e-5, 1e-7)
    jit_s = now() - t

    plist = make_peers(prob)
    max_run_s = 60.0 if quick else 300.0
    for p in plist:
        tune_peer(p, ref, conv, quick, max_run_s)

    # interleaved timing rounds
    rounds = 1 if quick else 3
    n_op = 30 if quick else 60
    T = {"onepedal.simulate": [], "onepedal run_compiled": [], "C core (bench_core)": [],
         "C core (bench_core, -O3 -fno-math-errno)": []}
    T.update({p.key: [] for p in plist if p.equal})
    ratio = {p.key: [] for p in plist if p.equal}
    for r in range(rounds):
        log(f"  timing round {r + 1}/{rounds}")
        t_sim = median(time_calls(sim, n_op))
        t_raw = median(time_calls(raw, n_op))
        T["onepedal.simulate"].append(t_sim)
        T["onepedal run_compiled"].append(t_raw)
        if exe:
            T["C core (bench_core)"].append(bench_core_run(exe, prof_bin, 200 if quick else 400)["median_ms"] * 1e-3)
        if exe3:
            T["C core (bench_core, -O3 -fno-math-errno)"].append(
                bench_core_run(exe3, prof_bin, 200 if quick else 400)["median_ms"] * 1e-3)
        for p in plist:
            if not p.equal:
                continue
            n = 5 if p.key.startswith("numba") else 1
            tp = median(time_calls(p.run, n))
            T[p.key].append(tp)
            ratio[p.key].append(tp / t_sim)
    med = {k: (median(v) if v else None) for k, v in T.items()}
    speed = {k: median(v) for k, v in ratio.items()}
    # where the Python side of simulate goes
    breakdown = {"load_scenario_ms": median(time_calls(lambda: load_scenario("paper-speed"), n_op)) * 1e3,
                 "compile_scenario_ms": median(time_calls(lambda: compile_scenario(sc, trace=False), n_op)) * 1e3,
                 "run_compiled_ms": median(time_calls(raw, n_op)) * 1e3}
    fastest = min(speed, key=speed.get) if speed else None

    R["single_run"] = {
        "scenario": "paper-speed", "controller": "fcts", "t_end_s": 120.0, "dt_s": 0.01,
        "onepedal_metrics": {k: ref[k] for k in peers.METRIC_KEYS},
        "onepedal_default_vs_converged_max_rel": op_err_conv,
        "median_s": med, "rounds": rounds,
        "python_overhead_ms": (med["onepedal.simulate"] - med["C core (bench_core)"]) * 1e3 if core else None,
        "binding_overhead_ms": (med["onepedal run_compiled"] - med["C core (bench_core, -O3 -fno-math-errno)"]) * 1e3
        if med.get("C core (bench_core, -O3 -fno-math-errno)") else None,
        "validate_compile_overhead_ms": (med["onepedal.simulate"] - med["onepedal run_compiled"]) * 1e3,
        "overhead_breakdown": breakdown,
        "c_core": {"compiler": "gcc -O2 -std=gnu99", "median_ms": med["C core (bench_core)"] * 1e3 if core else None,
                   "metrics_max_rel_vs_simulate": core_err},
        "numba_jit_compile_s": jit_s,
        "peers": {p.key: {"label": p.label, "equal_accuracy": p.equal, "setting": p.fmt(p.setting) if p.equal else None,
                          "best_max_rel_err": p.best_err, "tried": p.tried,
                          "median_s": med.get(p.key), "time_ratio_vs_simulate": speed.get(p.key), "note": p.note}
                  for p in plist},
        "fastest_peer": fastest,
        "speedup_vs_fastest_peer": speed[fastest] if fastest else None,
        "speedup_vs_fastest_peer_raw": (med[fastest] / med["onepedal run_compiled"]) if fastest else None,
    }
    R["_single_prob"] = prob
    R["_single_plist"] = plist
    R["_prof_bin"] = prof_bin

    rows.append(("section", "(a) one paper maneuver, paper-speed 120 s, metrics only"))
    rows.append(("onepedal.simulate", "default (ROS2, tol 1e-4)", f"{op_err_conv:.1e}*",
                 fmt_s(med["onepedal.simulate"]), "1", "end to end: validate + compile + C"))
    rows.append(("onepedal run_compiled", "same", "0", fmt_s(med["onepedal run_compiled"]),
                 f"{med['onepedal run_compiled'] / med['onepedal.simulate']:.2f}", "precompiled inputs, one C call"))
    if core:
        rows.append(("C core alone (bench_core.c)", "gcc -O2", f"{core_err:.0e}", fmt_s(med["C core (bench_core)"]),
                     f"{med['C core (bench_core)'] / med['onepedal.simulate']:.2f}",
                     f"Python overhead {R['single_run']['python_overhead_ms']:.2f} ms"))
    k3 = "C core (bench_core, -O3 -fno-math-errno)"
    if med.get(k3):
        rows.append(("C core alone (bench_core.c)", "gcc -O3 -fno-math-errno (CMake)", "", fmt_s(med[k3]),
                     f"{med[k3] / med['onepedal.simulate']:.2f}",
                     f"validate + compile + binding: {(med['onepedal.simulate'] - med[k3]) * 1e3:.2f} ms"))
    for p in plist:
        if p.equal:
            rows.append((p.label, p.fmt(p.setting), f"{max_rel(p.metrics, ref):.1e}", fmt_s(med[p.key]),
                         f"{speed[p.key]:.1f}", ("fastest peer; " if p.key == fastest else "") + p.note))
        else:
            rows.append((p.label, "none reached 1e-3", f"{p.best_err:.1e}", "not timed", "-", "not equal accuracy"))


# ----------------------------------------------------------------------------- batch

def batch_subsample(params: dict, k_random: int) -> tuple[np.ndarray, np.ndarray]:
    """First k runs (random) plus the corners of the parameter box (hardest for fixed steps):
    the 3 lowest tire.D, lowest v0, lowest and highest grade offset, lowest and highest mass."""
    n = len(params["tire.D"])
    corner = []
    for key, highest in (("tire.D", False), ("initial.v0", False), ("road.grade_offset", False),
                         ("road.grade_offset", True), ("vehicle.mass", False), ("vehicle.mass", True)):
        order = np.argsort(np.asarray(params[key]))
        corner += [int(i) for i in (order[::-1] if highest else order)[:3]]
    rnd = list(range(min(k_random, n)))
    corner = [i for i in dict.fromkeys(corner) if i not in rnd]
    return np.array(rnd + corner), np.array(corner, dtype=int)


def batch_peer_inputs(params: dict, base: peers.Problem):
    return peers.batch_params(base, np.asarray(params["vehicle.mass"]), np.asarray(params["tire.D"]),
                              np.radians(np.asarray(params["road.grade_offset"])), np.asarray(params["initial.v0"]))


def batch_errors(out_metrics: np.ndarray, ref: np.ndarray) -> np.ndarray:
    return np.max(np.abs(out_metrics - ref) / np.maximum(np.abs(ref), 1e-300), axis=1)


def workload_batch(R: dict, rows: list, quick: bool) -> None:
    N = 10_000
    log(f"(b) batch of {N} maneuvers")
    import numba

    numba.set_num_threads(WORKERS)
    sc = load_scenario("paper-speed")
    base = peers.problem_from_compiled(compile_scenario(sc, trace=False))
    params = batch_inputs(N)
    P, goff, X0 = batch_peer_inputs(params, base)
    # the peers' reference rows: the scenario compiled per distinct initial.v0 (as simulate_batch does)
    t = now()
    REF, gi = peers.references_for_v0(sc, params["initial.v0"])
    ref_rows = {"distinct_v0": int(REF.shape[0]), "build_s": now() - t, "mib": REF.nbytes / 2**20,
                "note": "compile_scenario per distinct initial.v0 + Compiled.sampled(); not in the peers' timings"}
    log(f"  peers' reference rows for {REF.shape[0]:,} initial speeds: {fmt_s(ref_rows['build_s'])} "
        f"({ref_rows['mib']:.0f} MiB, not timed)")
    env = base.prof[3:]
    K = 30 if quick else 100
    acc_idx, corner_idx = batch_subsample(params, K)
    sub = take(params, acc_idx)

    op_run = lambda: onepedal.simulate_batch("paper-speed", params=params, workers=WORKERS)  # noqa: E731
    onepedal.simulate_batch("paper-speed", params=take(params, np.arange(50)), workers=WORKERS)  # warm-up
    t = now()
    br = op_run()
    t_first = now() - t
    log(f"  onepedal 10k: {t_first:.2f} s")
    statuses = {str(k): int(v) for k, v in zip(*np.unique(br.status, return_counts=True))}
    op_all = np.column_stack([br.metrics[k] for k in peers.METRIC_KEYS])

    # converged reference on the accuracy subsample
    bc = onepedal.simulate_batch("paper-speed", params=sub, workers=WORKERS, overrides=CONVERGED)
    ref = np.column_stack([bc.metrics[k] for k in peers.METRIC_KEYS])
    op_sub = op_all[acc_idx]
    op_err = batch_errors(op_sub, ref)
    allowed = np.maximum(REL_TOL, op_err)  # equal accuracy: at least as close to converged as onepedal, or 1e-3
    log(f"  onepedal default vs converged on {len(acc_idx)} runs: max {op_err.max():.2e}, "
        f"{int((op_err > REL_TOL).sum())} runs above 1e-3")

    single = {p.key: p.setting for p in R["_single_plist"] if p.equal}

    def acc_check(method, st, fmt):
        """One setting on the accuracy subsample, against the converged reference."""
        t = now()
        if method == "rk4":
            out = peers.numba_batch(P[acc_idx], REF, gi[acc_idx], env, goff[acc_idx], X0[acc_idx],
                                    base.n_steps, "rk4", nsub=st)
        else:
            out = peers.numba_batch(P[acc_idx], REF, gi[acc_idx], env, goff[acc_idx], X0[acc_idx],
                                    base.n_steps, "dopri", rtol=st, atol=st * 1e-2)
        el = now() - t
        err = batch_errors(out[:, :5], ref)
        err[out[:, 5] != 0] = np.inf
        nbad = int((err > allowed).sum())
        log(f"  numba {method:5s} {fmt(st):30s} max err {err.max():.2e}  not equal on {nbad}/{len(acc_idx)}"
            f"  {fmt_s(el)}")
        return {"setting": fmt(st), "max_rel_err_vs_converged": float(err.max()), "runs_not_equal": nbad,
                "runs": int(len(acc_idx)), "time_s": el, "mean_plant_steps": float(out[:, 7].mean())}

    def tune_numba(method, ladder, preset, fmt):
        # the batch contains runs like the single one: start at the single-run setting (quick: preset)
        start = preset if quick else single.get("numba_" + method, ladder[0])
        lad = ladder[ladder.index(start):] if start in ladder else ladder
        tried = []
        for st in lad:
            rec = acc_check(method, st, fmt)
            tried.append(rec)
            if rec["runs_not_equal"] == 0:
                return st, tried, rec["time_s"] / len(acc_idx) * WORKERS
        return None, tried, None

    dt = base.dt
    fmt_rk4 = lambda s: f"{s} steps/tick (h = {dt / s * 1e3:.3g} ms)"  # noqa: E731
    fmt_rt = lambda s: f"rtol={s:.0e}, atol={s * 1e-2:.0e}"  # noqa: E731
    rk4_s, rk4_tried, rk4_cost = tune_numba("rk4", NSUB_LADDER, 64, fmt_rk4)
    dp_s, dp_tried, dp_cost = tune_numba("dopri", RTOL_LADDER, 1e-5, fmt_rt)

    # SciPy: the fastest SciPy/CasADi peer of the single run, on a small subsample
    splist = [p for p in R["_single_plist"] if p.equal and not p.key.startswith("numba")]
    sp = min(splist, key=lambda p: R["single_run"]["peers"][p.key]["median_s"]) if splist else None
    sp_res = None
    if sp is not None:
        ks = 2 if quick else 8
        sidx = list(range(ks)) + [int(i) for i in corner_idx[:: max(1, len(corner_idx) // (2 if quick else 4))]][: 2 if quick else 4]
        lad = sp.ladder[sp.ladder.index(sp.setting):]
        pos = {int(v): j for j, v in enumerate(acc_idx)}
        for s in lad:
            sp.use(s)
            errs, times_rnd, ok = [], [], True
            for i in sidx:
                pr = peers.subproblem(base, P, goff, X0, REF, gi, i)
                runner = {"scipy_rk45": lambda: peers.scipy_solve_ivp(pr, "RK45", s, s * 1e-2),
                          "scipy_lsoda": lambda: peers.scipy_solve_ivp(pr, "LSODA", s, s * 1e-2, max_step=dt),
                          "scipy_radau": lambda: peers.scipy_solve_ivp(pr, "Radau", s, s * 1e-2),
                          "scipy_odeint": lambda: peers.scipy_odeint(pr, s, s * 1e-2),
                          "casadi_cvodes": lambda: peers.casadi_cvodes(pr, s, s * 1e-2)}[sp.key]
                t = now()
                m = runner()
                el = now() - t
                j = pos[int(i)]
                e = float(batch_errors(np.array([[m[k] for k in peers.METRIC_KEYS]]), ref[j:j + 1])[0])
                errs.append(e)
                ok &= e <= allowed[j]
                if int(i) not in set(int(c) for c in corner_idx):
                    times_rnd.append(el)
            log(f"  {sp.key} {sp.fmt(s)} on {len(sidx)} runs: max err {max(errs):.2e}, "
                f"{median(times_rnd):.2f} s per random run")
            sp_res = {"peer": sp.key, "label": sp.label, "setting": sp.fmt(s), "runs_checked": len(sidx),
                      "max_rel_err_vs_converged": max(errs), "equal_accuracy": bool(ok),
                      "mean_s_per_run": float(np.mean(times_rnd)),
                      "extrapolated_10k_s": float(np.mean(times_rnd)) * N / WORKERS}
            if ok:
                break

    # interleaved timing: onepedal 10k vs numba on a timing subsample of random runs (extrapolated)
    rounds = 1 if quick else 3
    budget = 12.0 if quick else 30.0

    def n_timing(cost):
        if cost is None:
            return 0
        return int(min(N, max(20, budget / cost * WORKERS)))

    def post_check(out):
        """Accuracy on every timed run (beyond the subsample): runs more than 1e-3 from onepedal are
        rerun converged; a run is not equal when the peer is farther from converged than
        max(1e-3, onepedal's own error)."""
        n = out.shape[0]
        e = batch_errors(out[:, :5], op_all[:n])
        e[out[:, 5] != 0] = np.inf
        flagged = np.where(e > REL_TOL)[0]
        res = {"runs": int(n), "runs_over_1e-3_vs_onepedal": int(len(flagged)), "runs_not_equal": 0,
               "max_rel_err_vs_onepedal": float(e.max())}
        if len(flagged):
            cb = onepedal.simulate_batch("paper-speed", params=take(params, flagged), workers=WORKERS,
                                         overrides=CONVERGED)
            cv = np.column_stack([cb.metrics[k] for k in peers.METRIC_KEYS])
            ep = batch_errors(out[flagged, :5], cv)
            eo = batch_errors(op_all[flagged], cv)
            res.update(runs_not_equal=int((ep > np.maximum(REL_TOL, eo)).sum()),
                       max_rel_err_vs_converged_on_flagged=float(ep.max()),
                       onepedal_runs_over_1e3_vs_converged_on_flagged=int((eo > REL_TOL).sum()))
        return res

    def run_nb(method, st, n):
        if method == "rk4":
            return peers.numba_batch(P[:n], REF, gi[:n], env, goff[:n], X0[:n], base.n_steps, "rk4", nsub=st)
        return peers.numba_batch(P[:n], REF, gi[:n], env, goff[:n], X0[:n], base.n_steps, "dopri",
                                 rtol=st, atol=st * 1e-2)

    def validate(method, st, cost, ladder, fmt, tried):
        """Check the chosen setting on all the timing runs; tighten while some run is not equal."""
        while st is not None:
            n = n_timing(cost)
            t = now()
            out = run_nb(method, st, n)
            cost = (now() - t) / n * WORKERS
            pc = post_check(out)
            log(f"  numba {method:5s} {fmt(st):30s} check on {n} timing runs: not equal on {pc['runs_not_equal']}")
            if pc["runs_not_equal"] == 0:
                return st, n, pc
            i = ladder.index(st)
            tried.append({"setting": fmt(st), "runs_not_equal_on_timing_runs": pc["runs_not_equal"],
                          "runs": n, "note": "failed the check on the timing runs: tightened"})
            st = ladder[i + 1] if i + 1 < len(ladder) else None
            if st is not None:
                tried.append(acc_check(method, st, fmt))
            cost = cost * 2.0
        return None, 0, None

    rk4_s, n_rk4, post_rk4 = validate("rk4", rk4_s, rk4_cost, NSUB_LADDER, fmt_rk4, rk4_tried) if rk4_s else (None, 0, None)
    dp_s, n_dp, post_dp = validate("dopri", dp_s, dp_cost, RTOL_LADDER, fmt_rt, dp_tried) if dp_s else (None, 0, None)
    t_op, t_rk4, t_dp = [t_first] if rounds == 1 else [], [], []
    for r in range(rounds):
        log(f"  batch timing round {r + 1}/{rounds}")
        if rounds > 1:
            t = now()
            op_run()
            t_op.append(now() - t)
        if n_rk4:
            t = now()
            run_nb("rk4", rk4_s, n_rk4)
            t_rk4.append((now() - t) * N / n_rk4)
        if n_dp:
            t = now()
            run_nb("dopri", dp_s, n_dp)
            t_dp.append((now() - t) * N / n_dp)
    # numba at the single-run step (2 steps/tick): fast but not equal accuracy on the batch
    t = now()
    nq = 2000 if not quick else 500
    out2 = peers.numba_batch(P[:nq], REF, gi[:nq], env, goff[:nq], X0[:nq], base.n_steps, "rk4", nsub=2)
    t_rk4_2 = (now() - t) * N / nq
    e2 = batch_errors(out2[:, :5], op_all[:nq])
    frac2 = float((e2 > REL_TOL).mean())

    top = median(t_op)
    peer_t = {}
    if t_rk4:
        peer_t["numba_rk4"] = median(t_rk4)
    if t_dp:
        peer_t["numba_dopri"] = median(t_dp)
    if sp_res and sp_res["equal_accuracy"]:
        peer_t[sp_res["peer"]] = sp_res["extrapolated_10k_s"]
    fastest = min(peer_t, key=peer_t.get) if peer_t else None
    R["batch"] = {
        "n_runs": N, "workers": WORKERS, "params": {"vehicle.mass": "1346 kg x U(0.8, 1.2)", "tire.D": "U(0.2, 1.0)",
                                                    "road.grade_offset": "U(-3, 3) deg", "initial.v0": "U(5, 15) m/s"},
        "status_counts": statuses,
        "peer_reference_rows": ref_rows,
        "onepedal_s": top, "onepedal_s_rounds": t_op, "onepedal_per_run_ms": top / N * 1e3,
        "extrapolated_1e6_min": top * 100 / 60.0,
        "accuracy_subsample": {"runs": int(len(acc_idx)), "random": int(min(K, N)), "corners": int(len(corner_idx)),
                               "reference": f"onepedal with {CONVERGED}",
                               "onepedal_default_max_rel_err": float(op_err.max()),
                               "onepedal_default_runs_above_1e-3": int((op_err > REL_TOL).sum()),
                               "onepedal_default_worst_metric": peers.METRIC_KEYS[int(np.argmax(
                                   (np.abs(op_sub - ref) / np.abs(ref))[int(np.argmax(op_err))]))]},
        "numba_rk4": {"setting": fmt_rk4(rk4_s) if rk4_s else None, "equal_accuracy": rk4_s is not None,
                      "tried": rk4_tried, "timed_runs": n_rk4, "extrapolated_10k_s": peer_t.get("numba_rk4"),
                      "post_check_timed_runs": post_rk4},
        "numba_dopri": {"setting": fmt_rt(dp_s) if dp_s else None, "equal_accuracy": dp_s is not None,
                        "tried": dp_tried, "timed_runs": n_dp, "extrapolated_10k_s": peer_t.get("numba_dopri"),
                        "post_check_timed_runs": post_dp},
        "numba_rk4_single_run_step": {"setting": "2 steps/tick", "extrapolated_10k_s": t_rk4_2,
                                      "fraction_runs_above_1e-3": frac2, "timed_runs": nq},
        "scipy": sp_res,
        "fastest_peer": fastest,
        "fastest_peer_10k_s": peer_t.get(fastest),
        "speedup_vs_fastest_peer": (peer_t[fastest] / top) if fastest else None,
    }
    R["_batch_t10k"] = top

    rows.append(("section", f"(b) batch of {N:,} maneuvers, metrics only, {WORKERS} workers"))
    rows.append(("onepedal.simulate_batch", "default", f"{op_err.max():.1e}*", fmt_s(top), "1",
                 f"{top / N * 1e3:.2f} ms/run; 1e6 runs ~ {top * 100 / 60:.1f} min"))
    if rk4_s:
        rows.append(("numba RK4, prange", fmt_rk4(rk4_s), f"{rk4_tried[-1]['max_rel_err_vs_converged']:.1e}",
                     fmt_s(peer_t["numba_rk4"]), f"{peer_t['numba_rk4'] / top:.1f}",
                     f"extrapolated from {n_rk4} runs; not equal on {post_rk4['runs_not_equal']} of them"))
    else:
        rows.append(("numba RK4, prange", "none on ladder", "-", "not timed", "-", "not equal accuracy"))
    rows.append(("numba RK4, prange", "2 steps/tick (single-run step)", f"{e2.max():.1e}", fmt_s(t_rk4_2),
                 f"{t_rk4_2 / top:.1f}", f"not equal accuracy: {frac2 * 100:.1f}% of runs > 1e-3"))
    if dp_s:
        rows.append(("numba Dormand-Prince, prange", fmt_rt(dp_s),
                     f"{dp_tried[-1]['max_rel_err_vs_converged']:.1e}", fmt_s(peer_t["numba_dopri"]),
                     f"{peer_t['numba_dopri'] / top:.1f}",
                     f"extrapolated from {n_dp} runs; not equal on {post_dp['runs_not_equal']} of them"))
    if sp_res:
        rows.append((sp_res["label"], sp_res["setting"], f"{sp_res['max_rel_err_vs_converged']:.1e}",
                     fmt_s(sp_res["extrapolated_10k_s"]), f"{sp_res['extrapolated_10k_s'] / top:.0f}",
                     f"extrapolated from {sp_res['runs_checked']} runs, {WORKERS} processes"
                     + ("" if sp_res["equal_accuracy"] else "; not equal accuracy")))


# ----------------------------------------------------------------------------- the harder peers

def workload_harder_peers(R: dict, rows: list, quick: bool) -> None:
    """(h) The pair that decides: the single run from v0 = 15 m/s, where a whole-run numba RK4 converges at one
    step per tick (its equal-accuracy setting is searched from 1 up), and 4,000 paper-speed-wind runs against a
    numba prange RK4 at 2 steps per tick (the step the paper's single run from 10 m/s needs), on this machine's CPU."""
    import numba

    numba.set_num_threads(WORKERS)
    log("(h) the harder peers: single run from v0 = 15 m/s, 4,000 paper-speed-wind runs")
    V0 = 15.0
    ov = {"initial.v0": V0}
    sc = load_scenario("paper-speed", ov)
    c = compile_scenario(sc, trace=False)
    prob = peers.problem_from_compiled(c)
    ref = onepedal.simulate("paper-speed", overrides=ov, trace=False).metrics
    conv = onepedal.simulate("paper-speed", overrides={**ov, **CONVERGED}, trace=False).metrics
    peers.numba_funcs()
    peers.numba_rk4(prob, 1)  # JIT
    chosen, tried = None, []
    for ns in NSUB_LADDER:
        m = peers.numba_rk4(prob, ns)
        err = max_rel(m, ref) if m.get("status") == "ok" else math.inf
        tried.append({"setting": f"{ns} steps/tick", "max_rel_err_vs_onepedal": err,
                      "max_rel_err_vs_converged": max_rel(m, conv)})
        if err <= REL_TOL:
            chosen = ns
            break
    sim = lambda: onepedal.simulate("paper-speed", overrides=ov, trace=False)  # noqa: E731
    raw = lambda: run_compiled(c)  # noqa: E731
    nb = lambda: peers.numba_rk4(prob, chosen)  # noqa: E731
    time_calls(sim, 5)
    rounds, n = (2, 30) if quick else (3, 60)
    ts, tr, tp = [], [], []
    for _ in range(rounds):
        ts.append(median(time_calls(sim, n)))
        tr.append(median(time_calls(raw, n)))
        tp.append(median(time_calls(nb, n)) if chosen else math.nan)
    t_sim, t_raw, t_nb = median(ts), median(tr), median(tp)
    single = {"v0_mps": V0, "numba_rk4_setting": f"{chosen} steps/tick" if chosen else None, "tried": tried,
              "simulate_ms": t_sim * 1e3, "run_compiled_ms": t_raw * 1e3, "numba_rk4_ms": t_nb * 1e3,
              "speedup_simulate": t_nb / t_sim, "speedup_run_compiled": t_nb / t_raw,
              "onepedal_vs_converged_max_rel": max_rel(ref, conv)}

    # the 4,000-run batch
    N = 1000 if quick else 4000
    rng = np.random.default_rng(1)
    mass, D = rng.uniform(1200.0, 1600.0, N), rng.uniform(0.5, 1.0, N)
    name = "paper-speed-wind"
    scw = load_scenario(name, ov)
    base = peers.problem_from_compiled(compile_scenario(scw, trace=False))
    P, goff, X0 = peers.batch_params(base, mass, D, np.full(N, base.extra.get("scenario_grade_offset_rad", 0.0)),
                                     np.full(N, V0))
    REF, gi = peers.references_for_v0(scw, X0[:, 1])
    env = base.prof[3:]
    params = {"vehicle.mass": mass, "tire.D": D}
    op_run = lambda: onepedal.simulate_batch(name, params, overrides=ov, workers=WORKERS)  # noqa: E731
    nb_run = lambda: peers.numba_batch(P, REF, gi, env, goff, X0, base.n_steps, "rk4", nsub=2)  # noqa: E731
    onepedal.simulate_batch(name, {k: v[:40] for k, v in params.items()}, overrides=ov, workers=WORKERS)
    peers.numba_batch(P[:8], REF, gi[:8], env, goff[:8], X0[:8], base.n_steps, "rk4", nsub=2)  # JIT
    tb, tn = [], []
    for _ in range(1 if quick else 2):
        t = now()
        b = op_run()
        tb.append(now() - t)
        t = now()
        out = nb_run()
        tn.append(now() - t)
    opm = np.column_stack([b.metrics[k] for k in peers.METRIC_KEYS])
    e = batch_errors(out[:, :5], opm)
    e[out[:, 5] != 0] = np.inf
    t_b, t_n = min(tb), min(tn)
    batch = {"scenario": name, "n_runs": N, "workers": WORKERS, "v0_mps": V0,
             "params": {"vehicle.mass": "U(1200, 1600) kg", "tire.D": "U(0.5, 1.0)"},
             "onepedal_s": t_b, "onepedal_s_rounds": tb, "numba_rk4_2_steps_s": t_n, "numba_s_rounds": tn,
             "speedup": t_n / t_b, "numba_fraction_runs_above_1e-3": float((e > REL_TOL).mean()),
             "numba_max_rel_err_vs_onepedal": float(np.max(e))}
    R["harder_peers"] = {"cpu": R["environment"].get("cpu"), "single": single, "batch": batch}

    rows.append(("section", f"(h) the harder peers (CPU: {R['environment'].get('cpu') or 'unknown'})"))
    rows.append(("onepedal.simulate, v0 = 15 m/s", "default", f"{single['onepedal_vs_converged_max_rel']:.1e}*",
                 fmt_s(t_sim), "1", f"run_compiled {fmt_s(t_raw)}"))
    if chosen:
        rows.append(("numba RK4, whole run jitted", f"{chosen} steps/tick", f"{tried[-1]['max_rel_err_vs_onepedal']:.1e}",
                     fmt_s(t_nb), f"{t_nb / t_sim:.2f}", "the equal-accuracy step at this speed"))
    rows.append((f"onepedal.simulate_batch, {N:,} {name}", "default", "", fmt_s(t_b), "1", f"{WORKERS} workers"))
    rows.append(("numba RK4, prange", "2 steps/tick", f"{np.max(e):.1e}", fmt_s(t_n), f"{t_n / t_b:.1f}",
                 f"{batch['numba_fraction_runs_above_1e-3'] * 100:.1f}% of runs > 1e-3 from onepedal"))


# ----------------------------------------------------------------------------- scaling

def workload_length(R: dict, rows: list, quick: bool) -> None:
    log("(c) cost against maneuver length")
    res = []
    for L in (1, 10, 100):
        raw = periodic_scenario(L)
        t = now()
        c = compile_scenario(load_scenario(raw), trace=False)
        t_compile = now() - t
        n = {1: 15, 10: 5, 100: 2}[L] if quick else {1: 40, 10: 10, 100: 3}[L]
        run_compiled(c)
        ts_raw, ts_sim = [], []
        for _ in range(n):  # interleave the two
            t = now()
            r = run_compiled(c)
            ts_raw.append(now() - t)
            t = now()
            onepedal.simulate(raw, trace=False)
            ts_sim.append(now() - t)
        sim_s = 120.0 * L
        res.append({"repeat": L, "t_end_s": sim_s, "ticks": int(c.config["n_steps"]),
                    "plant_steps": float(r["metrics"][[m[0] for m in onepedal.METRICS].index("plant_steps")]),
                    "core_s": median(ts_raw), "simulate_s": median(ts_sim), "compile_s": t_compile,
                    "core_us_per_sim_s": median(ts_raw) / sim_s * 1e6,
                    "simulate_us_per_sim_s": median(ts_sim) / sim_s * 1e6})
        log(f"  x{L}: core {fmt_s(median(ts_raw))}, simulate {fmt_s(median(ts_sim))}")
    lin_core = res[-1]["core_us_per_sim_s"] / res[0]["core_us_per_sim_s"]
    lin_sim = res[-1]["simulate_us_per_sim_s"] / res[0]["simulate_us_per_sim_s"]
    R["length_scaling"] = {"scenario": "paper-speed periodic (x1, x10, x100 of 120 s)", "points": res,
                           "core_cost_ratio_x100_vs_x1_per_sim_s": lin_core,
                           "simulate_cost_ratio_x100_vs_x1_per_sim_s": lin_sim}
    rows.append(("section", "(c) cost against maneuver length (periodic paper-speed), metrics only"))
    for p in res:
        rows.append((f"x{p['repeat']} ({p['t_end_s']:.0f} s)", f"{p['ticks']:,} ticks", "",
                     f"{fmt_s(p['core_s'])} / {fmt_s(p['simulate_s'])}",
                     f"{p['core_us_per_sim_s']:.1f} / {p['simulate_us_per_sim_s']:.1f}",
                     "core / simulate; us per simulated s"))


def workload_batch_size(R: dict, rows: list, quick: bool) -> None:
    log("(d) cost against batch size")
    sizes = [100, 1000, 10_000] + ([] if quick else [100_000])
    params = batch_inputs(max(sizes))
    res = []
    for n in sizes:
        p = take(params, np.arange(n))
        if n == 10_000 and "_batch_t10k" in R:
            ts = [R["_batch_t10k"]]
        else:
            reps = {100: 7, 1000: 3}.get(n, 1)
            ts = time_calls(lambda: onepedal.simulate_batch("paper-speed", params=p, workers=WORKERS), reps)
        res.append({"n": n, "s": median(ts), "ms_per_run": median(ts) / n * 1e3})
        log(f"  N={n}: {fmt_s(median(ts))} ({median(ts) / n * 1e3:.2f} ms/run)")
    lin = res[-1]["ms_per_run"] / res[-2]["ms_per_run"]
    b = res[-1]["s"] / res[-1]["n"]
    R["batch_size_scaling"] = {"points": res, "per_run_ratio_largest_vs_previous": lin, "workers": WORKERS,
                               "compared": [res[-2]["n"], res[-1]["n"]],
                               "fixed_overhead_s_at_1000": next(r["s"] for r in res if r["n"] == 1000) - 1000 * b,
                               "note": "chunks of 256 runs: a batch below 512 runs keeps one of the 2 workers idle"}
    rows.append(("section", f"(d) cost against batch size, onepedal.simulate_batch, {WORKERS} workers"))
    for r in res:
        rows.append((f"N = {r['n']:,}", "", "", fmt_s(r["s"]), f"{r['ms_per_run']:.3f}", "ms per run"))


# ----------------------------------------------------------------------------- memory (subprocesses)

def _rss_kib() -> int:
    for line in open("/proc/self/status"):
        if line.startswith("VmRSS:"):
            return int(line.split()[1])
    return 0


def _hwm_kib() -> int:
    for line in open("/proc/self/status"):
        if line.startswith("VmHWM:"):
            return int(line.split()[1])
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss


def _reset_peak_rss() -> bool:
    """Reset the RSS high-water mark VmHWM (Linux >= 4.0). ru_maxrss is the same mark but also
    keeps the mark of exited threads (the batch's thread pool), so the reset mark is read from
    /proc/self/status."""
    try:
        with open("/proc/self/clear_refs", "w") as f:
            f.write("5")
        return True
    except OSError:
        return False


def _mem_child(kind: str, arg: int, trace: bool) -> dict:
    """Runs in a fresh interpreter. Two passes of the same run: (1) peak RSS growth over the RSS
    before the run (VmHWM after resetting the high-water mark), (2) peak of the Python
    allocations (tracemalloc; numpy buffers included, buffers that the C++ binding allocates are not)."""
    import tracemalloc

    warm = scenario_raw()
    warm["sim"]["t_end"] = 1.0
    onepedal.simulate(warm, trace=True)
    onepedal.simulate_batch("paper-speed", params={"tire.D": np.full(4, 0.5)}, workers=WORKERS,
                            overrides={"sim.t_end": 1.0})
    out = {"kind": kind, "arg": arg, "trace": trace}
    if kind == "batch":
        p = take(batch_inputs(arg), np.arange(arg))
        job = lambda: onepedal.simulate_batch("paper-speed", params=p, workers=WORKERS)  # noqa: E731
    else:
        raw = periodic_scenario(arg, trace_every=1 if trace else 0)
        if kind == "core":
            c = compile_scenario(load_scenario(raw), trace=trace)
            job = lambda: run_compiled(c)  # noqa: E731
        else:
            job = lambda: onepedal.simulate(raw, trace=trace)  # noqa: E731
    gc.collect()
    reset = _reset_peak_rss()
    rss0 = _rss_kib() if reset else _hwm_kib()
    res = job()
    peak_rss = _hwm_kib() - rss0
    maxrss = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    del res
    gc.collect()
    tracemalloc.start()
    res = job()
    _, peak = tracemalloc.get_traced_memory()
    tracemalloc.stop()
    del res
    if kind != "batch":
        c2 = compile_scenario(load_scenario(raw), trace=trace)
        out["knot_bytes"] = knot_bytes(c2)  # the run's inputs: the signals' knots (O(segments), not O(ticks))
        out["ticks"] = int(c2.config["n_steps"])
    out.update(tracemalloc_peak_bytes=int(peak), peak_rss_growth_kib=int(peak_rss), hwm_reset=reset,
               ru_maxrss_kib=int(maxrss), rss_before_kib=int(rss0))
    return out


def mem_case(kind: str, arg: int, trace: bool) -> dict:
    cmd = [sys.executable, str(Path(__file__).resolve()), "--_mem", kind, str(arg), "1" if trace else "0"]
    r = subprocess.run(cmd, capture_output=True, text=True, check=True)
    return json.loads(r.stdout.strip().splitlines()[-1])


def workload_memory(R: dict, rows: list, quick: bool) -> None:
    log("(e) memory per run (subprocesses)")
    cases = [("core", 1, False), ("core", 10, False), ("core", 100, False),
             ("simulate", 1, False), ("simulate", 10, False), ("simulate", 100, False),
             ("core", 1, True), ("simulate", 1, True), ("simulate", 10, True),
             ("batch", 1000, False), ("batch", 10_000, False)]
    res = [mem_case(*c) for c in cases]
    for r in res:
        log(f"  {r['kind']:8s} {r['arg']:>6} trace={r['trace']!s:5s}: tracemalloc peak {r['tracemalloc_peak_bytes'] / 1e6:.3f} MB,"
            f" peak RSS +{r['peak_rss_growth_kib'] / 1024:.1f} MiB")
    get = lambda k, a, t: next(r for r in res if r["kind"] == k and r["arg"] == a and r["trace"] == t)  # noqa: E731
    core1, core100 = get("core", 1, False), get("core", 100, False)
    sim1, sim100 = get("simulate", 1, False), get("simulate", 100, False)
    b1, b10 = get("batch", 1000, False), get("batch", 10_000, False)
    # the inputs are the signals' knots (16 B per knot, O(segments)); nothing is sampled per tick
    excess = lambda r: r["tracemalloc_peak_bytes"] - r.get("knot_bytes", 0)  # noqa: E731
    R["memory"] = {
        "cases": res,
        "core_run_metrics_only_peak_bytes_x1_x100": [core1["tracemalloc_peak_bytes"], core100["tracemalloc_peak_bytes"]],
        "core_run_metrics_only_peak_rss_growth_kib_x1_x100": [core1["peak_rss_growth_kib"], core100["peak_rss_growth_kib"]],
        "simulate_metrics_only_peak_bytes_per_tick": (sim100["tracemalloc_peak_bytes"] - sim1["tracemalloc_peak_bytes"])
        / (sim100["ticks"] - sim1["ticks"]),
        "simulate_trace_peak_bytes_per_tick": (get("simulate", 10, True)["tracemalloc_peak_bytes"]
                                               - get("simulate", 1, True)["tracemalloc_peak_bytes"])
        / (get("simulate", 10, True)["ticks"] - get("simulate", 1, True)["ticks"]),
        "batch_peak_bytes_per_run": (b10["tracemalloc_peak_bytes"] - b1["tracemalloc_peak_bytes"]) / 9000,
        "batch_peak_rss_bytes_per_run": (b10["peak_rss_growth_kib"] - b1["peak_rss_growth_kib"]) * 1024 / 9000,
        "simulate_metrics_only_peak_rss_bytes_per_tick": (sim100["peak_rss_growth_kib"] - sim1["peak_rss_growth_kib"])
        * 1024 / (sim100["ticks"] - sim1["ticks"]),
        "simulate_trace_peak_rss_bytes_per_tick": (get("simulate", 10, True)["peak_rss_growth_kib"]
                                                   - get("simulate", 1, True)["peak_rss_growth_kib"]) * 1024
        / (get("simulate", 10, True)["ticks"] - get("simulate", 1, True)["ticks"]),
        "simulate_metrics_only_excess_over_knots_bytes_x1_x100": [excess(sim1), excess(sim100)],
        "knot_bytes_x1_x100": [sim1["knot_bytes"], sim100["knot_bytes"]],
        "knot_bytes_per_tick": sim100["knot_bytes"] / (sim100["ticks"] + 1),
    }
    M = R["memory"]
    rows.append(("section", "(e) peak memory per run (fresh subprocess; tracemalloc peak, peak RSS growth)"))
    for r in res:
        label = {"core": "C run (run_compiled)", "simulate": "onepedal.simulate", "batch": "simulate_batch"}[r["kind"]]
        size = f"N = {r['arg']:,}" if r["kind"] == "batch" else f"x{r['arg']} ({r['ticks']:,} ticks)"
        rows.append((f"{label}, {'trace' if r['trace'] else 'metrics only'}", size, "",
                     f"{r['tracemalloc_peak_bytes'] / 1e3:,.1f} kB", f"{r['peak_rss_growth_kib']:,} KiB",
                     "tracemalloc peak / peak RSS growth"))
    rows.append(("per tick: simulate metrics only / with trace", "", "",
                 f"{M['simulate_metrics_only_peak_bytes_per_tick']:.0f} B / {M['simulate_trace_peak_bytes_per_tick']:.0f} B",
                 f"{M['simulate_metrics_only_peak_rss_bytes_per_tick']:.0f} B / {M['simulate_trace_peak_rss_bytes_per_tick']:.0f} B",
                 f"metrics only: inputs are knots ({M['knot_bytes_x1_x100'][0]:,} B at x1, "
                 f"{M['knot_bytes_x1_x100'][1]:,} B at x100)"))
    rows.append(("per run: simulate_batch (N 1,000 -> 10,000)", "", "", f"{M['batch_peak_bytes_per_run']:.0f} B",
                 f"{M['batch_peak_rss_bytes_per_run']:.0f} B", "metrics matrix, parameters"))


# ----------------------------------------------------------------------------- long runs (metrics only)

#: Lengths of the long-run workload (f): paper-speed with sim.t_end raised [s].
LONG_T_END = (120.0, 12_000.0, 100_000.0)
#: Repetitions of WLTC class 3b in the drive-cycle family (1,800 s each): 1,800 s, 12,600 s, 99,000 s
#: (100,800 s would pass the 10,000,000-tick limit of a scenario).
LONG_CYCLE_REPS = (1, 7, 55)


def write_cycle_csv(reps: int, path: Path, name: str = "wltc3b") -> float:
    """A drive cycle repeated ``reps`` times as a CSV speed profile (t_s, v_mps; one knot per row).
    Returns its duration [s]."""
    from onepedal.cycles import load_cycle

    cyc = load_cycle(name)
    t, v = np.asarray(cyc.t_s, float), np.asarray(cyc.v_mps, float)
    T = float(t[-1] - t[0])
    ts = [t] + [t[1:] + T * r for r in range(1, reps)]  # the next period starts where the last one ended
    vs = [v] + [v[1:] for _ in range(1, reps)]
    tt, vv = np.concatenate(ts), np.concatenate(vs)
    with open(path, "w") as f:
        f.write("t_s,v_mps\n")
        f.write("\n".join(f"{a:.10g},{b:.10g}" for a, b in zip(tt, vv)))
        f.write("\n")
    return T * reps


def long_scenario(family: str, arg: float, csv: str | None = None) -> dict:
    """``paper-speed``: the paper maneuver with sim.t_end = ``arg`` s (the same 8 reference knots;
    after 110 s the car cruises at 20 m/s). ``cycle``: WLTC 3b repeated ``arg`` times, given as the
    CSV speed profile ``csv`` (knots grow with the repetitions)."""
    if family == "paper-speed":
        raw = scenario_raw("paper-speed")
        raw["sim"]["t_end"] = float(arg)
    else:
        raw = scenario_raw("cycle-wltc3b")
        raw["reference"] = {"kind": "speed", "speed": {"csv": str(csv), "unit": "m/s"}}
        raw["sim"]["t_end"] = 1800.0 * int(arg)
    raw["sim"]["trace_every"] = 0
    raw["name"] = f"{family}-long-{arg:g}"
    return raw


def _long_child(family: str, arg: float, csv: str | None) -> dict:
    """Runs in a fresh interpreter: peak memory of one metrics-only ``onepedal.simulate`` of a long
    run, end to end (validate, compile, C run, Result). (1) VmHWM after resetting the high-water
    mark, over the RSS before the run; ru_maxrss before/after (cannot be reset: the imports' peak
    hides a smaller run); (2) the peak of the Python allocations (tracemalloc)."""
    import tracemalloc

    raw = long_scenario(family, arg, csv)
    warm = scenario_raw()
    warm["sim"]["t_end"] = 1.0
    onepedal.simulate(warm, trace=False)
    gc.collect()
    maxrss0 = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    reset = _reset_peak_rss()
    rss0 = _rss_kib() if reset else _hwm_kib()
    t = now()
    res = onepedal.simulate(raw, trace=False)
    wall = now() - t
    peak_rss = _hwm_kib() - rss0
    maxrss1 = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    status = res.status
    del res
    gc.collect()
    tracemalloc.start()
    res = onepedal.simulate(raw, trace=False)
    _, peak = tracemalloc.get_traced_memory()
    tracemalloc.stop()
    del res
    c = compile_scenario(load_scenario(raw), trace=False)
    return {"family": family, "arg": arg, "status": status, "ticks": int(c.config["n_steps"]),
            "knot_bytes": knot_bytes(c), "knots": int(sum(len(c.profiles[f"{k}_s"]) for k in KNOT_SIGNALS)),
            "peak_rss_growth_kib": int(peak_rss), "hwm_reset": reset, "rss_before_kib": int(rss0),
            "ru_maxrss_before_kib": int(maxrss0), "ru_maxrss_after_kib": int(maxrss1),
            "ru_maxrss_growth_kib": int(maxrss1 - maxrss0), "tracemalloc_peak_bytes": int(peak),
            "first_call_wall_s": wall}


def long_mem_case(family: str, arg: float, csv: str | None) -> dict:
    cmd = [sys.executable, str(Path(__file__).resolve()), "--_long", family, repr(float(arg)), str(csv or "-")]
    r = subprocess.run(cmd, capture_output=True, text=True, check=True)
    return json.loads(r.stdout.strip().splitlines()[-1])


def _single_vs_core(quick: bool, exe: Path | None, tmp: Path) -> dict:
    """onepedal.simulate("paper-speed", trace=False) end to end against the C core on the same inputs
    in the same process (run_compiled: one _core.run call on the precompiled scenario), interleaved;
    bench_core (the C core alone, another process) on the same knots."""
    sc = load_scenario("paper-speed")
    c = compile_scenario(sc, trace=False)
    sim = lambda: onepedal.simulate("paper-speed", trace=False)  # noqa: E731
    raw = lambda: run_compiled(c)  # noqa: E731
    time_calls(sim, 10)
    time_calls(raw, 10)
    rounds, n = (1, 30) if quick else (3, 60)
    ts, tc = [], []
    for _ in range(rounds):
        for _ in range(n):  # interleave call by call
            t = now()
            sim()
            ts.append(now() - t)
            t = now()
            raw()
            tc.append(now() - t)
    out = {"simulate_ms": median(ts) * 1e3, "run_compiled_ms": median(tc) * 1e3, "calls_each": len(ts),
           "load_scenario_ms": median(time_calls(lambda: load_scenario("paper-speed"), n)) * 1e3,
           "compile_scenario_ms": median(time_calls(lambda: compile_scenario(sc, trace=False), n)) * 1e3}
    out["python_side_ms"] = out["simulate_ms"] - out["run_compiled_ms"]
    out["simulate_over_core"] = out["simulate_ms"] / out["run_compiled_ms"]
    if exe:
        pb = tmp / "paper_speed_knots_f.bin"
        write_profiles_bin(c, pb)
        bc = bench_core_run(exe, pb, 200 if quick else 400)
        ref = sim().metrics
        out["bench_core_median_ms"] = bc["median_ms"]
        out["bench_core_metrics_max_rel_vs_simulate"] = max(
            abs(bc["metrics"][k] - ref[k]) / max(abs(ref[k]), 1e-300) for k in ref if k in bc["metrics"])
    return out


def workload_long(R: dict, rows: list, quick: bool, tmp: Path) -> None:
    log("(f) long runs, metrics only: onepedal.simulate at 120 s .. 100,000 s")
    try:
        exe = bench_core_build(tmp)
    except subprocess.CalledProcessError:
        exe = None
    sv = _single_vs_core(quick, exe, tmp)
    log(f"  paper-speed: simulate {sv['simulate_ms']:.2f} ms, run_compiled {sv['run_compiled_ms']:.2f} ms"
        + (f", bench_core {sv['bench_core_median_ms']:.2f} ms" if exe else ""))
    cases = [("paper-speed", L, None) for L in LONG_T_END]
    for reps in LONG_CYCLE_REPS:
        path = tmp / f"wltc3b_x{reps}.csv"
        write_cycle_csv(reps, path)
        cases.append(("cycle", reps, str(path)))
    pts = []
    for fam, arg, csv in cases:
        raw = long_scenario(fam, arg, csv)
        sim_s = float(raw["sim"]["t_end"])
        c = compile_scenario(load_scenario(raw), trace=False)
        n = max(3, min(20 if quick else 40, int((1.5 if quick else 4.0) / (sim_s * 25e-6))))  # ~25 us per sim s
        onepedal.simulate(raw, trace=False)  # warm: page faults of the first big run, the CSV in the page cache
        ts, tc = [], []
        res = None
        for _ in range(n):
            t = now()
            res = onepedal.simulate(raw, trace=False)
            ts.append(now() - t)
            t = now()
            run_compiled(c)
            tc.append(now() - t)
        mem = long_mem_case(fam, arg, csv)
        p = {"family": fam, "t_end_s": sim_s, "ticks": int(c.config["n_steps"]), "reps": n,
             "status": res.status, "plant_steps": res.metrics["plant_steps"],
             "simulate_s": median(ts), "core_s": median(tc),
             "simulate_us_per_sim_s": median(ts) / sim_s * 1e6, "core_us_per_sim_s": median(tc) / sim_s * 1e6,
             "knots": mem["knots"], "knot_bytes": mem["knot_bytes"], "memory": mem}
        if fam == "cycle":
            p["cycle_repeats"] = int(arg)
        pts.append(p)
        log(f"  {fam:11s} {sim_s:>9,.0f} s: simulate {fmt_s(p['simulate_s'])} ({p['simulate_us_per_sim_s']:.1f} us/sim s),"
            f" core {fmt_s(p['core_s'])}; peak RSS +{mem['peak_rss_growth_kib']:,} KiB, tracemalloc"
            f" {mem['tracemalloc_peak_bytes'] / 1e3:,.1f} kB, knots {mem['knots']:,}")

    def fam_ratio(fam, key):
        f = [p for p in pts if p["family"] == fam]
        return {f"{f[i]['t_end_s']:.0f}_vs_{f[0]['t_end_s']:.0f}": f[i][key] / f[0][key] for i in range(1, len(f))}

    R["long_runs"] = {
        "what": "onepedal.simulate(scenario, trace=False) end to end, metrics only; core = run_compiled on the "
                "precompiled scenario, same process, interleaved; memory in a fresh subprocess per case",
        "families": {"paper-speed": "built-in paper-speed with sim.t_end raised (8 reference knots; cruise at "
                                    "20 m/s after 110 s)",
                     "cycle": "WLTC class 3b repeated 1/7/55 times as a CSV speed profile (knots grow with length)"},
        "paper_speed_simulate_vs_core": sv,
        "points": pts,
        "simulate_cost_per_sim_s_ratio": {f: fam_ratio(f, "simulate_us_per_sim_s") for f in ("paper-speed", "cycle")},
        "core_cost_per_sim_s_ratio": {f: fam_ratio(f, "core_us_per_sim_s") for f in ("paper-speed", "cycle")},
    }
    rows.append(("section", "(f) long runs, metrics only: onepedal.simulate end to end (peak memory: fresh process)"))
    rows.append(("paper-speed 120 s: simulate / run_compiled", "same process, interleaved", "",
                 f"{sv['simulate_ms']:.2f} ms / {sv['run_compiled_ms']:.2f} ms", f"{sv['simulate_over_core']:.2f}",
                 f"Python side {sv['python_side_ms']:.2f} ms"
                 + (f"; bench_core {sv['bench_core_median_ms']:.2f} ms" if exe else "")))
    for p in pts:
        m = p["memory"]
        label = (f"paper-speed, t_end {p['t_end_s']:,.0f} s" if p["family"] == "paper-speed"
                 else f"WLTC 3b x{p['cycle_repeats']} CSV ({p['t_end_s']:,.0f} s)")
        rows.append((label, f"{p['ticks']:,} ticks, {p['knots']:,} knots", "",
                     f"{fmt_s(p['simulate_s'])} / {fmt_s(p['core_s'])}",
                     f"{p['simulate_us_per_sim_s']:.1f} / {p['core_us_per_sim_s']:.1f}",
                     f"us/sim s simulate / core; peak RSS +{m['peak_rss_growth_kib']:,} KiB, "
                     f"tracemalloc {m['tracemalloc_peak_bytes'] / 1e3:,.1f} kB"))


# ----------------------------------------------------------------------------- targets and output

def evaluate_targets(R: dict) -> list[dict]:
    T = []
    s = R.get("single_run")
    if s:
        sim_ms = s["median_s"]["onepedal.simulate"] * 1e3
        core_ms = s["c_core"]["median_ms"]
        T.append({"target": "one 120 s paper maneuver, metrics only, onepedal.simulate (one core)",
                  "measured": f"{sim_ms:.2f} ms", "goal": "<= 3 ms", "pass": sim_ms <= TARGETS["single_run_ms"]})
        if core_ms:
            T.append({"target": "same, C core alone (bench_core.c, gcc -O2)", "measured": f"{core_ms:.2f} ms",
                      "goal": "<= 3 ms", "pass": core_ms <= TARGETS["single_run_ms"]})
        sp = s["speedup_vs_fastest_peer"]
        T.append({"target": f"single run vs fastest equal-accuracy peer ({s['fastest_peer']})",
                  "measured": f"{sp:.2f}x" if sp else "-", "goal": ">= 3x faster", "pass": bool(sp and sp >= 3.0)})
    b = R.get("batch")
    if b:
        T.append({"target": "10,000 maneuvers, metrics only, 2 cores", "measured": f"{b['onepedal_s']:.1f} s",
                  "goal": "<= 3 s", "pass": b["onepedal_s"] <= TARGETS["batch_10k_s"]})
        T.append({"target": "1e6 maneuvers (extrapolated x100)", "measured": f"{b['extrapolated_1e6_min']:.1f} min",
                  "goal": "< 30 min", "pass": b["extrapolated_1e6_min"] < TARGETS["batch_1e6_min"]})
        sp = b["speedup_vs_fastest_peer"]
        T.append({"target": f"batch vs fastest equal-accuracy peer ({b['fastest_peer']})",
                  "measured": f"{sp:.2f}x" if sp else "-", "goal": ">= 3x faster", "pass": bool(sp and sp >= 3.0)})
    H = R.get("harder_peers")
    if H:
        s1, b1 = H["single"], H["batch"]
        T.append({"target": f"single run from v0 = 15 m/s vs numba RK4 at its equal-accuracy step "
                            f"({s1['numba_rk4_setting']})", "measured": f"{s1['speedup_simulate']:.2f}x",
                  "goal": ">= 3x faster", "pass": s1["speedup_simulate"] >= 3.0})
        T.append({"target": f"{b1['n_runs']:,} paper-speed-wind runs vs numba prange RK4 at 2 steps/tick",
                  "measured": f"{b1['speedup']:.2f}x", "goal": ">= 10x faster", "pass": b1["speedup"] >= 10.0})
    L = R.get("length_scaling")
    if L:
        r = L["core_cost_ratio_x100_vs_x1_per_sim_s"]
        r2 = L["simulate_cost_ratio_x100_vs_x1_per_sim_s"]
        T.append({"target": "cost linear in maneuver length (C run, per simulated s, x100 / x1)", "measured": f"{r:.2f}",
                  "goal": "0.8 .. 1.25", "pass": 0.8 <= r <= 1.25})
        # end to end a fixed per-call cost (validate, compile the knots, Result: ~1 ms) is spread over the
        # length, so the cost per simulated s may fall; linear means it does not grow
        T.append({"target": "same, onepedal.simulate end to end (fixed per-call cost included)", "measured": f"{r2:.2f}",
                  "goal": "<= 1.25", "pass": r2 <= 1.25})
    S = R.get("batch_size_scaling")
    if S:
        r = S["per_run_ratio_largest_vs_previous"]
        T.append({"target": f"cost linear in batch size (per run, N = {S['compared'][1]:,} / N = {S['compared'][0]:,})",
                  "measured": f"{r:.2f}", "goal": "0.8 .. 1.25", "pass": 0.8 <= r <= 1.25})
    M = R.get("memory")
    if M:
        a, c = M["core_run_metrics_only_peak_bytes_x1_x100"]
        ra, rc = M["core_run_metrics_only_peak_rss_growth_kib_x1_x100"]
        T.append({"target": "memory constant per run without trace (C run, x1 -> x100 length)",
                  "measured": f"{a / 1e3:.1f} kB -> {c / 1e3:.1f} kB; peak RSS +{ra} -> +{rc} KiB", "goal": "constant",
                  "pass": (c - a) < 64e3 and (rc - ra) < 1024})
        bpt = M["simulate_metrics_only_peak_bytes_per_tick"]
        kb = M.get("knot_bytes_x1_x100", [0, 0])
        T.append({"target": "same, onepedal.simulate end to end",
                  "measured": f"{bpt:.2f} B/tick (knots {kb[0]:,} B at x1, {kb[1]:,} B at x100)", "goal": "constant",
                  "pass": abs(bpt) < 1.0})
        T.append({"target": "batch memory per run, metrics only", "measured": f"{M['batch_peak_bytes_per_run']:.0f} B/run",
                  "goal": "constant per run", "pass": M["batch_peak_bytes_per_run"] < 4096})
    Lr = R.get("long_runs")
    if Lr:
        ps = [p for p in Lr["points"] if p["family"] == "paper-speed"]
        a, b = ps[0], ps[1]
        r = b["simulate_us_per_sim_s"] / a["simulate_us_per_sim_s"]
        # beyond 120 s the car cruises (cheaper ticks than the maneuver): the claim is no growth with length
        T.append({"target": f"long run: simulate cost per simulated s, {b['t_end_s']:,.0f} s / {a['t_end_s']:,.0f} s "
                            "(paper-speed, t_end raised, metrics only)",
                  "measured": f"{r:.2f}", "goal": "<= 1.25", "pass": r <= 1.25})
        cy = [p for p in Lr["points"] if p["family"] == "cycle"]
        if len(cy) >= 2:
            rc = cy[1]["simulate_us_per_sim_s"] / cy[0]["simulate_us_per_sim_s"]
            T.append({"target": f"same, WLTC 3b x{cy[1]['cycle_repeats']} / x{cy[0]['cycle_repeats']} "
                                "(same content per period, CSV speed knots)",
                      "measured": f"{rc:.2f}", "goal": "0.8 .. 1.25", "pass": 0.8 <= rc <= 1.25})
        z = ps[-1]
        g0, g1 = a["memory"]["peak_rss_growth_kib"], z["memory"]["peak_rss_growth_kib"]
        T.append({"target": f"long run: simulate peak memory, {a['t_end_s']:,.0f} s -> {z['t_end_s']:,.0f} s (metrics only)",
                  "measured": f"peak RSS +{g0} -> +{g1} KiB; tracemalloc {a['memory']['tracemalloc_peak_bytes'] / 1e3:.1f}"
                              f" -> {z['memory']['tracemalloc_peak_bytes'] / 1e3:.1f} kB",
                  "goal": "constant", "pass": (g1 - g0) < 1024
                  and z["memory"]["tracemalloc_peak_bytes"] - a["memory"]["tracemalloc_peak_bytes"] < 64e3})
    return T


def print_table(rows: list, targets: list[dict], elapsed: float, quick: bool, cpu: str = "") -> None:
    from rich.console import Console
    from rich.table import Table

    t = Table(title=f"onepedal benchmarks ({'quick' if quick else 'full'}, {elapsed / 60:.1f} min, "
                    f"{os.cpu_count()} cores of {cpu or 'an unnamed CPU'})", show_lines=False)
    for col, kw in (("workload / implementation", {}), ("setting", {}), ("max rel err", {"justify": "right"}),
                    ("time (median)", {"justify": "right"}), ("time / onepedal", {"justify": "right"}),
                    ("note", {})):
        t.add_column(col, **kw)
    first = True
    for r in rows:
        if r[0] == "section":
            if not first:
                t.add_section()
            t.add_row(f"[bold]{r[1]}[/bold]", "", "", "", "", "")
            first = False
        else:
            t.add_row(*[str(x) for x in r])
    t.add_section()
    t.add_row("[bold]targets[/bold]", "", "", "measured", "goal", "")
    for g in targets:
        t.add_row(g["target"], "", "", g["measured"], g["goal"], "[green]PASS[/green]" if g["pass"] else "[red]FAIL[/red]")
    Console(width=220).print(t)
    print("* onepedal's own error against its converged solution (16 substeps, tol 1e-8). Peers: single run against "
          "onepedal's metrics; batch against the converged solution (equal accuracy: <= max(1e-3, onepedal's own error)).")


def environment() -> dict:
    import casadi
    import numba
    import scipy

    cpu = machine.cpu_name()
    gcc = subprocess.run(["gcc", "--version"], capture_output=True, text=True).stdout.splitlines()[0] if shutil.which("gcc") else None
    try:
        head = subprocess.run(["git", "-C", str(ROOT), "rev-parse", "--short", "HEAD"], capture_output=True,
                              text=True).stdout.strip()
        dirty = subprocess.run(["git", "-C", str(ROOT), "status", "--porcelain", "--", "core", "src"],
                               capture_output=True, text=True).stdout.strip()
    except OSError:  # pragma: no cover
        head, dirty = "", ""
    return {"git_head": head, "core_or_src_modified": bool(dirty), "loadavg_at_start": list(os.getloadavg()), "cpu": cpu, "cores": os.cpu_count(), "python": platform.python_version(), "numpy": np.__version__,
            "scipy": scipy.__version__, "numba": numba.__version__, "casadi": casadi.__version__,
            "onepedal": onepedal.__version__, "gcc": gcc, "platform": platform.platform()}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--quick", action="store_true", help="short smoke version (about 2-3 min on 2 cores)")
    ap.add_argument("--out", default=str(HERE / "results.json"), help="results JSON (default benchmarks/results.json)")
    ap.add_argument("--only", default="abcdefh", help="workloads to run, e.g. 'a' or 'cf' (default all)")
    ap.add_argument("--_mem", nargs=3, help=argparse.SUPPRESS)
    ap.add_argument("--_long", nargs=3, help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args._mem:
        print(json.dumps(_mem_child(args._mem[0], int(args._mem[1]), args._mem[2] == "1")))
        return 0
    if args._long:
        fam, arg, csv = args._long
        print(json.dumps(_long_child(fam, float(arg), None if csv == "-" else csv)))
        return 0
    t0 = now()
    R: dict = {"mode": "quick" if args.quick else "full", "environment": environment(), "rel_tol": REL_TOL,
               "date": time.strftime("%Y-%m-%d %H:%M:%S")}
    rows: list = []
    with tempfile.TemporaryDirectory(prefix="onepedal-bench-") as tmpd:
        tmp = Path(tmpd)
        load = R["loadavg_per_workload"] = {}  # 1/5/15-min load averages at the start of each (2 cores: other
        # processes on the machine show here, and in the timings)
        if "a" in args.only or "b" in args.only:
            load["a"] = list(os.getloadavg())
            workload_single(R, rows, args.quick, tmp)
            if True:
                try:
                    R["callgrind"] = callgrind_profile(tmp, R["_prof_bin"])
                except Exception as exc:  # pragma: no cover
                    R["callgrind"] = {"error": str(exc)}
        if "b" in args.only:
            load["b"] = list(os.getloadavg())
            workload_batch(R, rows, args.quick)
        if "c" in args.only:
            load["c"] = list(os.getloadavg())
            workload_length(R, rows, args.quick)
        if "d" in args.only:
            load["d"] = list(os.getloadavg())
            workload_batch_size(R, rows, args.quick)
        if "e" in args.only:
            load["e"] = list(os.getloadavg())
            workload_memory(R, rows, args.quick)
        if "f" in args.only:
            load["f"] = list(os.getloadavg())
            workload_long(R, rows, args.quick, tmp)
        if "h" in args.only:
            load["h"] = list(os.getloadavg())
            workload_harder_peers(R, rows, args.quick)
    targets = evaluate_targets(R)
    elapsed = now() - t0
    R["targets"] = targets
    R["elapsed_s"] = elapsed
    R["loadavg_at_end"] = list(os.getloadavg())
    out = {k: v for k, v in R.items() if not k.startswith("_")}
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    Path(args.out).write_text(json.dumps(out, indent=2, default=float) + "\n")
    print_table(rows, targets, elapsed, args.quick, R["environment"].get("cpu", ""))
    print(f"results: {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
