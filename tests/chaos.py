"""Chaos: a swarm run that random faults do not change.

``python tests/chaos.py --out DIR [--episodes 40] [--faults 10] [--agents 3] [--steps 40] [--seed 0]``
starts a local swarm run and, at random moments (drawn from ``--seed``), injects ``--faults``
faults into it: kill -9 of a child while the run is still gathering its processes (start-up),
kill -9 of random agents and of the environment, SIGSTOP of random agents and of the environment
(frozen: found by their lapsed liveliness), a kill of a child while the run recovers from the
previous fault, and one kill -9 of the coordinator followed by ``swarm resume`` (and a start-up
fault in the resumed run). Then it runs the same configuration in one process and compares the
two ``episodes.csv`` byte for byte. It prints one JSON line per fault and a summary; exit status 0
when the run finished, every planned fault was injected and the files are identical.

The CI-bounded version is ``tests/test_chaos.py``; this script is the longer one
(``--episodes 200 --faults 40``, say). Loopback only; every process it starts is gone when it ends.
"""

from __future__ import annotations

import argparse
import json
import os
import random
import signal
import subprocess
import sys
import time
from collections.abc import Callable
from pathlib import Path

from swarmtools import SWARM, episodes_done, events, processes_mentioning

KINDS = ("kill-agent", "kill-env", "stop-agent", "stop-env")


class ChaosError(AssertionError):
    """The run did not survive, or the faults could not be injected as planned."""


def plan(faults: int, episodes: int, agents: int, rng: random.Random) -> list[dict]:
    """The faults, in order: a start-up kill, the random ones at random episodes (a kill during a
    recovery and the coordinator's kill among them), each with its target (role) and moment."""
    if faults < 4:
        raise ValueError("--faults: at least 4 (start-up, recovery, coordinator, and one more)")
    if episodes < faults + 8:
        raise ValueError(f"--episodes: at least {faults + 8} for {faults} faults")
    kinds = ["recovery", "coordinator", "startup-after-resume", "kill-env", "stop-agent"][: max(faults - 1, 0)]
    kinds += [rng.choice(KINDS) for _ in range(faults - 1 - len(kinds))]
    rng.shuffle(kinds)
    # the start-up fault of the resumed run comes right after the coordinator's kill
    kinds.remove("startup-after-resume")
    kinds.insert(kinds.index("coordinator") + 1, "startup-after-resume")
    if kinds.index("recovery") == kinds.index("startup-after-resume") + 1:  # mid-run, not in the resumed start-up
        kinds.append(kinds.pop(kinds.index("recovery")))
    moments = sorted(rng.sample(range(2, episodes - 4), faults - 2))
    out, m = [{"kind": "startup", "role": rng.choice(["env", *(f"agent/{i}" for i in range(agents))])}], iter(moments)
    for kind in kinds:
        fault = {"kind": kind, "after_episode": None if kind == "startup-after-resume" else next(m),
                 "delay": round(rng.uniform(0.0, 0.6), 3)}
        if kind != "coordinator":
            fault["role"] = "env" if kind.endswith("env") else f"agent/{rng.randrange(agents)}"
        out.append(fault)
    return out


def role_args(role: str) -> str:
    return "env" if role == "env" else f"agent --id {role.split('/')[1]}"


def child(out: Path, role: str, not_pid: int | None = None, timeout: float = 60.0) -> int:
    """The pid of ``role``'s process of the run in ``out`` (a new one if ``not_pid``), once it runs."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        pids = [p for p in processes_mentioning(f"--state-dir {out} ") if _cmdline(p).find(f" {role_args(role)} ") >= 0]
        pids = [p for p in pids if p != not_pid and _state(p) not in ("T", "t")]
        if len(pids) == 1:
            return pids[0]
        time.sleep(0.05)
    raise ChaosError(f"no running process of {role} within {timeout:g} s")


def _cmdline(pid: int) -> str:
    try:
        return Path(f"/proc/{pid}/cmdline").read_bytes().replace(b"\0", b" ").decode(errors="replace")
    except OSError:
        return ""


def _state(pid: int) -> str:
    try:
        return Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except (OSError, IndexError):
        return "X"


def wait(check: Callable[[], bool], timeout: float, what: str, proc: subprocess.Popen | None = None) -> None:
    deadline = time.monotonic() + timeout
    while not check():
        if proc is not None and proc.poll() is not None:
            raise ChaosError(f"the coordinator exited ({proc.returncode}) while waiting for {what}")
        if time.monotonic() > deadline:
            raise ChaosError(f"{what}: not within {timeout:g} s")
        time.sleep(0.05)


def chaos(out: Path, episodes: int = 40, faults: int = 10, agents: int = 3, steps: int = 40, seed: int = 0,
          say: Callable[[str], None] = print) -> dict:
    """Run the chaos of the module docstring; return its summary (raises :class:`ChaosError`)."""
    out = Path(out).absolute()
    rng = random.Random(seed)
    faults_plan = plan(faults, episodes, agents, rng)
    args = ["--agents", str(agents), "--episodes", str(episodes), "--steps", str(steps), "--seed", str(seed + 1),
            "--liveness", "2", "--no-progress"]
    logs = out.parent / f"{out.name}-logs"
    logs.mkdir(parents=True, exist_ok=True)
    started = time.monotonic()

    def coordinator(*argv: str) -> subprocess.Popen:
        with open(logs / "coordinator.log", "a") as f:
            return subprocess.Popen([*SWARM, *argv], stdout=f, stderr=subprocess.STDOUT, start_new_session=True)

    def signal_child(role: str, sig: signal.Signals, not_pid: int | None = None) -> int:
        pid = child(out, role, not_pid)
        os.kill(pid, sig)
        return pid

    proc = coordinator("run", "--out", str(out), *args)
    done: list[dict] = []
    try:
        for fault in faults_plan:
            kind, role = fault["kind"], fault.get("role")
            if fault.get("after_episode") is not None:
                wait(lambda: episodes_done(out, agents) >= fault["after_episode"], 600,
                     f"episode {fault['after_episode']}", proc)
                time.sleep(fault["delay"])
            at = episodes_done(out, agents)
            if kind in ("startup", "startup-after-resume"):  # as soon as it exists: it is importing or joining
                pid = signal_child(role, signal.SIGKILL)
            elif kind.startswith("kill-"):
                pid = signal_child(role, signal.SIGKILL)
            elif kind.startswith("stop-"):
                pid = signal_child(role, signal.SIGSTOP)
            elif kind == "recovery":  # kill it, then kill its replacement while the run recovers
                first = signal_child(role, signal.SIGKILL)
                pid = child(out, role, not_pid=first)
                # A replacement forked by the fork server rejoins within about 0.1 s (a fresh
                # program took 1.4 s): a tenth of the delay keeps the kill inside the recovery.
                time.sleep(fault["delay"] / 10)
                os.kill(pid, signal.SIGKILL)
            elif kind == "coordinator":
                pid = proc.pid
                os.kill(pid, signal.SIGKILL)
                proc.wait()
                wait(lambda: not processes_mentioning(f"--state-dir {out} "), 60, "the children to die with the coordinator")
                proc = coordinator("resume", str(out), "--no-progress")
            else:
                raise ValueError(kind)
            record = {**fault, "pid": pid, "episodes_done": at, "t": round(time.monotonic() - started, 1)}
            done.append(record)
            say(json.dumps(record))
        try:
            code = proc.wait(timeout=900)
        except subprocess.TimeoutExpired:
            raise ChaosError("the run did not finish within 900 s after the last fault") from None
        if code != 0:
            raise ChaosError(f"the run ended with exit code {code}; see {logs / 'coordinator.log'}")
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
        for pid in processes_mentioning(f"--state-dir {out} "):
            try:
                os.kill(pid, signal.SIGCONT)
                os.kill(pid, signal.SIGKILL)
            except ProcessLookupError:
                pass
    swarm_seconds = time.monotonic() - started
    ref = out.parent / f"{out.name}-inproc"
    r = subprocess.run([*SWARM, "run", "--out", str(ref), *args, "--transport", "inproc"], capture_output=True, text=True)
    if r.returncode != 0:
        raise ChaosError(f"the in-process reference failed: {r.stderr.strip()[-500:]}")
    log = events(out)
    summary = {
        "faults": len(done),
        "kinds": sorted({f["kind"] for f in done}),
        "recoveries": sum(1 for e in log if e["event"] == "recovery"),
        "start_up_recoveries": sum(1 for e in log if e["event"] == "recovery" and e.get("replayed_episode") is None),
        "resumes": sum(1 for e in log if e["event"] == "resume"),
        "swarm_seconds": round(swarm_seconds, 1),
        "identical": (out / "episodes.csv").read_bytes() == (ref / "episodes.csv").read_bytes(),
    }
    say(json.dumps({"summary": summary}))
    return summary


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, required=True, help="the run directory to make (must not exist)")
    ap.add_argument("--episodes", type=int, default=40)
    ap.add_argument("--faults", type=int, default=10)
    ap.add_argument("--agents", type=int, default=3)
    ap.add_argument("--steps", type=int, default=40)
    ap.add_argument("--seed", type=int, default=0)
    a = ap.parse_args()
    if a.out.exists():
        ap.error(f"--out {a.out}: exists already; choose a new directory")
    try:
        summary = chaos(a.out, a.episodes, a.faults, a.agents, a.steps, a.seed)
    except (ChaosError, ValueError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        sys.exit(1)
    sys.exit(0 if summary["identical"] and summary["faults"] == a.faults else 1)


if __name__ == "__main__":
    main()
