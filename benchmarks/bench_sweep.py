"""Benchmark of `onepedal sweep` (robustness studies at scale). Writes benchmarks/results_sweep.json.

Measures, on this machine, with the same runs everywhere (paper-speed, 4 varied keys, Monte Carlo):
1. the sweep against simulate_batch on the same N runs (the machinery's overhead), both on all cores;
2. Dask with 2 local worker processes against the local pool;
3. a study SIGKILLed at about 50 % and resumed: total time against an uninterrupted one, rows equal;
4. scaling from 1 to 2 workers (a smaller N), the per-chunk overhead of the pool and of Dask, and from
   them an estimate of a 1e6-run study here and on a 64-core cluster.

usage: python benchmarks/bench_sweep.py [N] [N_SCALING]     (default 100000 and 20000)
       python benchmarks/bench_sweep.py --resume-only [N]  (part 3 again, into the results)
       python benchmarks/bench_sweep.py --scaling-only [N_SCALING]  (part 4 again)
"""
from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from machine import machine  # benchmarks/machine.py (the script's folder is on the path)

import numpy as np

HERE = Path(__file__).resolve().parent


def spec(n: int, chunk: int | None = None) -> dict:
    s = {"name": "bench", "scenarios": ["paper-speed"], "controllers": ["fcts"], "sampler": "mc", "n": n, "seed": 3,
         "params": {"vehicle.mass": {"dist": "uniform", "lo": 1200.0, "hi": 1800.0},
                    "tire.D": {"dist": "uniform", "lo": 0.5, "hi": 1.0},
                    "road.grade_offset": {"dist": "uniform", "lo": -3.0, "hi": 3.0},
                    "powertrain.omega_n": {"dist": "uniform", "lo": 15.0, "hi": 30.0}}}
    if chunk:
        s["chunk"] = chunk
    return s


def scaling(n_scale: int, thr2: float, tmp: Path) -> tuple[dict, dict]:
    """Scaling from 1 to 2 workers, the per-chunk overhead of the pool and of Dask, the 1e6-run estimate
    (thr2: runs per second of the N-run sweep on all cores)."""
    from onepedal.sweep import sweep

    sc: dict = {}
    for w in (1, 2):
        t0 = time.perf_counter()
        rs = sweep(spec(n_scale), tmp / f"scale{w}", workers=w, progress=False)
        sc[str(w)] = {"wall_s": time.perf_counter() - t0, "compute_s": float(np.sum(rs.chunk_seconds)),
                      "chunks": rs.n_chunks}
    sc["speedup_1_to_2"] = sc["1"]["wall_s"] / sc["2"]["wall_s"]
    per_run = sc["1"]["compute_s"] / n_scale
    small = 64
    for backend in ("pool", "dask"):
        try:
            kw = {"dask": "local"} if backend == "dask" else {}
            rs = sweep(spec(n_scale // 4, chunk=small), tmp / f"small_{backend}", workers=2, progress=False, **kw)
            busy = float(np.sum(rs.chunk_seconds))
            # the workers' time not spent in a chunk's runs, from the first chunk handed out to the last
            # written: task transfer, (de)serialisation, scheduling, the driver's Parquet writes; the first
            # chunk on each worker also pays its process's imports
            sc[f"overhead_per_chunk_{backend}_ms"] = 1e3 * max(0.0, rs.exec_s * 2 - busy) / rs.n_chunks
            sc[f"overhead_share_{backend}_at_{small}_runs"] = max(0.0, rs.exec_s * 2 - busy) / (rs.exec_s * 2)
        except ImportError:
            pass
    sc["seconds_per_run_one_core"] = per_run
    ovh = sc.get("overhead_per_chunk_dask_ms", 0.0) / 1e3
    chunk = 2048
    eff = sc["speedup_1_to_2"] / 2  # parallel efficiency per worker measured from 1 to 2 here
    est = {"here_s": 1e6 / thr2, "cluster_64_cores_s": (1e6 * per_run + (1e6 / chunk) * ovh) / (64 * eff),
           "efficiency_per_worker": eff,
           "assumes": "here: the measured throughput of the N-run sweep; 64 cores: the measured seconds per run "
                      "on one core, 2048-run chunks, the measured Dask overhead per chunk, and the per-worker "
                      "efficiency measured from 1 to 2 workers held at 64 (the cores of one node share memory "
                      "bandwidth as these two do; across nodes they do not, so this is pessimistic), the driver "
                      "writing 490 parts of ~0.7 MB meanwhile"}
    return sc, est


def resume_after_kill(n: int, cores: int, tmp: Path, tab=None) -> dict:
    """A study SIGKILLed at about 50 % and resumed, against an uninterrupted run measured just before it
    (the VM's throughput drifts over minutes: the baseline must be adjacent)."""
    import tomli_w

    from onepedal.sweep import load_sweep, plan, sweep

    p = plan(spec(n), workers=cores)
    sp = tmp / "spec.toml"
    sp.write_text(tomli_w.dumps(spec(n)))
    base = tmp / "adjacent"
    shutil.rmtree(base, ignore_errors=True)
    t0 = time.perf_counter()
    sweep(spec(n), base, workers=cores, progress=False)
    t_whole = time.perf_counter() - t0
    ref = load_sweep(base) if tab is None else tab
    kd = tmp / "killed"
    shutil.rmtree(kd, ignore_errors=True)
    t0 = time.perf_counter()
    proc = subprocess.Popen([sys.executable, "-m", "onepedal.cli", "sweep", str(sp), "--out", str(kd),
                             "--workers", str(cores), "--quiet"])
    half = len(p.chunks) // 2
    while proc.poll() is None:
        if (kd / "runs").is_dir() and len(list((kd / "runs").glob("part-*.parquet"))) >= half:
            break
        time.sleep(0.05)
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait()
    t_first = time.perf_counter() - t0
    done_at_kill = len(list((kd / "runs").glob("part-*.parquet")))
    t0 = time.perf_counter()
    rr = sweep(sp, kd, workers=cores, resume=True, progress=False)
    t_resume = time.perf_counter() - t0
    return {"chunks": len(p.chunks), "chunk": p.chunk, "done_at_kill": done_at_kill, "first_s": t_first,
            "resume_s": t_resume, "total_s": t_first + t_resume, "uninterrupted_s": t_whole,
            "ratio": (t_first + t_resume) / t_whole, "rows_equal": bool(load_sweep(kd).equals(ref)),
            "redone_chunks": rr.chunks_done_now,
            "note": "the uninterrupted run was measured just before; the kill loses the chunks in flight "
                    "(at most one per worker) and the restart pays the imports and the plan again"}


def main() -> int:
    import tomli_w

    from onepedal.batch import simulate_batch
    from onepedal.sweep import load_sweep, plan, sweep

    if len(sys.argv) > 1 and sys.argv[1] == "--scaling-only":  # re-measure part 4 into the results
        path = HERE / "results_sweep.json"
        data = json.loads(path.read_text())
        n_scale = int(sys.argv[2]) if len(sys.argv) > 2 else 20_000
        tmp = Path(tempfile.mkdtemp(prefix="bench_sweep_"))
        try:
            data["scaling"], data["estimate_1e6"] = scaling(n_scale, data["n"] / data["batch_vs_sweep"]["sweep_s"], tmp)
        finally:
            shutil.rmtree(tmp, ignore_errors=True)
        path.write_text(json.dumps(data, indent=2) + "\n")
        print(json.dumps(data["scaling"]), json.dumps(data["estimate_1e6"]))
        return 0
    if len(sys.argv) > 1 and sys.argv[1] == "--resume-only":  # re-measure part 3 into the results
        n = int(sys.argv[2]) if len(sys.argv) > 2 else 100_000
        tmp = Path(tempfile.mkdtemp(prefix="bench_sweep_"))
        try:
            res = resume_after_kill(n, os.cpu_count() or 1, tmp)
        finally:
            shutil.rmtree(tmp, ignore_errors=True)
        path = HERE / "results_sweep.json"
        data = json.loads(path.read_text()) if path.is_file() else {}
        data.setdefault("resume_after_sigkill_earlier", data.get("resume_after_sigkill"))
        data["resume_after_sigkill"] = res
        path.write_text(json.dumps(data, indent=2) + "\n")
        print(json.dumps(res))
        return 0
    n = int(sys.argv[1]) if len(sys.argv) > 1 else 100_000
    n_scale = int(sys.argv[2]) if len(sys.argv) > 2 else 20_000
    cores = os.cpu_count() or 1
    out: dict = {"machine": {**machine(), "cores": cores}, "n": n}  # the CPU beside every figure
    tmp = Path(tempfile.mkdtemp(prefix="bench_sweep_"))
    try:
        p = plan(spec(n), workers=cores)
        # 1. simulate_batch on the same rows (threads, all cores) and the sweep (process pool, all cores),
        # alternated twice: this VM's throughput drifts by about 10 % over minutes, so one of each would
        # measure the drift as much as the machinery
        t_b, t_s = [], []
        r = None
        for rep in range(2):
            t0 = time.perf_counter()
            b = simulate_batch("paper-speed", p.rows, controller="fcts", workers=cores)
            t_b.append(time.perf_counter() - t0)
            shutil.rmtree(tmp / "pool", ignore_errors=True)
            t0 = time.perf_counter()
            r = sweep(spec(n), tmp / "pool", workers=cores, progress=False)
            t_s.append(time.perf_counter() - t0)
            print(f"batch {t_b[-1]:.1f} s, sweep {t_s[-1]:.1f} s", flush=True)
        t_batch, t_pool = min(t_b), min(t_s)
        tab = load_sweep(tmp / "pool")
        same = bool(np.array_equal(tab.column("tracking_error_integral").to_numpy(), b.metrics["tracking_error_integral"]))
        out["batch_vs_sweep"] = {"simulate_batch_s": t_batch, "sweep_s": t_pool, "ratio": t_pool / t_batch,
                                 "simulate_batch_runs_s": t_b, "sweep_runs_s": t_s,
                                 "ratio_of_means": float(np.mean(t_s) / np.mean(t_b)),
                                 "chunk": p.chunk, "chunks": len(p.chunks), "same_metrics": same,
                                 "runs_per_s": n / t_pool, "chunk_compute_s": float(np.sum(r.chunk_seconds)),
                                 "sweep_exec_s": r.exec_s}
        print(json.dumps(out["batch_vs_sweep"]), flush=True)
        # 2. Dask, 2 local worker processes, against the local pool with 2 workers
        try:
            import dask.distributed  # noqa: F401

            t0 = time.perf_counter()
            rd = sweep(spec(n), tmp / "dask", workers=2, dask="local", progress=False)
            t_dask = time.perf_counter() - t0
            eq = load_sweep(tmp / "dask").equals(tab) if cores == 2 else None
            out["dask_vs_pool"] = {"dask_s": t_dask, "pool_s": t_pool, "ratio": t_dask / t_pool, "rows_equal": eq,
                                   "chunk_compute_s": float(np.sum(rd.chunk_seconds)),
                                   "note": "includes the LocalCluster's start and stop"}
            print(json.dumps(out["dask_vs_pool"]), flush=True)
        except ImportError:
            out["dask_vs_pool"] = "dask not installed"
        # 3. SIGKILL at about 50 %, then resume
        out["resume_after_sigkill"] = resume_after_kill(n, cores, tmp, tab)
        print(json.dumps(out["resume_after_sigkill"]), flush=True)
        # 4. scaling 1 -> 2 workers, overheads, the 1e6 estimate
        out["scaling"], out["estimate_1e6"] = scaling(n_scale, n / out["batch_vs_sweep"]["sweep_s"], tmp)
        print(json.dumps(out["scaling"]), json.dumps(out["estimate_1e6"]), flush=True)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    (HERE / "results_sweep.json").write_text(json.dumps(out, indent=2) + "\n")
    print(f"wrote {HERE / 'results_sweep.json'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
