"""The arithmetic a run computes with (runtime/arithmetic.py): portable by default, whatever the
environment asks for; native on request; chosen before torch is imported; recorded by the run."""

from __future__ import annotations

import json
import os
import subprocess
import sys

import pytest
from conftest import TINY, assert_one_line_error

from consensus_swarm.runtime import arithmetic
from consensus_swarm.runtime.arithmetic import PORTABLE, PinError, in_force, pin, requested

# A run whose numbers go through every library pinned: torch's kernels, MKL's products (the
# networks), numpy's loops (the environment, the measures), the paper learner and the ppo one.
RUNS = {
    "paper": [*TINY, "--malicious", "0:adversarial", "--seed", "3", "--save-trajectories"],
    "ppo": ["--transport", "inproc", "--no-progress", "--learner", "ppo", "--agents", "3", "--worlds", "2", "--steps", "6",
            "--episodes", "2", "--seed", "3", "--malicious", "1:byzantine", "--save-trajectories"],
}
# What an environment can ask of the libraries, against which the portable pin must hold.
HOSTILE = {"ATEN_CPU_CAPABILITY": "default", "MKL_CBWR": "AVX512", "NPY_ENABLE_CPU_FEATURES": "X86_V3 X86_V4",
           "OPENBLAS_CORETYPE": "Sandybridge", "OPENBLAS_NUM_THREADS": "2", "OMP_NUM_THREADS": "2"}


def _files(out) -> dict[str, bytes]:
    return {name: (out / name).read_bytes() for name in ("episodes.csv", "consensus.csv", "trajectories.npz")}


def _subprocess_run(tmp_path, name: str, env: dict[str, str], *extra: str):
    out = tmp_path / name
    base = {k: v for k, v in os.environ.items() if k not in PORTABLE and not k.startswith("SWARM_")}
    proc = subprocess.run([sys.executable, "-m", "consensus_swarm", "run", *extra, "--out", str(out)], capture_output=True,
                          text=True, env={**base, **env}, cwd=tmp_path, timeout=180)
    assert proc.returncode == 0, proc.stderr
    return out


@pytest.mark.parametrize("learner", RUNS)
def test_a_portable_run_gives_the_same_bytes_whatever_the_environment_asks(swarm, tmp_path, learner):
    """In this process (the suite pins portable) and in a fresh ``swarm`` process from an
    environment that asks every library for other kernels: the same bytes, and summary.json and
    config.yaml say portable (a fresh process from a clean environment: tests/test_determinism.py)."""
    swarm.ok("run", *RUNS[learner], "--out", tmp_path / "here")
    hostile = _subprocess_run(tmp_path, "hostile", HOSTILE, *RUNS[learner])
    assert _files(hostile) == _files(tmp_path / "here")
    summary = json.loads((hostile / "summary.json").read_text())
    assert summary["arithmetic"]["mode"] == "portable" and summary["arithmetic"]["pinned"] == PORTABLE
    assert summary["arithmetic"]["torch_cpu_capability"] == "AVX2"
    assert "arithmetic: portable" in (hostile / "config.yaml").read_text()


def test_native_arithmetic_takes_the_environments_kernels(swarm, tmp_path):
    """``--arithmetic native`` leaves the libraries to the environment: asked for torch's generic
    kernels, it computes other numbers than the portable run, and records what it was given."""
    native = _subprocess_run(tmp_path, "native", {"ATEN_CPU_CAPABILITY": "default"}, "--arithmetic", "native", *RUNS["paper"])
    swarm.ok("run", *RUNS["paper"], "--out", tmp_path / "portable")
    assert _files(native)["consensus.csv"] != _files(tmp_path / "portable")["consensus.csv"]
    summary = json.loads((native / "summary.json").read_text())["arithmetic"]
    assert summary["mode"] == "native" and summary["torch_cpu_capability"] == "DEFAULT"
    assert summary["environment"] == {"ATEN_CPU_CAPABILITY": "default"}
    assert "arithmetic: native" in (native / "config.yaml").read_text()


def test_a_config_files_arithmetic_is_pinned_before_torch(tmp_path):
    """``swarm run --config FILE`` whose file says ``arithmetic: native`` (as a study's runs are
    started, locally or on Ray) computes natively (the flag's priority over the file: below)."""
    config = tmp_path / "c.yaml"
    config.write_text("arithmetic: native\nagents: 3\nepisodes: 2\nsteps: 15\ntransport: inproc\n")
    run = _subprocess_run(tmp_path, "file", {}, "--config", str(config), "--no-progress")
    assert json.loads((run / "summary.json").read_text())["arithmetic"]["mode"] == "native"


def test_requested_mode_by_priority(tmp_path, monkeypatch):
    config = tmp_path / "c.yaml"
    config.write_text("arithmetic: native\n")
    run = tmp_path / "run"
    run.mkdir()
    (run / "config.yaml").write_text("arithmetic: native\nagents: 3\n")
    monkeypatch.delenv("SWARM_ARITHMETIC", raising=False)
    assert requested(["run"]) == "portable"
    assert requested(["run", "--arithmetic", "native"]) == "native"
    assert requested(["run", "--arithmetic=native"]) == "native"
    assert requested(["run", "--arithmetic", "native", "--arithmetic", "portable"]) == "portable"  # (the last, as typer)
    assert requested(["run", "--config", str(config)]) == "native"
    assert requested(["run", "--config", str(config), "--arithmetic", "portable"]) == "portable"
    assert requested(["resume", str(run)]) == "native"
    assert requested(["run", "--config", str(tmp_path / "missing.yaml")]) == "portable"  # (the command names the file)
    monkeypatch.setenv("SWARM_ARITHMETIC", "native")  # a run's children follow their parent
    assert requested(["agent", "--id", "0"]) == "native"


def test_the_pin_cannot_change_once_torch_is_loaded():
    assert in_force() == "portable"
    pin("portable")  # the mode in force: nothing to do
    with pytest.raises(PinError, match="already computes with the portable arithmetic"):
        pin("native")
    with pytest.raises(PinError, match="not one of portable, native"):
        pin("fast")


def test_a_native_child_of_a_portable_process_gets_the_environment_before_the_pin(monkeypatch):
    """A portable ``swarm reproduce`` starting a native run: the child's libraries see the
    variables the user had, not the portable pins."""
    monkeypatch.setattr(arithmetic, "_LIBRARIES", ())  # (as in a fresh process: nothing imported yet)
    for k in PORTABLE:
        monkeypatch.delenv(k, raising=False)
    monkeypatch.delenv(arithmetic.SAVED_VARIABLE, raising=False)
    monkeypatch.setenv("SWARM_ARITHMETIC", "native")
    monkeypatch.setenv("ATEN_CPU_CAPABILITY", "avx512")
    pin("portable")
    assert os.environ["ATEN_CPU_CAPABILITY"] == "avx2" and in_force() == "portable"
    pin("native")
    assert os.environ["ATEN_CPU_CAPABILITY"] == "avx512" and "MKL_CBWR" not in os.environ and in_force() == "native"


def test_portable_is_refused_in_one_line_without_avx2(monkeypatch, capsys):
    monkeypatch.setattr(arithmetic, "has_avx2", lambda: False)
    monkeypatch.setattr(arithmetic, "_LIBRARIES", ())
    monkeypatch.delenv("SWARM_ARITHMETIC", raising=False)
    monkeypatch.delenv("ATEN_CPU_CAPABILITY", raising=False)
    with pytest.raises(SystemExit) as exc:
        arithmetic.choose(["run"])
    assert exc.value.code == 2
    err = capsys.readouterr().err.splitlines()
    assert len(err) == 1 and err[0].startswith("error: arithmetic: portable needs a CPU with AVX2")
    assert "--arithmetic native" in err[0]


def test_a_run_asking_for_another_arithmetic_than_its_process_is_refused(swarm, tmp_path):
    """In a process already computing portably (a library caller, a notebook): one line, exit 2."""
    result = swarm("run", *TINY, "--arithmetic", "native", "--out", tmp_path / "r")
    assert_one_line_error(result, "arithmetic", "portable", "native")
    assert result.exit_code == 2 and not (tmp_path / "r" / "episodes.csv").exists()
    result = swarm("run", *TINY, "--arithmetic", "fast", "--out", tmp_path / "r")
    assert_one_line_error(result, "--arithmetic", "fast")


def test_the_capability_a_portable_process_records_without_torch_is_torchs_own():
    """A swarm's coordinator imports no torch: under portable it records the pinned capability,
    which is what torch itself reports once imported with the pin (so summary.json is the same
    whether the coordinator had torch imported, forked from a fork server, or not)."""
    script = ("from consensus_swarm.runtime.arithmetic import pin, torch_cpu_capability; pin('portable'); "
              "before = torch_cpu_capability('portable'); import torch; "
              "print(before, torch.backends.cpu.get_cpu_capability())")
    base = {k: v for k, v in os.environ.items() if k not in PORTABLE and not k.startswith("SWARM_")}
    proc = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, env=base, timeout=60)
    assert proc.returncode == 0, proc.stderr
    before, after = proc.stdout.split()
    assert before == after == "AVX2"
