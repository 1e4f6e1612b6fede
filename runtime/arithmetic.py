"""Which kernels a process computes with: the same bytes on every x86-64 machine, or the fastest.

torch and the libraries under it pick their kernels by the CPU they run on: torch's own vectorised
kernels by its CPU capability (AVX-512, AVX2, ...), MKL's matrix products by the CPU's instruction
set and vendor. Their float sums round differently in the last bits, a learner's trajectory parts
from another's within a few episodes, and so a fixed seed gave other numbers on another machine.

``portable`` (the default) pins them before torch is imported, through the environment variables
that the libraries read once, at their start (each measured to change a run's numbers on an AMD
EPYC with AVX-512 when set otherwise: docs/algorithm.md, "Same numbers where"):

* ``ATEN_CPU_CAPABILITY=avx2``: torch's own kernels (elementwise, reductions, activations) take
  their AVX2 versions, the same instructions on every x86-64 CPU with AVX2;
* ``MKL_CBWR=COMPATIBLE``: MKL's conditional numerical reproducibility on the branch its
  documentation names for the same results on Intel and non-Intel processors (its ``AVX2`` branch
  holds on Intel CPUs only: elsewhere MKL takes its ``AUTO`` branch, which dispatches by CPU);
* ``NPY_ENABLE_CPU_FEATURES=X86_V3``: numpy's dispatched loops (its ``exp``, ``log``, ``tanh``,
  ...) take their AVX2-level versions, not AVX-512's, whose results differ in the last bits;
* ``OPENBLAS_CORETYPE=Haswell``: numpy's OpenBLAS takes its AVX2 kernels whatever CPU it finds;
* one thread in each library (``MKL_NUM_THREADS``, ``OMP_NUM_THREADS``, ``OPENBLAS_NUM_THREADS``,
  ``MKL_DYNAMIC=FALSE``): a product split over threads sums in another order, and the number of
  cores differs between machines (every process of a run computes on one thread anyway).

Portable needs a CPU with AVX2 (x86-64-v3); on one without, the entry point says so in one line.

``native`` leaves the environment as it is: the libraries take the machine's fastest kernels and
the numbers then depend on the CPU (the same on one machine, for either transport).

A process started by the tool's entry point (:func:`choose`) pins itself from its arguments
(``--arithmetic``), else from its configuration file (``arithmetic:``), else from
``SWARM_ARITHMETIC`` (which :func:`pin` sets, so a run's child processes follow their parent),
else ``portable``. docs/algorithm.md ("Same numbers where") says what was checked on which CPUs.

Imports nothing that imports torch or numpy: it runs before them.
"""

from __future__ import annotations

import json
import os
import platform
import sys
from pathlib import Path
from typing import Literal

Arithmetic = Literal["portable", "native"]
MODES: tuple[str, ...] = ("portable", "native")
MODE_VARIABLE = "SWARM_ARITHMETIC"
SAVED_VARIABLE = "SWARM_NATIVE_ENVIRONMENT"  # the variables' values before a portable pin, for a native child
PORTABLE: dict[str, str] = {
    "ATEN_CPU_CAPABILITY": "avx2",
    "MKL_CBWR": "COMPATIBLE",
    "NPY_ENABLE_CPU_FEATURES": "X86_V3",
    "OPENBLAS_CORETYPE": "Haswell",
    "MKL_DYNAMIC": "FALSE",
    "MKL_NUM_THREADS": "1",
    "OMP_NUM_THREADS": "1",
    "OPENBLAS_NUM_THREADS": "1",
}
_LIBRARIES = ("torch", "numpy")  # (what reads the variables at its import or first call)


class PinError(ValueError):
    """A mode the tool does not know, or one this process can no longer take."""


def pin(mode: str) -> None:
    """Make this process (and every process it starts) compute with ``mode``'s kernels.

    Must run before torch is imported; afterwards only the mode already in force is accepted."""
    if mode not in MODES:
        raise PinError(f"arithmetic: {mode!r} is not one of {', '.join(MODES)}")
    if mode == os.environ.get(MODE_VARIABLE) and (mode == "native" or _pinned()):
        return
    loaded = [name for name in _LIBRARIES if name in sys.modules]
    if loaded and mode != in_force():
        raise PinError(f"arithmetic: this process already computes with the {in_force()} arithmetic "
                       f"({' and '.join(loaded)} imported before the pin); start a new process with "
                       f"--arithmetic {mode} or {MODE_VARIABLE}={mode}")
    if mode == "portable":
        if not has_avx2():
            raise PinError("arithmetic: portable needs a CPU with AVX2 (x86-64-v3), which this one does not report; "
                           "use --arithmetic native (numbers then depend on the CPU)")
        if SAVED_VARIABLE not in os.environ:
            os.environ[SAVED_VARIABLE] = json.dumps({k: os.environ.get(k) for k in PORTABLE})
        os.environ.update(PORTABLE)
    elif SAVED_VARIABLE in os.environ:  # a native process started by a portable one: the environment before the pin
        for k, v in json.loads(os.environ.pop(SAVED_VARIABLE)).items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v
    os.environ[MODE_VARIABLE] = mode


def has_avx2() -> bool:
    """Whether the CPU reports AVX2 (``/proc/cpuinfo``'s flags; True where there is no such file to read)."""
    try:
        text = Path("/proc/cpuinfo").read_text()
    except OSError:
        return True
    flags = next((line.split(":", 1)[1].split() for line in text.splitlines() if line.startswith("flags")), None)
    return flags is None or "avx2" in flags


def _pinned() -> bool:
    return all(os.environ.get(k) == v for k, v in PORTABLE.items())


def in_force() -> str:
    """The mode this process computes with: ``portable`` when every pin is in its environment."""
    return "portable" if os.environ.get(MODE_VARIABLE, "portable") == "portable" and _pinned() else "native"


def describe() -> dict:
    """What a run records of its arithmetic (summary.json): the mode, the pins, what torch took."""
    info: dict = {"mode": in_force()}
    if info["mode"] == "portable":
        info["pinned"] = dict(PORTABLE)
    else:
        info["environment"] = {k: os.environ[k] for k in PORTABLE if k in os.environ}
    info["torch_cpu_capability"] = torch_cpu_capability(info["mode"])
    return info


def torch_cpu_capability(mode: str) -> str:
    """The kernels torch computes with in a process of ``mode``: under portable on x86-64 the pinned
    ``AVX2`` (portable refuses a CPU without it), known without importing torch, so that a swarm's
    coordinator (which computes nothing with torch) records what its agents compute with, as a
    process that imported torch does; else torch's own answer."""
    if "torch" not in sys.modules and mode == "portable" and platform.machine() in ("x86_64", "AMD64"):
        return "AVX2"
    import torch

    return torch.backends.cpu.get_cpu_capability()


def _from_config(path: str) -> str | None:
    try:
        import yaml

        data = yaml.safe_load(Path(path).read_text())
    except Exception:  # an unreadable or malformed file: the run command's own check names it
        return None
    value = data.get("arithmetic") if isinstance(data, dict) else None
    return value if isinstance(value, str) else None


def _option(argv: list[str], flag: str) -> str | None:
    """The value of the last ``flag VALUE`` or ``flag=VALUE`` in ``argv`` (the one the command takes)."""
    value = None
    for k, arg in enumerate(argv):
        if arg == flag and k + 1 < len(argv):
            value = argv[k + 1]
        elif arg.startswith(flag + "="):
            value = arg.split("=", 1)[1]
    return value


def requested(argv: list[str]) -> str:
    """The mode a command line asks for: ``--arithmetic``, its ``--config`` file's ``arithmetic:``,
    ``SWARM_ARITHMETIC``, or ``portable``."""
    if (mode := _option(argv, "--arithmetic")) is not None:
        return mode
    config = _option(argv, "--config")
    if config is None and len(argv) >= 2 and argv[0] == "resume":  # swarm resume RUN: the run's own
        config = str(Path(argv[1]) / "config.yaml")
    if config is not None and (mode := _from_config(config)) is not None:
        return mode
    return os.environ.get(MODE_VARIABLE, "portable")


def pin_requested(argv: list[str]) -> None:
    """Pin the mode ``argv`` asks for (:func:`requested`; a mode the tool does not know is left to the
    command's own check, which names the flag: portable until then). Raises :class:`PinError`."""
    mode = requested(argv)
    pin(mode if mode in MODES else "portable")


def pin_from_environment() -> None:
    """A script's first step (benchmarks/): the mode ``SWARM_ARITHMETIC`` names, else portable, so
    that what it computes in its own process is computed as a ``swarm`` run's numbers are."""
    choose([])


def choose(argv: list[str]) -> None:
    """The entry point's first step: pin the mode the command line asks for (a mode the tool does
    not know is left to the command's own check, which names the flag)."""
    try:
        pin_requested(argv)
    except PinError as exc:
        sys.stderr.write(f"error: {exc}\n")
        raise SystemExit(2) from None
