"""What every benchmark shares: the machine line, one timer, one peak-RSS probe, isolated runs
in subprocesses and JSON results (which ``benchmarks/render_readme.py`` turns into README tables).

Timing rule (the machines are shared and noisy): run the candidates interleaved, several rounds,
and report each one's minimum.
"""

from __future__ import annotations

import json
import math
import os
import platform
import resource
import subprocess
import sys
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

RESULTS = Path(__file__).resolve().parent / "results"


def cpu_model() -> str:
    """The CPU model name from /proc/cpuinfo, else what ``platform`` knows."""
    try:
        with open("/proc/cpuinfo") as fh:
            for line in fh:
                if line.startswith("model name"):
                    return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


def describe() -> str:
    """One line: platform, CPU, core count, Python, torch and its thread count, load average."""
    import torch

    load = os.getloadavg() if hasattr(os, "getloadavg") else ()
    return (
        f"{platform.platform()} | {cpu_model()} | {os.cpu_count()} logical CPUs | "
        f"python {platform.python_version()} | torch {torch.__version__} "
        f"({torch.get_num_threads()} threads) | load average "
        f"{', '.join(f'{x:.2f}' for x in load) or '?'}"
    )


def set_threads(threads: int | None) -> None:
    """Set torch's intra-op threads (``None`` keeps torch's default)."""
    import torch

    if threads:
        torch.set_num_threads(threads)


def interleaved_min(
    fns: dict[str, Callable[[], object]],
    rounds: int = 5,
    budget_s: float = 10.0,
    *,
    loop_s: float = 0.0,
    windows: int = 1,
    clock: Callable[[], float] = time.perf_counter,
) -> dict[str, float]:
    """Minimum wall time in seconds of each callable over interleaved rounds.

    One warm-up call each, then up to ``rounds`` rounds that call every candidate once in turn;
    stops early (after at least two rounds) once ``budget_s`` has passed. A candidate whose
    warm-up took over ``budget_s`` is timed by that call alone.

    With ``loop_s > 0`` (``timeit``'s rule, for calls of a millisecond or less) a candidate is
    called back to back in each round, as often as fills about ``loop_s`` seconds (from the
    fastest of three calls after its warm-up, whose own time includes one-off setup; candidates
    whose warm-up took over ``10 * loop_s`` are called once), and the round's time is the mean
    per call of that loop: what a caller
    that repeats the call (an optimiser, a training loop) pays per call, garbage collection
    included. A call timed alone right after a slow candidate's call (nested jvp: 0.6 s) instead
    runs with caches that candidate left cold, and the minimum of a few such calls is noisy.
    ``windows`` such loops per candidate and round (``timeit.repeat``) give the minimum more
    chances to find a stretch that no other process disturbed.

    ``clock``: what is measured, wall time by default; ``time.process_time`` (CPU time of this
    process, all threads) is what a single-threaded call costs without the time other processes
    on a shared machine take from it (a descheduled loop of short calls reads several ms long).
    ``loop_s`` and ``budget_s`` stay wall-clock budgets.
    """
    best: dict[str, float] = {}
    number: dict[str, int] = {}
    slow: set[str] = set()
    for name, fn in fns.items():
        w0, c0 = time.perf_counter(), clock()
        fn()
        best[name] = clock() - c0
        wall = time.perf_counter() - w0
        number[name] = 1
        if wall > budget_s:
            slow.add(name)
        elif loop_s > 0 and wall < 10 * loop_s:
            # three more calls: the first ones include one-off setup (plans, caches, page faults)
            once = math.inf
            for _ in range(3):
                w0 = time.perf_counter()
                fn()
                once = min(once, time.perf_counter() - w0)
            number[name] = max(1, int(loop_s / max(once, 1e-7)))
    deadline = time.perf_counter() + budget_s
    for r in range(rounds):
        for name, fn in fns.items():
            if name in slow:
                continue
            n = number[name]
            for _ in range(windows if loop_s > 0 else 1):
                t0 = clock()
                for _ in range(n):
                    fn()
                best[name] = min(best[name], (clock() - t0) / n)
        if r >= 1 and time.perf_counter() > deadline:
            break
    return best


def best_time(fn: Callable[[], object], rounds: int = 5, budget_s: float = 10.0) -> float:
    """Minimum wall time of one callable (see :func:`interleaved_min`)."""
    return interleaved_min({"fn": fn}, rounds, budget_s)["fn"]


def rss_mb() -> float:
    """Current resident set size of this process, MB."""
    with open("/proc/self/statm") as fh:
        return int(fh.read().split()[1]) * os.sysconf("SC_PAGE_SIZE") / 2**20


class PeakRSS:
    """Context manager: ``growth_mb`` = peak RSS inside the block minus the RSS at entry.

    Resets the kernel's high-water mark (``/proc/self/clear_refs``) on entry where Linux allows
    it; elsewhere the peak since process start is used (an upper bound).
    """

    def __enter__(self) -> PeakRSS:
        try:
            with open("/proc/self/clear_refs", "w") as fh:
                fh.write("5")
            self._reset = True
        except OSError:
            self._reset = False
        self.start_mb = rss_mb()
        self.growth_mb = 0.0
        return self

    def __exit__(self, *exc: object) -> None:
        peak = None
        if self._reset:
            with open("/proc/self/status") as fh:
                for line in fh:
                    if line.startswith("VmHWM:"):
                        peak = int(line.split()[1]) / 1024
        if peak is None:
            peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024  # kB on Linux
        self.growth_mb = max(0.0, peak - self.start_mb)


def run_isolated(script: str, args: Sequence[str], timeout: float = 1800) -> dict[str, Any]:
    """Run ``python script *args`` in a fresh process and parse the JSON on its last line.

    Benchmarks use this to give each (method, B) its own process, so peak memory is its own.
    """
    proc = subprocess.run(
        [sys.executable, script, *args], capture_output=True, text=True, timeout=timeout
    )
    if proc.returncode != 0:
        raise RuntimeError(f"{script} {' '.join(args)} failed:\n{proc.stderr[-2000:]}")
    return json.loads(proc.stdout.strip().splitlines()[-1])


def write_results(name: str, rows: list[dict[str, Any]], **meta: Any) -> Path:
    """Write ``benchmarks/results/<name>.json`` (rows + machine line + meta) and return its path."""
    RESULTS.mkdir(exist_ok=True)
    path = RESULTS / f"{name}.json"
    payload = {"benchmark": name, "machine": describe(), **meta, "rows": rows}
    path.write_text(json.dumps(payload, indent=1) + "\n")
    return path


def fmt_time(s: float) -> str:
    """Seconds -> '12.3 us' / '4.56 ms' / '1.23 s'."""
    if s < 1e-3:
        return f"{s * 1e6:.1f} us"
    if s < 1.0:
        return f"{s * 1e3:.2f} ms"
    return f"{s:.2f} s"


def table(rows: list[dict[str, Any]], columns: Sequence[tuple[str, str]]) -> str:
    """Markdown table of ``rows`` with ``columns`` = [(header, key)]; floats kept as given."""
    head = "| " + " | ".join(h for h, _ in columns) + " |"
    rule = "|" + "|".join("---" for _ in columns) + "|"
    body = ["| " + " | ".join(str(r.get(k, "")) for _, k in columns) + " |" for r in rows]
    return "\n".join([head, rule, *body])
