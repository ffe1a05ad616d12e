"""Scale on paper: a synthetic campaign of tiny runs on a real Dask scheduler on loopback.

For each ``--runs`` size, a fresh ``dask scheduler`` and ``dask worker --nworkers
--workers --nthreads 1`` (subprocesses on 127.0.0.1) and a fresh store; then
``fddflight campaign run SCENARIO --scheduler tcp://127.0.0.1:PORT`` (the real CLI, a
subprocess: the parent measured is the one a user runs) flies the fake plant
(``FDDFLIGHT_FAKE_PLANT``) over ``--rows`` rows per run (``sim.duration_s = rows * dt``).
Every ``--period`` s a sampler notes the parent's, the scheduler's and the workers'
RSS and CPU time and the number of records on disk. After the campaign it measures
the store (files and bytes, apparent and allocated, per sub-folder) and times, in
this process, what grows with the number of runs: the expansion (``iter_runs`` +
``check_unique``), the resume scan (``Store.verify``: every record parsed and every
trace hashed), ``consolidate`` (runs.parquet) and ``Store.status``; then ``fddflight
campaign status`` and a resumed ``fddflight campaign run`` (nothing left to do) as
subprocesses.

Run set per size: LHS points x (2 maneuvers x 2 disturbances + 1 jam), 5 runs per
point. Prints a table per size and fits of each figure against the size (linear and
n log n), and writes everything as JSON (``--json``).

    python benchmarks/bench_scale.py --runs 1000,3000,10000        # a few minutes
    python benchmarks/bench_scale.py --runs 100000 --json big.json  # by hand, once
    python benchmarks/bench_scale.py --fit a.json b.json           # fits over files
"""

from __future__ import annotations

import argparse
import json
import math
import os
import shutil
import socket
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path
from typing import Any

import psutil

BIN = Path(sys.executable).parent
DT = 1.0 / 120.0
MB = 1024 * 1024


def scenario_data(n_runs: int, rows: int) -> dict[str, Any]:
    """A campaign of about ``n_runs`` runs (5 per LHS point) of ``rows`` rows each."""
    duration = rows * DT
    start = duration / 2
    return {
        "name": "scale",
        "seed": 7,
        "aircraft": "fdd737",
        "reference": {"altitude_ft": 17750, "cas_kt": 275, "mass_t": 62, "cg_mac": 25},
        "envelope": {
            "altitude_ft": [15000, 20500],
            "cas_kt": [260, 290],
            "mass_t": [42, 82],
            "cg_mac": [20, 30],
        },
        "sampling": {"plan": "lhs", "n": max(1, n_runs // 5)},
        "sim": {"duration_s": duration, "dt_s": DT},
        "maneuvers": [
            {"id": "level", "kind": "level"},
            {"id": "turn", "kind": "turn", "bank_deg": 30, "direction": "left", "start_s": start},
        ],
        "disturbances": [{"id": "calm"}, {"id": "noisy", "sensor_noise_deg": 0.02}],
        "faults": [
            {
                "id": "jam",
                "kind": "jam",
                "onset_s": start,
                "maneuver": "turn",
                "disturbances": ["calm"],
            }
        ],
        "fdd": {
            "residual": {"kind": "actuator_first_order", "a_1ps": 10},
            "evaluation": {"alpha": 1, "beta": 0.5, "gamma_1ps": 0.1},
            "threshold": 0.05,
        },
        "requirements": {"t_d_s": start / 2, "detection_time_s": start / 2},
        "stages": ["simulate"],
    }


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def _tree(proc: psutil.Process) -> list[psutil.Process]:
    try:
        return [proc, *proc.children(recursive=True)]
    except psutil.NoSuchProcess:
        return []


def _usage(procs: list[psutil.Process]) -> tuple[int, float]:
    """(RSS bytes, CPU seconds user+system) summed over ``procs`` still alive."""
    rss, cpu = 0, 0.0
    for p in procs:
        try:
            with p.oneshot():
                rss += p.memory_info().rss
                t = p.cpu_times()
                cpu += t.user + t.system
        except psutil.NoSuchProcess:
            pass
    return rss, cpu


class Cluster:
    """A ``dask scheduler`` and ``dask worker`` on loopback, started and stopped here."""

    def __init__(self, workers: int, log_dir: Path):
        self.port = free_port()
        self.address = f"tcp://127.0.0.1:{self.port}"
        self.workers = workers
        self.log_dir = log_dir
        self.procs: list[subprocess.Popen[bytes]] = []
        self.logs: list[Any] = []

    def _spawn(self, args: list[str], log: str) -> subprocess.Popen[bytes]:
        out = open(self.log_dir / log, "wb")  # noqa: SIM115 - closed in stop()
        self.logs.append(out)
        p = subprocess.Popen(args, stdout=out, stderr=subprocess.STDOUT, start_new_session=True)
        self.procs.append(p)
        return p

    def start(self, timeout_s: float = 120.0) -> None:
        dask = str(BIN / "dask")
        self.scheduler = self._spawn(
            [dask, "scheduler", "--host", "127.0.0.1", "--port", str(self.port), "--no-dashboard"],
            "scheduler.log",
        )
        self.worker = self._spawn(
            [dask, "worker", self.address, "--nworkers", str(self.workers), "--nthreads", "1"]
            + ["--no-dashboard", "--memory-limit", "0", "--host", "127.0.0.1"],
            "workers.log",
        )
        from distributed import Client

        deadline = time.monotonic() + timeout_s
        while True:
            try:
                with Client(self.address, timeout="10s") as client:
                    client.wait_for_workers(self.workers, timeout=timeout_s)
                    break
            except OSError:
                if time.monotonic() > deadline:
                    raise
                time.sleep(0.5)
        self.scheduler_ps = psutil.Process(self.scheduler.pid)
        self.worker_ps = psutil.Process(self.worker.pid)

    def worker_procs(self) -> list[psutil.Process]:
        return _tree(self.worker_ps)

    def stop(self) -> None:
        for p in reversed(self.procs):
            if p.poll() is None:
                os.killpg(p.pid, 15)  # our own process groups (start_new_session)
        for p in reversed(self.procs):
            try:
                p.wait(timeout=20)
            except subprocess.TimeoutExpired:
                os.killpg(p.pid, 9)
                p.wait()
        for out in self.logs:
            out.close()


class Sampler(threading.Thread):
    """Every ``period_s``: time, records on disk, RSS and CPU of parent, scheduler, workers."""

    FIELDS = (
        "t_s",
        "records",
        "parent_rss",
        "parent_cpu",
        "sched_rss",
        "sched_cpu",
        "work_rss",
        "work_cpu",
    )

    def __init__(self, parent: psutil.Process, cluster: Cluster, runs_dir: Path, period_s: float):
        super().__init__(daemon=True)
        self.parent, self.cluster, self.runs_dir = parent, cluster, runs_dir
        self.period_s = period_s
        self.samples: list[tuple[float, ...]] = []
        self.stop_event = threading.Event()
        self.t0 = time.perf_counter()

    def _records(self) -> int:
        try:
            with os.scandir(self.runs_dir) as it:
                return sum(1 for e in it if not e.name.startswith("."))
        except FileNotFoundError:
            return 0

    def sample(self) -> None:
        p = _usage([self.parent])
        s = _usage([self.cluster.scheduler_ps])
        w = _usage(self.cluster.worker_procs())
        t = time.perf_counter() - self.t0
        self.samples.append((t, self._records(), *p, *s, *w))

    def run(self) -> None:
        while not self.stop_event.wait(self.period_s):
            self.sample()


def store_usage(root: Path) -> dict[str, dict[str, int]]:
    """Files, apparent bytes and allocated bytes per entry of the store's top level."""
    out: dict[str, dict[str, int]] = {}
    for entry in sorted(root.iterdir()):
        files = [entry] if entry.is_file() else [p for p in entry.rglob("*") if p.is_file()]
        st = [p.stat() for p in files]
        out[entry.name] = {
            "files": len(files),
            "bytes": sum(s.st_size for s in st),
            "allocated": sum(s.st_blocks * 512 for s in st),
        }
    return out


def _timed(fn: Any) -> tuple[float, Any]:
    t0 = time.perf_counter()
    value = fn()
    return time.perf_counter() - t0, value


def parent_phases(scenario_path: Path, store_dir: Path) -> dict[str, float]:
    """Seconds of each parent step that grows with the runs, timed in this process."""
    from fddflight.evidence.summary import METRIC_TYPES
    from fddflight.execution.expand import check_unique, iter_runs
    from fddflight.scenario.loader import load_scenario
    from fddflight.store import Store

    scenario = load_scenario(scenario_path)
    expand_s, ids = _timed(lambda: check_unique(r.run_id for r in iter_runs(scenario)))
    store = Store.open(store_dir)
    run_ids_s, _ = _timed(lambda: store.write_run_ids(ids))
    verify_s, ver = _timed(lambda: store.verify(ids))
    assert len(ver.records) == len(ids) and not ver.bad, (len(ver.records), len(ids))
    consolidate_s, _ = _timed(lambda: store.consolidate(types=METRIC_TYPES))
    status_s, st = _timed(store.status)
    assert st.complete, st
    return {
        "expand_s": expand_s,
        "write_run_ids_s": run_ids_s,
        "verify_s": verify_s,
        "consolidate_s": consolidate_s,
        "status_s": status_s,
    }


def _cli(args: list[str], env: dict[str, str], log: Path) -> tuple[float, int, float]:
    """(wall s, exit code, peak RSS MB) of an ``fddflight`` command."""
    t0 = time.perf_counter()
    with open(log, "wb") as out:
        p = subprocess.Popen([str(BIN / "fddflight"), *args], stdout=out, stderr=out, env=env)
        ps = psutil.Process(p.pid)
        peak = 0
        while p.poll() is None:
            try:
                peak = max(peak, ps.memory_info().rss)
            except psutil.NoSuchProcess:
                break
            time.sleep(0.05)
    return time.perf_counter() - t0, p.returncode, peak / MB


def measure(n_runs: int, args: argparse.Namespace, work: Path) -> dict[str, Any]:
    """One campaign of about ``n_runs`` runs on a fresh cluster and store; its figures."""
    case = work / f"n{n_runs}"
    shutil.rmtree(case, ignore_errors=True)
    case.mkdir(parents=True)
    scenario = case / "scale.yaml"
    scenario.write_text(json.dumps(scenario_data(n_runs, args.rows)))  # JSON is YAML
    store = case / "store"
    env = dict(os.environ, FDDFLIGHT_FAKE_PLANT="{}", FDDFLIGHT_PROGRESS_INTERVAL_S="30")
    cluster = Cluster(args.workers, case)
    cluster.start()
    try:
        cmd = ["campaign", "run", str(scenario), "--out", str(store)]
        cmd += ["--scheduler", cluster.address]
        if args.in_flight:
            cmd += ["--jobs", str(max(1, args.in_flight // 2))]  # in flight: 2 x jobs
        if args.batch_size:
            cmd += ["--batch-size", str(args.batch_size)]
        log = open(case / "campaign.log", "wb")  # noqa: SIM115
        t0 = time.perf_counter()
        proc = subprocess.Popen([str(BIN / "fddflight"), *cmd], stdout=log, stderr=log, env=env)
        parent = psutil.Process(proc.pid)
        sampler = Sampler(parent, cluster, store / "runs", args.period)
        sampler.t0 = t0
        sampler.sample()
        sampler.start()
        code = proc.wait()
        wall = time.perf_counter() - t0
        sampler.stop_event.set()
        sampler.join()
        log.close()
        sched_end = _usage([cluster.scheduler_ps])
        work_end = _usage(cluster.worker_procs())
    finally:
        cluster.stop()
    if code != 0:
        raise SystemExit(f"campaign exited {code}: see {case / 'campaign.log'}")
    samples = [dict(zip(Sampler.FIELDS, s, strict=True)) for s in sampler.samples]
    result = summarise(n_runs, samples, wall, sched_end, work_end, store, scenario, env, case)
    result["samples"] = samples
    if not args.keep:
        shutil.rmtree(store)
    return result


def _at(samples: list[dict[str, float]], frac: float, n: int) -> dict[str, float]:
    """The first sample with at least ``frac`` of the records on disk (else the last)."""
    return next((s for s in samples if s["records"] >= frac * n), samples[-1])


def summarise(
    n_req: int,
    samples: list[dict[str, float]],
    wall: float,
    sched_end: tuple[int, float],
    work_end: tuple[int, float],
    store: Path,
    scenario: Path,
    env: dict[str, str],
    case: Path,
) -> dict[str, Any]:
    from fddflight.store.records import record_files

    n = len(record_files(store))  # per-run files and compacted records
    first, last, s0 = _at(samples, 0.02, n), _at(samples, 1.0, n), samples[0]
    steady_runs = max(1, last["records"] - first["records"])
    steady_t = max(1e-9, last["t_s"] - first["t_s"])
    usage = store_usage(store)
    phases = parent_phases(scenario, store)
    status_wall, status_code, status_rss = _cli(
        ["campaign", "status", str(store)], env, case / "status.log"
    )
    resume_wall, resume_code, resume_rss = _cli(
        ["campaign", "run", str(scenario), "--out", str(store), "--jobs", "2"],
        env,
        case / "resume.log",
    )
    startup_wall, _, _ = _cli(["--help"], env, case / "help.log")
    peak_parent = max(s["parent_rss"] for s in samples)
    return {
        "runs": n,
        "rows_per_run": int(json.loads(scenario.read_text())["sim"]["duration_s"] / DT + 0.5),
        "wall_s": wall,
        "first_record_s": next((s["t_s"] for s in samples if s["records"] > 0), None),
        "last_record_s": last["t_s"],
        "tail_s": wall - last["t_s"],  # consolidate + status + manifest after the last run
        "steady_runs_per_s": steady_runs / steady_t,
        "parent_rss_start_MB": first["parent_rss"] / MB,
        "parent_rss_end_runs_MB": last["parent_rss"] / MB,
        "parent_rss_peak_MB": peak_parent / MB,
        "parent_cpu_total_s": samples[-1]["parent_cpu"],
        "parent_cpu_per_run_ms": 1e3 * (last["parent_cpu"] - first["parent_cpu"]) / steady_runs,
        "parent_cpu_tail_s": samples[-1]["parent_cpu"] - last["parent_cpu"],
        "sched_rss_start_MB": s0["sched_rss"] / MB,
        "sched_rss_end_MB": sched_end[0] / MB,
        "sched_rss_peak_MB": max(s["sched_rss"] for s in samples) / MB,
        "sched_cpu_per_task_ms": 1e3 * (last["sched_cpu"] - first["sched_cpu"]) / steady_runs,
        "sched_cpu_total_s": sched_end[1] - s0["sched_cpu"],
        "workers_rss_end_MB": work_end[0] / MB,
        "workers_cpu_per_run_ms": 1e3 * (last["work_cpu"] - first["work_cpu"]) / steady_runs,
        "store": usage,
        "store_files": sum(v["files"] for v in usage.values()),
        "store_bytes": sum(v["bytes"] for v in usage.values()),
        "store_allocated": sum(v["allocated"] for v in usage.values()),
        **phases,
        "cli_status_s": status_wall,
        "cli_status_rss_MB": status_rss,
        "cli_resume_s": resume_wall,
        "cli_resume_rss_MB": resume_rss,
        "cli_resume_exit": resume_code,
        "cli_status_exit": status_code,
        "cli_startup_s": startup_wall,
        "load_avg": os.getloadavg(),
    }


def print_case(r: dict[str, Any]) -> None:
    n = r["runs"]
    print(
        f"\n== {n} runs of {r['rows_per_run']} rows "
        f"({r['wall_s']:.1f} s, load {r['load_avg'][0]:.1f})"
    )
    rows = [
        (
            "wall",
            f"{r['wall_s']:.1f} s = {1e3 * r['wall_s'] / n:.2f} ms/run; steady "
            f"{r['steady_runs_per_s']:.0f} runs/s; first record at {r['first_record_s']:.1f} s; "
            f"after the last {r['tail_s']:.1f} s",
        ),
        (
            "parent RSS",
            f"{r['parent_rss_start_MB']:.0f} MB at 2 % -> {r['parent_rss_end_runs_MB']:.0f} MB"
            f" at 100 % (peak {r['parent_rss_peak_MB']:.0f} MB)",
        ),
        (
            "parent CPU",
            f"{r['parent_cpu_per_run_ms']:.2f} ms/run while running; total "
            f"{r['parent_cpu_total_s']:.1f} s, after the last run {r['parent_cpu_tail_s']:.1f} s",
        ),
        (
            "scheduler RSS",
            f"{r['sched_rss_start_MB']:.0f} -> {r['sched_rss_end_MB']:.0f} MB "
            f"(peak {r['sched_rss_peak_MB']:.0f} MB)",
        ),
        ("scheduler CPU", f"{r['sched_cpu_per_task_ms']:.2f} ms/run"),
        (
            "workers CPU",
            f"{r['workers_cpu_per_run_ms']:.2f} ms/run (all workers, RSS "
            f"{r['workers_rss_end_MB']:.0f} MB)",
        ),
    ]
    for key, v in r["store"].items():
        rows.append(
            (
                f"store {key}",
                f"{v['files']} files, {v['bytes'] / n:.0f} B/run "
                f"({v['allocated'] / n:.0f} B/run allocated)",
            )
        )
    rows += [
        ("expand", f"{r['expand_s']:.2f} s; run_ids.txt {r['write_run_ids_s']:.3f} s"),
        ("verify (resume scan)", f"{r['verify_s']:.2f} s = {1e3 * r['verify_s'] / n:.3f} ms/run"),
        ("consolidate", f"{r['consolidate_s']:.2f} s = {1e3 * r['consolidate_s'] / n:.3f} ms/run"),
        ("Store.status", f"{r['status_s']:.2f} s"),
        (
            "campaign status",
            f"{r['cli_status_s']:.1f} s (peak {r['cli_status_rss_MB']:.0f} MB;"
            f" start-up alone {r['cli_startup_s']:.1f} s)",
        ),
        (
            "resume, nothing to do",
            f"{r['cli_resume_s']:.1f} s (peak {r['cli_resume_rss_MB']:.0f} MB)",
        ),
    ]
    width = max(len(k) for k, _ in rows)
    for k, v in rows:
        print(f"  {k:<{width}}  {v}")


#: figures fitted against the number of runs
FIT_KEYS = (
    "wall_s",
    "parent_rss_end_runs_MB",
    "parent_rss_peak_MB",
    "parent_cpu_total_s",
    "sched_rss_end_MB",
    "sched_cpu_total_s",
    "store_files",
    "store_bytes",
    "store_allocated",
    "expand_s",
    "verify_s",
    "consolidate_s",
    "status_s",
    "cli_status_s",
    "cli_status_rss_MB",
    "cli_resume_s",
    "cli_resume_rss_MB",
)


def _lstsq(xs: list[float], ys: list[float]) -> tuple[float, float, float]:
    """(intercept, slope, max relative residual) of the least-squares line."""
    k = len(xs)
    mx, my = sum(xs) / k, sum(ys) / k
    sxx = sum((x - mx) ** 2 for x in xs)
    b = sum((x - mx) * (y - my) for x, y in zip(xs, ys, strict=True)) / sxx if sxx else 0.0
    a = my - b * mx
    res = max(abs(a + b * x - y) / max(abs(y), 1e-12) for x, y in zip(xs, ys, strict=True))
    return a, b, res


def fits(results: list[dict[str, Any]]) -> dict[str, dict[str, float]]:
    """y = a + b n and y = a + c n log2 n for each figure, over the sizes measured."""
    ns = [float(r["runs"]) for r in results]
    out: dict[str, dict[str, float]] = {}
    if len(set(ns)) < 2:
        return out
    for key in FIT_KEYS:
        ys = [float(r[key]) for r in results]
        a, b, res = _lstsq(ns, ys)
        a2, c, res2 = _lstsq([n * math.log2(n) for n in ns], ys)
        out[key] = {
            "a": a,
            "per_run": b,
            "res": res,
            "a_nlogn": a2,
            "per_nlogn": c,
            "res_nlogn": res2,
        }
    return out


def print_fits(f: dict[str, dict[str, float]], at: float = 1e6) -> None:
    if not f:
        return
    print(f"\nfits over the sizes (y = a + b n, and y = a' + c n log2 n); value at n = {at:.0e}")
    lg = at * math.log2(at)
    for key, v in f.items():
        print(
            f"  {key:<24} a {v['a']:10.4g}  b {v['per_run']:10.4g}/run  res {v['res']:5.1%}"
            f"  -> {v['a'] + v['per_run'] * at:10.4g} | n log n: res {v['res_nlogn']:5.1%}"
            f" -> {v['a_nlogn'] + v['per_nlogn'] * lg:10.4g}"
        )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", default="1000,3000,10000", help="sizes, comma-separated")
    parser.add_argument("--workers", type=int, default=2, help="Dask worker processes")
    parser.add_argument("--rows", type=int, default=12, help="rows per run (tiny traces)")
    parser.add_argument(
        "--in-flight", type=int, default=0, help="tasks in flight (default 2 x threads)"
    )
    parser.add_argument(
        "--batch-size", type=int, default=0, help="runs per Dask task (default: automatic)"
    )
    parser.add_argument("--period", type=float, default=1.0, help="sampling period [s]")
    parser.add_argument("--work", type=Path, help="scratch folder (default: a temp dir)")
    parser.add_argument("--keep", action="store_true", help="keep the stores")
    parser.add_argument("--json", type=Path, default=Path("bench_scale.json"))
    parser.add_argument("--fit", nargs="+", type=Path, help="only fit these JSON files")
    args = parser.parse_args()
    if args.fit:
        results = [c for p in args.fit for c in json.loads(p.read_text())["cases"]]
        results.sort(key=lambda r: r["runs"])
        print_fits(fits(results))
        return
    work = args.work or Path(tempfile.mkdtemp(prefix="bench_scale_"))
    work.mkdir(parents=True, exist_ok=True)
    print(
        f"bench_scale: {args.workers} Dask workers on loopback, {os.cpu_count()} cores, "
        f"load {os.getloadavg()[0]:.2f}, work {work}"
    )
    results = []
    for n in (int(float(x)) for x in args.runs.split(",")):
        r = measure(n, args, work)
        print_case(r)
        results.append(r)
        args.json.write_text(
            json.dumps({"args": {k: str(v) for k, v in vars(args).items()}, "cases": results})
        )
    f = fits(results)
    print_fits(f)
    args.json.write_text(
        json.dumps(
            {"args": {k: str(v) for k, v in vars(args).items()}, "cases": results, "fits": f},
            indent=1,
        )
    )
    print(f"\nwritten {args.json}")


if __name__ == "__main__":
    main()
