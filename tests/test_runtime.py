"""jaxtrail.runtime: which XLA:CPU flags ``import jaxtrail`` sets, and when it leaves XLA_FLAGS alone."""

import os
import subprocess
import sys

import pytest

from jaxtrail import runtime

FLAG = runtime.CPU_FLAGS[0]


def test_flags_are_appended_on_a_tested_jaxlib():
    assert runtime.flags_for("", version=(0, 10, 2)) == FLAG
    assert runtime.flags_for(" --xla_force_host_platform_device_count=4 ", version=(0, 9, 0)) == (
        f"--xla_force_host_platform_device_count=4 {FLAG}")


def test_flags_are_left_alone_when_told_or_unknown():
    assert runtime.flags_for("", version=(0, 8, 3)) == ""  # the flag does not exist there
    assert runtime.flags_for("", version=(0, 11, 0)) == ""  # not measured: XLA aborts on unknown flags
    assert runtime.flags_for("", version=(0, 10, 2), opt_out="0") == ""
    mine = "--xla_cpu_experimental_ynn_fusion_type=individual_dot"
    assert runtime.flags_for(mine, version=(0, 10, 2)) == mine  # the user's own choice wins


def test_apply_changes_the_given_environment_once():
    environ = {}
    changed = runtime.apply(environ)
    assert changed == runtime.supported()
    if changed:
        assert environ["XLA_FLAGS"] == FLAG
        assert runtime.apply(environ) is False and environ["XLA_FLAGS"] == FLAG


@pytest.mark.slow
def test_import_sets_the_flags_before_jax_starts():
    code = ("import os, jaxtrail, jax.numpy as jnp; jnp.zeros(1).block_until_ready(); "
            "from jaxtrail import runtime; print(os.environ.get('XLA_FLAGS', ''), runtime.active(), "
            "runtime.started_before())")
    env = {k: v for k, v in os.environ.items() if k not in ("XLA_FLAGS", runtime.OPT_OUT)}
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, check=True)
    assert out.stdout.split()[-1] == "False"
    if runtime.supported():
        assert FLAG in out.stdout and out.stdout.split()[-2] == "True"
    opt_out = subprocess.run([sys.executable, "-c", code], env={**env, runtime.OPT_OUT: "0"},
                             capture_output=True, text=True, check=True)
    assert FLAG not in opt_out.stdout and opt_out.stdout.split()[-2] == "False"


def test_flags_added_after_jax_started_are_reported_inactive():
    code = ("import jax.numpy as jnp; jnp.zeros(1).block_until_ready(); "
            "from jaxtrail import runtime; print(runtime.started_before(), runtime.active())")
    env = {k: v for k, v in os.environ.items() if k not in ("XLA_FLAGS", runtime.OPT_OUT)}
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, check=True)
    assert out.stdout.split() == ["True", "False"]
