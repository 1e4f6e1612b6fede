"""What the live page (swarm web) costs a run, and how soon an episode reaches it.

The same swarm run (same config and seed) is made alternately without and with ``--web`` and 10
followers on the page's event stream (each an HTTP client reading ``/stream`` as a browser's
EventSource does). Printed: each run's wall time (summary.json's ``wall_time_seconds``), the
median of each side and the overhead; the CPU time of the page's own process (``swarm web``, read
from /proc while it lives) beside the CPU time of the whole run without a page (its process and
every child, from ``getrusage``), a measure of the page's cost that the machine's wall-time noise
does not swamp; the delay from an episode's rows being complete in
episodes.csv (seen by a 5 ms watcher of the file) to its arrival at each follower (median, p95,
max); and that the runs' episodes.csv are byte-identical.

    python benchmarks/web_page.py [--agents 5] [--episodes 40] [--steps 200] [--repeats 2] [--followers 10]

Targets (issue 32): overhead <= 2 % of the wall time; every episode on the page within 1 s.
"""

from __future__ import annotations

import argparse
import json
import os
import re
import resource
import statistics
import subprocess
import sys
import tempfile
import threading
import time
import urllib.request
from pathlib import Path

SWARM = [sys.executable, "-m", "consensus_swarm"]


def follower(url: str, arrivals: dict, stop: threading.Event) -> None:
    """Read the page's stream; note when each episode arrives."""
    base, token = url.split("/?token=")
    try:
        with urllib.request.urlopen(f"{base}/stream?token={token}", timeout=120) as response:
            kind = None
            for raw in response:
                now = time.time()
                line = raw.decode().rstrip("\r\n")
                if line.startswith("event:"):
                    kind = line.split(":", 1)[1].strip()
                elif line.startswith("data:"):
                    data = json.loads(line.split(":", 1)[1])
                    for ep in data.get("episodes", []):
                        arrivals.setdefault(ep["episode"], now if kind == "update" else None)
                if stop.is_set():
                    return
    except OSError:
        return


def watch_file(csv: Path, agents: int, complete: dict, stop: threading.Event) -> None:
    """When each episode's rows are all in episodes.csv (a look every 5 ms, a read when it grew)."""
    size = -1
    while not stop.is_set():
        try:
            now_size = csv.stat().st_size
            if now_size != size:
                size = now_size
                rows = csv.read_text().splitlines()[1:]
                now = time.time()
                for e in range(len(rows) // agents):
                    complete.setdefault(e, now)
        except OSError:
            pass
        time.sleep(0.005)


def follow(url: str, csv: Path, agents: int, followers: int, result: Path) -> None:
    """The followers and the file's watcher, in a process of their own (--follow): until the page closes
    its streams at the end of the run, then their delays into ``result``."""
    stop = threading.Event()
    complete: dict = {}
    arrivals = [{} for _ in range(followers)]
    watcher = threading.Thread(target=watch_file, args=(csv, agents, complete, stop), daemon=True)
    watcher.start()
    threads = [threading.Thread(target=follower, args=(url, got, stop), daemon=True) for got in arrivals]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    stop.set()
    delays = [got[e] - complete[e] for got in arrivals for e in got if got[e] is not None and e in complete]
    result.write_text(json.dumps(delays))


def children_cpu() -> float:
    """CPU seconds (user + system) of this process's waited-for children and theirs."""
    r = resource.getrusage(resource.RUSAGE_CHILDREN)
    return r.ru_utime + r.ru_stime


def page_cpu(parent: int, seen: dict) -> None:
    """Note the CPU seconds so far of ``parent``'s child ``swarm web`` process (from /proc) in ``seen``."""
    tick = os.sysconf("SC_CLK_TCK")
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            fields = stat.read_text().rsplit(")", 1)[1].split()
            cmdline = (stat.parent / "cmdline").read_bytes().split(b"\0")
        except OSError:
            continue
        if int(fields[1]) == parent and b"web" in cmdline:
            seen[stat.parent.name] = (int(fields[11]) + int(fields[12])) / tick


def one_run(out: Path, args, web: bool) -> tuple[float, list[float], float, float]:
    """The run's wall time, its episodes' delays to the page, the CPU seconds of the run (every
    process of it, the page's included) and of the page alone."""
    cmd = [*SWARM, "run", "--out", str(out), "--agents", str(args.agents), "--episodes", str(args.episodes),
           "--steps", str(args.steps), "--seed", "1", "--no-progress", "--malicious", "0:byzantine"]
    cpu0 = children_cpu()
    if not web:
        r = subprocess.run(cmd, capture_output=True, text=True, timeout=3600)
        assert r.returncode == 0, r.stderr
        return json.loads((out / "summary.json").read_text())["wall_time_seconds"], [], children_cpu() - cpu0, 0.0
    seen: dict = {}
    proc = subprocess.Popen([*cmd, "--web"], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    watcher = None
    result = out.with_suffix(".delays.json")
    try:
        url = None
        for line in proc.stdout:
            if (m := re.search(r"http://\S+", line)) is not None:
                url = m.group(0)
                break
        assert url, "no URL line"
        # the followers at the page's own priority (swarm web lowers its own): on another machine, as
        # browsers mostly are, they would cost the run nothing at all
        watcher = subprocess.Popen([sys.executable, __file__, "--follow", url, "--csv", str(out / "episodes.csv"),
                                    "--agents", str(args.agents), "--followers", str(args.followers), "--result", str(result)],
                                   preexec_fn=lambda: os.nice(10))
        while proc.poll() is None:
            page_cpu(proc.pid, seen)
            time.sleep(0.2)
        assert proc.returncode == 0, proc.stderr.read()
        run_cpu = children_cpu() - cpu0
        watcher.wait(timeout=60)
    finally:
        for p in (proc, watcher):
            if p is not None and p.poll() is None:
                p.kill()
    delays = json.loads(result.read_text()) if result.exists() else []
    return json.loads((out / "summary.json").read_text())["wall_time_seconds"], delays, run_cpu, sum(seen.values())


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--agents", type=int, default=5)
    parser.add_argument("--episodes", type=int, default=40)
    parser.add_argument("--steps", type=int, default=200)
    parser.add_argument("--repeats", type=int, default=2)
    parser.add_argument("--followers", type=int, default=10)
    parser.add_argument("--follow", help=argparse.SUPPRESS)  # (the followers' own process)
    parser.add_argument("--csv", type=Path, help=argparse.SUPPRESS)
    parser.add_argument("--result", type=Path, help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.follow:
        follow(args.follow, args.csv, args.agents, args.followers, args.result)
        return
    walls: dict[bool, list[float]] = {False: [], True: []}
    cpus: dict[bool, list[float]] = {False: [], True: []}
    pages: list[float] = []
    delays: list[float] = []
    with tempfile.TemporaryDirectory(prefix="bench-web-") as tmp:
        outs = []
        for k in range(args.repeats):
            for web in (False, True):
                out = Path(tmp) / f"{'web' if web else 'plain'}-{k}"
                wall, d, cpu, page = one_run(out, args, web)
                walls[web].append(wall)
                cpus[web].append(cpu)
                if web:
                    pages.append(page)
                delays += d
                outs.append(out)
                print(f"run {k + 1}/{args.repeats} "
                      f"{'with the page and ' + str(args.followers) + ' followers' if web else 'without a page'}: "
                      f"{wall:.2f} s, CPU {cpu:.1f} s" + (f" (the page {page:.2f} s)" if web else ""), flush=True)
        same = len({(o / "episodes.csv").read_bytes() for o in outs}) == 1
    plain, paged = statistics.median(walls[False]), statistics.median(walls[True])
    print(f"{args.agents} agents, {args.episodes} episodes x {args.steps} steps, byzantine agent 0; "
          f"{args.followers} followers on the page")
    print(f"wall time: without the page {plain:.2f} s, with it {paged:.2f} s (medians of {args.repeats}): "
          f"overhead {100 * (paged - plain) / plain:+.2f} % (target <= 2 %)")
    run_cpu, page = statistics.median(cpus[False]), statistics.median(pages)
    print(f"CPU time: the run without a page {run_cpu:.1f} s, with it {statistics.median(cpus[True]):.1f} s; the page's own "
          f"process {page:.2f} s = {100 * page / run_cpu:.2f} % of the run's CPU (medians of {args.repeats})")
    if delays:
        delays.sort()
        print(f"episode to page: median {1000 * statistics.median(delays):.0f} ms, p95 "
              f"{1000 * delays[int(0.95 * (len(delays) - 1))]:.0f} ms, max {1000 * delays[-1]:.0f} ms over "
              f"{len(delays)} arrivals (target < 1000 ms)")
    print(f"episodes.csv identical across all {2 * args.repeats} runs: {same}")


if __name__ == "__main__":
    main()
