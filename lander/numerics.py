"""The arithmetic a process computes with: one portable SIMD level by default.

numpy, torch (ATen), MKL (torch's BLAS) and OpenBLAS (numpy's and SciPy's) each choose
their kernels by the CPU under them. An AVX-512 CPU then rounds some operations otherwise
than an AVX2 one, and a training run turns one last-bit difference into other actions
within a few episodes. So every process that makes numbers holds all four at one level
that every x86-64 CPU with AVX2 and FMA has (x86-64-v3): the *portable* level. The numbers
are then a function of the code, the library versions, the configuration and the seed,
whichever of those CPUs runs them.

The level is a set of environment variables (:data:`PORTABLE_ENV`), which each library
reads once, when it loads or first computes. :func:`apply` sets them; importing
:mod:`lander` calls it before anything imports numpy, so the ``lander`` command, the tests
and any program that imports ``lander`` first compute at this level. Child processes
inherit the variables (a local Ray's workers, subprocesses); a Ray cluster that ``lander``
joins gets them in the job's runtime environment (:func:`ray_env_vars`).

``LANDER_NUMERICS=native`` opts out (each library then uses its fastest kernels for this
CPU, and the numbers are this CPU's). A variable of :data:`PORTABLE_ENV` that the
environment already sets is kept as it is (the level is then ``custom``). A process that
loaded numpy (or torch) before ``lander`` computes at numpy's own level: importing
``lander`` warns once (:class:`NumericsWarning`), and the records say what was in force.
:func:`in_force` reads numpy's, torch's and OpenBLAS's kernels from the libraries
themselves; MKL's mode and oneDNN's cap only from their variables (MKL offers no reading
through torch), so where torch computed before ``lander`` the record says MKL's mode is
uncertain. Every record of numbers carries the level (:meth:`Numerics.tags`,
:meth:`Numerics.to_dict`).
"""

from __future__ import annotations

import os
import platform
import sys
import warnings
from collections.abc import Mapping, MutableMapping
from dataclasses import asdict, dataclass, replace
from importlib import metadata
from pathlib import Path
from typing import Any

MODE_VAR = "LANDER_NUMERICS"
"""The environment variable that chooses the level: ``portable`` (default) or ``native``."""
PORTABLE = "portable"
NATIVE = "native"
CUSTOM = "custom"
MODES = (PORTABLE, NATIVE)
"""The values :data:`MODE_VAR` accepts."""

PORTABLE_ENV: dict[str, str] = {
    # numpy >= 2.4 dispatches to X86_V3 (AVX2, FMA3), X86_V4 (AVX-512) and newer groups;
    # only X86_V3 stays on (with the X86_V2 baseline).
    "NPY_ENABLE_CPU_FEATURES": "X86_V3",
    # torch's vectorised CPU kernels (its default on an AVX-512 CPU: AVX512).
    "ATEN_CPU_CAPABILITY": "avx2",
    # MKL's conditional numerical reproducibility on its AVX2 code path: the same kernels
    # on any CPU with AVX2, and a product's rounding does not depend on where its operands
    # lie in memory (a seed's numbers would otherwise depend on its batch-mates).
    "MKL_CBWR": "AVX2",
    # oneDNN, which torch uses for some layers.
    "ONEDNN_MAX_CPU_ISA": "AVX2",
    # OpenBLAS's kernels (numpy's and SciPy's float64 products and linear algebra).
    "OPENBLAS_CORETYPE": "Haswell",
    # ... in one thread: OpenBLAS splits a large product among its threads in a way that
    # changes its rounding, so the bits would depend on the machine's number of cores.
    # The platform's parallelism is one process per task; its products are small.
    "OPENBLAS_NUM_THREADS": "1",
}
"""The variables that make the portable level, and their values."""

NATIVE_ENV: dict[str, str] = {"MKL_CBWR": "AUTO"}
"""What the native level still sets: MKL's own kernels, but independent of alignment."""

_EXCLUSIVE = {"NPY_ENABLE_CPU_FEATURES": "NPY_DISABLE_CPU_FEATURES"}
"""numpy refuses to start when both of a pair are set: one set by the user keeps ours off."""

VARIABLES = (MODE_VAR, *PORTABLE_ENV, *_EXCLUSIVE.values())
"""Every environment variable that decides the arithmetic of a process."""

_REQUIRED_FLAGS = ("avx2", "fma")
"""The CPU flags (``/proc/cpuinfo``) the portable level needs."""

#: MLflow run tags that say what arithmetic made a run's numbers (see :meth:`Numerics.tags`).
TAG_NUMERICS = "lander.numerics"
TAG_CPU = "lander.cpu"
TAG_SIMD = "lander.simd"
TAG_LIBRARIES = "lander.libraries"


class NumericsError(ValueError):
    """:data:`MODE_VAR` has a value other than those of :data:`MODES`."""


@dataclass(frozen=True)
class Applied:
    """What :func:`apply` did in this process: the mode asked for, the variables it kept
    as the user set them, and why the portable level could not be set, when it could not."""

    mode: str
    kept: tuple[str, ...] = ()
    unavailable: str | None = None
    numpy_first: bool = False
    error: str | None = None
    torch_first: bool = False


_applied: Applied | None = None
_in_force: Numerics | None = None


def _first_processor(cpuinfo: str) -> dict[str, str]:
    """The fields of the first processor's block of a ``/proc/cpuinfo`` text."""
    fields: dict[str, str] = {}
    for line in cpuinfo.splitlines():
        key, sep, value = line.partition(":")
        if not sep:
            if fields:  # the first processor's block is enough
                break
            continue
        fields.setdefault(key.strip(), " ".join(value.split()))
    return fields


def _cpuinfo() -> str | None:
    try:
        return Path("/proc/cpuinfo").read_text()
    except OSError:
        return None


def _non_linux_flags() -> set[str] | None:
    """AVX2 and FMA as the OS reports them where there is no ``/proc/cpuinfo`` (Windows,
    macOS); None where it cannot tell."""
    if sys.platform == "win32":
        try:
            import ctypes

            present = ctypes.windll.kernel32.IsProcessorFeaturePresent  # type: ignore[attr-defined]
            # PF_AVX2_INSTRUCTIONS_AVAILABLE (40); Windows reports no FMA flag of its own,
            # and every CPU with AVX2 has FMA3
            return {"avx2", "fma"} if present(40) else set()
        except (OSError, AttributeError):
            return None
    if sys.platform == "darwin":
        import subprocess

        try:
            done = subprocess.run(
                ["sysctl", "-n", "machdep.cpu.leaf7_features", "machdep.cpu.features"],
                capture_output=True,
                text=True,
                timeout=5,
            )
        except (OSError, subprocess.SubprocessError):
            return None
        words = set(done.stdout.lower().split())
        return {f for f in _REQUIRED_FLAGS if f in words} if done.returncode == 0 else None
    return None


def unavailable() -> str | None:
    """Why this machine has no portable level (None: it has)."""
    arch = platform.machine().lower()
    if arch not in ("x86_64", "amd64"):
        return f"no portable level on {arch or 'this architecture'} (x86-64 only)"
    text = _cpuinfo()
    listed = _first_processor(text).get("flags") if text is not None else None
    flags = set(listed.split()) if listed is not None else _non_linux_flags()
    if flags is None:  # numpy would refuse to start on a CPU without them: keep its own
        return "this CPU's features could not be read"
    missing = [f for f in _REQUIRED_FLAGS if f not in flags]
    return f"this CPU lacks {', '.join(missing).upper()}" if missing else None


def apply(environ: MutableMapping[str, str] | None = None) -> Applied:
    """Set the level :data:`MODE_VAR` asks for in ``environ`` (default: this process's,
    so that every library and child process reads it). Idempotent; never raises. A
    :data:`MODE_VAR` of no known level sets the portable one, warns, and is kept in
    :attr:`Applied.error`, which :func:`check` raises (the ``lander`` command refuses it)."""
    global _applied
    env = os.environ if environ is None else environ
    shown = env.get(MODE_VAR, "")
    mode = shown.strip().lower() or PORTABLE
    error = None
    if mode not in MODES:
        error = f"{MODE_VAR}={shown!r}; allowed: {', '.join(MODES)}"
        mode = PORTABLE
    numpy_first = "numpy" in sys.modules
    torch_first = "torch" in sys.modules
    if mode == NATIVE:
        for key, value in NATIVE_ENV.items():
            env.setdefault(key, value)
        applied = Applied(mode, numpy_first=numpy_first)
    elif (why := unavailable()) is not None:
        applied = Applied(mode, unavailable=why, numpy_first=numpy_first)
    else:
        kept: list[str] = []
        set_now = False
        for key, value in PORTABLE_ENV.items():
            other = _EXCLUSIVE.get(key)
            if key in env or (other is not None and other in env):
                if env.get(key) != value:  # the user's own choice (ours already: no matter)
                    kept.append(key if key in env else str(other))
            else:
                env[key] = value
                set_now = True
        if not set_now and not kept:  # the environment held the level before they loaded
            numpy_first = torch_first = False
        applied = Applied(mode, tuple(kept), numpy_first=numpy_first)
    applied = replace(applied, error=error, torch_first=torch_first)
    if environ is None:
        _applied = applied
        if error is not None:
            warnings.warn(
                f"{error}: computing at the portable level", NumericsWarning, stacklevel=3
            )
        if (numpy_first or torch_first) and mode == PORTABLE and applied.unavailable is None:
            _warn_loaded_first(numpy_first, torch_first)
    return applied


class NumericsWarning(RuntimeWarning):
    """This process computes at another level than the one asked for."""


def _warn_loaded_first(numpy_first: bool, torch_first: bool) -> None:
    """Say once that numpy or torch, loaded before :mod:`lander`, may run at their own
    level in this process (its children, which read the variables, compute at the
    portable one). Pointed at the importing line of the caller."""
    said = []
    level = _numpy_simd() if numpy_first else PORTABLE_ENV["NPY_ENABLE_CPU_FEATURES"]
    if level != PORTABLE_ENV["NPY_ENABLE_CPU_FEATURES"]:
        said.append(f"numpy runs its {level} kernels, not X86_V3")
    if torch_first:
        said.append("torch may have started MKL in another mode than MKL_CBWR=AVX2")
    if not said:
        return  # the variables were in the environment before numpy loaded
    first = " and ".join(n for n, f in (("numpy", numpy_first), ("torch", torch_first)) if f)
    warnings.warn(
        f"{first} loaded before lander, so in this process {'; '.join(said)}: its numbers may "
        "differ on another CPU, and their records say so (import lander first; "
        f"{MODE_VAR}=native asks for the native level and silences this)",
        NumericsWarning,
        stacklevel=4,
    )


def reexec_at_level() -> None:
    """For a script that loads numpy before :mod:`lander` (the benchmarks): start the
    script again, once, with the level's variables set, when its numpy runs at another
    level than the one asked for. A library never calls this; a script calls it first."""
    applied = _applied
    if applied is None or not applied.numpy_first or applied.mode != PORTABLE:
        return
    if applied.unavailable or _numpy_simd() == PORTABLE_ENV["NPY_ENABLE_CPU_FEATURES"]:
        return
    if os.environ.get(_REEXEC_VAR):
        return  # started again already: the level cannot be had (stay, as recorded)
    os.environ[_REEXEC_VAR] = "1"
    sys.stdout.flush()
    sys.stderr.flush()
    os.execv(sys.executable, [sys.executable, *sys.orig_argv[1:]])


_REEXEC_VAR = "LANDER_NUMERICS_REEXEC"


def check() -> None:
    """Raise :class:`NumericsError` (one line) when :data:`MODE_VAR` is not valid."""
    if _applied is not None and _applied.error is not None:
        raise NumericsError(_applied.error)


def ray_env_vars() -> dict[str, str]:
    """The variables a Ray job's workers need to compute at this process's level (for
    ``runtime_env={"env_vars": ...}`` when joining a cluster started elsewhere)."""
    mode = _applied.mode if _applied is not None else os.environ.get(MODE_VAR, PORTABLE)
    # The mode always: a node started with another one would otherwise pass it on.
    return {**describe_environment(), MODE_VAR: mode}


@dataclass(frozen=True)
class CpuId:
    """What identifies a CPU's arithmetic: vendor, family, model, stepping and name."""

    vendor: str
    family: str
    model: str
    stepping: str
    name: str
    arch: str

    def __str__(self) -> str:
        if not self.family:
            return f"{self.name} ({self.arch})"
        return (
            f"{self.name} ({self.vendor} family {self.family} model {self.model} "
            f"stepping {self.stepping})"
        )


def cpu_id(cpuinfo: str | None = None) -> CpuId:
    """This machine's CPU from ``/proc/cpuinfo`` (``cpuinfo``: its text), or what
    :mod:`platform` knows where there is none."""
    fields = _first_processor((_cpuinfo() or "") if cpuinfo is None else cpuinfo)
    name = fields.get("model name") or platform.processor() or platform.machine() or "unknown"
    return CpuId(
        vendor=fields.get("vendor_id", ""),
        family=fields.get("cpu family", ""),
        model=fields.get("model", ""),
        stepping=fields.get("stepping", ""),
        name=name,
        arch=platform.machine(),
    )


@dataclass(frozen=True)
class Numerics:
    """The arithmetic in force in a process, read from the libraries themselves.

    ``mode`` is ``portable`` when every library runs at the portable level, ``native``
    when none was held (opted out, or no portable level on this machine) and ``custom``
    otherwise (a variable set by hand, or numpy loaded before ``lander``)."""

    mode: str
    cpu: str
    numpy_simd: str
    torch_simd: str
    mkl_cbwr: str
    openblas_core: str
    numpy: str
    torch: str
    mkl: str
    note: str
    scipy: str = ""

    def simd(self) -> str:
        return (
            f"numpy {self.numpy_simd}, torch {self.torch_simd}, MKL {self.mkl_cbwr}, "
            f"OpenBLAS {self.openblas_core}"
        )

    def libraries(self) -> str:
        return f"numpy {self.numpy}, torch {self.torch}, MKL {self.mkl}, SciPy {self.scipy}"

    def describe(self) -> str:
        """One line for a provenance: ``portable (numpy X86_V3, ...); numpy 2.4.6, ...``."""
        note = f" ({self.note})" if self.note else ""
        return f"{self.mode}{note}: {self.simd()}; {self.libraries()}"

    def tags(self) -> dict[str, str]:
        """MLflow run tags: the level, the CPU, the kernels and the library versions."""
        return {
            TAG_NUMERICS: self.mode,
            TAG_CPU: self.cpu,
            TAG_SIMD: self.simd(),
            TAG_LIBRARIES: self.libraries(),
        }

    def to_dict(self) -> dict[str, str]:
        return asdict(self)


def _version(package: str) -> str:
    try:
        return metadata.version(package)
    except metadata.PackageNotFoundError:
        return "not installed"


def _numpy_simd() -> str:
    """The highest of numpy's dispatch targets on in this process (or its baseline)."""
    import numpy

    simd = numpy.show_config(mode="dicts").get("SIMD Extensions", {})
    found = list(simd.get("found") or [])
    return found[-1] if found else "+".join(simd.get("baseline") or []) or "baseline"


NOT_LOADED = "not loaded here"
"""What a record says of MKL in a process that has not loaded torch (a study's driver)."""


def _torch_simd(load: bool) -> tuple[str, str]:
    """torch's CPU capability and MKL version; read from torch only where it is loaded
    (or ``load``): otherwise what ATEN_CPU_CAPABILITY will make it."""
    if "torch" not in sys.modules and not load:
        wanted = os.environ.get("ATEN_CPU_CAPABILITY")
        return (f"{wanted.upper()} when it loads" if wanted else "not loaded"), NOT_LOADED
    import torch

    mkl = "none"
    if torch.backends.mkl.is_available():
        shown = torch.__config__.show()
        marker = "Math Kernel Library Version "
        mkl = shown.split(marker, 1)[1].split("-", 1)[0].split()[0] if marker in shown else "yes"
    return str(torch.backends.cpu.get_cpu_capability()), mkl


def _openblas_core() -> str:
    try:
        from threadpoolctl import threadpool_info
    except ImportError:
        return os.environ.get("OPENBLAS_CORETYPE", "?")
    cores = sorted(
        {
            str(info.get("architecture"))
            for info in threadpool_info()
            if info.get("internal_api") == "openblas"
        }
    )
    return "/".join(cores) or "none loaded"


def in_force(load_torch: bool = False) -> Numerics:
    """The arithmetic in force in this process (read once; again once torch has loaded
    when it had not). ``load_torch``: import torch to read its level (a process that trains
    has it loaded anyway)."""
    global _in_force
    check()
    torch_loaded = "torch" in sys.modules or load_torch
    if _in_force is not None and (not torch_loaded or _in_force.mkl != NOT_LOADED):
        return _in_force
    applied = _applied or Applied(os.environ.get(MODE_VAR, PORTABLE))
    numpy_simd = _numpy_simd()
    torch_simd, mkl = _torch_simd(load_torch)
    mkl_cbwr = os.environ.get("MKL_CBWR", "unset")
    if applied.torch_first:  # MKL read the variable when torch first computed, maybe before
        mkl_cbwr = f"{mkl_cbwr}, unless torch computed before lander set it"
    openblas = _openblas_core()
    portable = (
        numpy_simd == PORTABLE_ENV["NPY_ENABLE_CPU_FEATURES"]
        and torch_simd.split()[0] in ("AVX2", "not")
        and mkl_cbwr == PORTABLE_ENV["MKL_CBWR"]
        and openblas in (PORTABLE_ENV["OPENBLAS_CORETYPE"], "none loaded")
    )
    notes = []
    if applied.unavailable:
        notes.append(applied.unavailable)
    if applied.numpy_first and numpy_simd != PORTABLE_ENV["NPY_ENABLE_CPU_FEATURES"]:
        notes.append("numpy was loaded before lander")
    if applied.torch_first:
        notes.append("torch was loaded before lander")
    if applied.kept:
        notes.append(f"{', '.join(applied.kept)} set by hand")
    if applied.mode == NATIVE or applied.unavailable:
        mode = NATIVE
    else:
        mode = PORTABLE if portable and not applied.kept else CUSTOM
    _in_force = Numerics(
        mode=mode,
        cpu=str(cpu_id()),
        numpy_simd=numpy_simd,
        torch_simd=torch_simd,
        mkl_cbwr=mkl_cbwr,
        openblas_core=openblas,
        numpy=_version("numpy"),
        torch=_version("torch"),
        mkl=mkl,
        note="; ".join(notes),
        scipy=_version("scipy"),
    )
    return _in_force


def describe_environment(environ: Mapping[str, str] | None = None) -> dict[str, Any]:
    """The numerics variables of ``environ`` (default: this process's), for a record."""
    env = os.environ if environ is None else environ
    return {k: env[k] for k in VARIABLES if k in env}


__all__ = [
    "CUSTOM",
    "MODES",
    "MODE_VAR",
    "NATIVE",
    "PORTABLE",
    "PORTABLE_ENV",
    "TAG_CPU",
    "TAG_LIBRARIES",
    "TAG_NUMERICS",
    "TAG_SIMD",
    "VARIABLES",
    "Applied",
    "CpuId",
    "Numerics",
    "NumericsError",
    "NumericsWarning",
    "apply",
    "check",
    "cpu_id",
    "describe_environment",
    "in_force",
    "ray_env_vars",
    "reexec_at_level",
    "unavailable",
]
