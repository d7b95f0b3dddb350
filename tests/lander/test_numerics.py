"""The portable arithmetic level (lander.numerics): in force in every process that computes,
hiding the CPU's own dispatch, and recorded.

The decisive test trains the same small DQN run in subprocesses at different dispatch
settings: this CPU's full dispatch held at the portable level by ``lander``, and an AVX2
CPU's native dispatch (this CPU's kernels above AVX2 switched off by hand). Both must give
the same numbers bit for bit; and this CPU's native dispatch, where it has kernels above
AVX2, must not (else the comparison would prove nothing).
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path
from typing import Any

import pytest

from lander import numerics

ROOT = Path(__file__).resolve().parents[2]
MAKER = ROOT / "tests" / "data" / "dqn_regression_v1" / "make_fixture.py"
LANDER = Path(sys.executable).parent / "lander"
#: What the tests clear so that a subprocess starts as on a machine nobody configured
#: (OPENBLAS_* stay as the machine has them: they keep old OpenBLAS builds correct).
CLEARED = tuple(v for v in numerics.VARIABLES if not v.startswith("OPENBLAS_"))

needs_portable = pytest.mark.skipif(
    numerics.unavailable() is not None, reason=f"{numerics.unavailable()}"
)

TRAIN = """
import lander  # first, as the product's entry points do
import importlib.util, json, sys
from lander import numerics
spec = importlib.util.spec_from_file_location("make_fixture", sys.argv[1])
maker = importlib.util.module_from_spec(spec)
spec.loader.exec_module(maker)
import torch
torch.set_num_threads(1)
trainer = maker.make_trainer("small", None)
trainer.run()
level = numerics.in_force(load_torch=True)
print(json.dumps({"fingerprint": maker.fingerprint(trainer), "numerics": level.to_dict()}))
"""

ABOVE = """
import json, numpy
found = numpy.show_config(mode="dicts")["SIMD Extensions"]["found"]
print(json.dumps(found[found.index("X86_V3") + 1:] if "X86_V3" in found else []))
"""


def clean_env(**extra: str) -> dict[str, str]:
    env = {k: v for k, v in os.environ.items() if k not in CLEARED}
    return {**env, **extra}


def python(code: str, *args: str, env: dict[str, str]) -> Any:
    done = subprocess.run(
        [sys.executable, "-c", code, *args],
        env=env,
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert done.returncode == 0, done.stderr[-3000:]
    return json.loads(done.stdout.strip().splitlines()[-1])


def native_dispatch_above_avx2() -> list[str]:
    """numpy's dispatch targets above X86_V3 that this CPU runs when nobody holds it."""
    return list(python(ABOVE, env=clean_env(LANDER_NUMERICS="native")))


@pytest.fixture(scope="module")
def runs() -> dict[str, dict[str, Any]]:
    above = native_dispatch_above_avx2()
    as_avx2_cpu = {
        numerics.MODE_VAR: "native",
        "ATEN_CPU_CAPABILITY": "avx2",  # torch's own choice on an AVX2 CPU
        **({"NPY_DISABLE_CPU_FEATURES": " ".join(above)} if above else {}),
    }
    return {
        "portable": python(TRAIN, str(MAKER), env=clean_env()),
        "avx2 cpu": python(TRAIN, str(MAKER), env=clean_env(**as_avx2_cpu)),
        "native": python(TRAIN, str(MAKER), env=clean_env(LANDER_NUMERICS="native")),
        "above": {"targets": above},
    }


@needs_portable
def test_the_cpus_own_dispatch_and_an_avx2_cpus_give_the_same_numbers(runs) -> None:
    portable, avx2 = runs["portable"], runs["avx2 cpu"]
    assert portable["numerics"]["mode"] == numerics.PORTABLE, portable["numerics"]
    assert portable["numerics"]["numpy_simd"] == "X86_V3"
    assert portable["numerics"]["torch_simd"] == "AVX2"
    assert avx2["numerics"]["numpy_simd"] == "X86_V3", avx2["numerics"]
    assert portable["fingerprint"] == avx2["fingerprint"]


@needs_portable
def test_this_cpus_native_dispatch_would_change_the_numbers(runs) -> None:
    """The comparison above can fail: without the level, this CPU's kernels above AVX2
    give other numbers (so the level hides something real)."""
    above = runs["above"]["targets"]
    if not above:
        pytest.skip("this CPU has no numpy kernels above AVX2: nothing for the level to hide")
    native = runs["native"]
    assert native["numerics"]["mode"] == numerics.NATIVE
    assert native["numerics"]["numpy_simd"] == above[-1]
    assert native["fingerprint"] != runs["portable"]["fingerprint"]


@needs_portable
def test_the_suite_computes_at_the_portable_level() -> None:
    if os.environ.get(numerics.MODE_VAR) == numerics.NATIVE:
        pytest.skip("LANDER_NUMERICS=native was asked for")
    level = numerics.in_force(load_torch=True)
    assert (level.mode, level.numpy_simd, level.torch_simd) == ("portable", "X86_V3", "AVX2")
    assert level.mkl_cbwr == "AVX2" and level.openblas_core == "Haswell"


# ------------------------------------------------------------------ apply, by environment


@needs_portable
def test_apply_sets_every_variable_of_the_level_on_a_bare_environment() -> None:
    env: dict[str, str] = {}
    applied = numerics.apply(env)
    assert env == {
        "NPY_ENABLE_CPU_FEATURES": "X86_V3",
        "ATEN_CPU_CAPABILITY": "avx2",
        "MKL_CBWR": "AVX2",
        "ONEDNN_MAX_CPU_ISA": "AVX2",
        "OPENBLAS_CORETYPE": "Haswell",
        "OPENBLAS_NUM_THREADS": "1",
    }
    assert applied.kept == () and applied.error is None


@needs_portable
def test_openblas_computes_in_one_thread_at_the_level() -> None:
    """Its split of a product among threads changes the rounding (measured: a 32 x 300 x
    200 float32 product on 1 and 2 threads differs), so the bits would follow the cores."""
    import numpy  # noqa: F401  (its OpenBLAS)
    from threadpoolctl import threadpool_info

    counts = {i["num_threads"] for i in threadpool_info() if i["internal_api"] == "openblas"}
    assert counts == {1}


@needs_portable
def test_a_variable_set_by_hand_is_kept_and_named() -> None:
    env = {"MKL_CBWR": "COMPATIBLE", "NPY_DISABLE_CPU_FEATURES": "X86_V4"}
    applied = numerics.apply(env)
    assert env["MKL_CBWR"] == "COMPATIBLE"
    assert "NPY_ENABLE_CPU_FEATURES" not in env  # numpy refuses both at once
    assert set(applied.kept) == {"MKL_CBWR", "NPY_DISABLE_CPU_FEATURES"}
    # the machine's own OPENBLAS_CORETYPE=Haswell is the level's value: not "by hand"
    assert numerics.apply({"OPENBLAS_CORETYPE": "Haswell"}).kept == ()


def test_native_sets_only_mkls_alignment_independence() -> None:
    env = {"LANDER_NUMERICS": "Native"}
    numerics.apply(env)
    assert env == {"LANDER_NUMERICS": "Native", "MKL_CBWR": "AUTO"}


def test_an_unknown_level_is_refused_in_one_line_by_the_command() -> None:
    env = clean_env(LANDER_NUMERICS="fast")
    done = subprocess.run(
        [str(LANDER), "numerics"], env=env, capture_output=True, text=True, timeout=120
    )
    assert done.returncode == 2
    assert done.stderr.strip() == (
        "lander numerics: error: LANDER_NUMERICS='fast'; allowed: portable, native"
    )


# ------------------------------------------------------------- the command and the records


@needs_portable
def test_lander_numerics_shows_the_level_and_runs_a_command_at_it() -> None:
    """``lander numerics`` as the README shows it, from a shell nobody configured."""
    shown = subprocess.run(
        [str(LANDER), "numerics"], env=clean_env(), capture_output=True, text=True, timeout=120
    )
    assert shown.returncode == 0, shown.stderr
    lines = dict(line.split(":", 1) for line in shown.stdout.splitlines())
    assert lines["level"].strip() == "portable"
    assert lines["kernels"].strip().startswith("numpy X86_V3, torch AVX2, MKL AVX2")
    assert "family" in lines["cpu"]
    script = "import numpy; print(numpy.show_config(mode='dicts')['SIMD Extensions']['found'])"
    ran = subprocess.run(
        [str(LANDER), "numerics", "--", sys.executable, "-c", script],
        env=clean_env(),
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert ran.returncode == 0 and ran.stdout.strip() == "['X86_V3']", ran.stderr
    missing = subprocess.run(
        [str(LANDER), "numerics", "--", "no-such-command-here"],
        env=clean_env(),
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert missing.returncode == 127
    assert missing.stderr.strip() == "lander numerics: no-such-command-here: command not found"


def test_a_process_that_loaded_numpy_first_is_told_and_recorded_so() -> None:
    code = (
        "import warnings, json, numpy\n"
        "with warnings.catch_warnings(record=True) as w:\n"
        "    warnings.simplefilter('always')\n"
        "    import lander\n"
        "from lander import numerics\n"
        "print(json.dumps([[str(x.message) for x in w], numerics.in_force().to_dict()]))\n"
    )
    said, level = python(code, env=clean_env())
    if numerics.unavailable() is not None or not native_dispatch_above_avx2():
        assert said == []  # numpy's own level is X86_V3 here: nothing to say
        return
    assert len(said) == 1 and "numpy loaded before lander" in said[0], said
    assert level["mode"] == numerics.CUSTOM and "numpy was loaded before" in level["note"]


@needs_portable
def test_a_misspelled_level_warns_and_computes_at_the_portable_level() -> None:
    code = (
        "import warnings, json\n"
        "with warnings.catch_warnings(record=True) as w:\n"
        "    warnings.simplefilter('always')\n"
        "    import lander\n"
        "import numpy\n"
        "found = numpy.show_config(mode='dicts')['SIMD Extensions']['found']\n"
        "print(json.dumps([[str(x.message) for x in w], found]))\n"
    )
    said, found = python(code, env=clean_env(LANDER_NUMERICS="portabel"))
    assert said == ["LANDER_NUMERICS='portabel'; allowed: portable, native: computing at the "
                    "portable level"]  # fmt: skip
    assert found == ["X86_V3"]


def test_the_cpu_is_named_by_vendor_family_model_and_stepping() -> None:
    text = (
        "processor\t: 0\nvendor_id\t: AuthenticAMD\ncpu family\t: 26\nmodel\t\t: 2\n"
        "model name\t: AMD EPYC\nstepping\t: 1\nflags\t\t: fpu avx2 fma\n\n"
        "processor\t: 1\nvendor_id\t: AuthenticAMD\ncpu family\t: 25\n"
    )
    assert str(numerics.cpu_id(text)) == "AMD EPYC (AuthenticAMD family 26 model 2 stepping 1)"
