"""The comparison experiments run end to end and write the JSON their issues name."""

import json
import os
import subprocess
import sys

import numpy as np
import pytest

from gdmp_jax.demos import make_demo
from test_comparisons import EXPECTED_FIG09, EXPECTED_FIG19  # the tables measured on the embedded demonstrations

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def run_script(name, tmp_path, *args):
    env = {**os.environ, "GDMP_RESULTS": str(tmp_path)}
    out = subprocess.run([sys.executable, os.path.join(ROOT, "experiments", name), "--out", str(tmp_path), *args],
                         capture_output=True, text=True, env=env, timeout=900)
    assert out.returncode == 0, out.stderr[-2000:]


def test_fig09_measures_every_method_and_derives_its_table(tmp_path):
    run_script("fig09_min_time_comparison.py", tmp_path)
    result = json.loads((tmp_path / "fig09.json").read_text())
    assert result["T_star"] > 0 and set(result["limits"]) == {"task_vmax", "task_amax"}
    # one task: T_f and every entry are measured to the demonstration's final point
    assert np.allclose(result["goal"], make_demo("insertion").y[-1])
    assert result["methods"]["gdmp"]["T_f"] is not None  # inf is written as null
    keys = {"T_f", "max_speed_ratio", "max_acc_ratio", "path_rms_m", "path_max_m"}
    assert {"gdmp", "dmp", "tcdmp", "rdmp", "dmp_p"} <= set(result["methods"])
    for name, m in result["methods"].items():
        assert keys <= set(m), name
        row = result["table"][name]
        assert row["constraint satisfaction"] == (max(m["max_speed_ratio"], m["max_acc_ratio"]) <= 1.02)
        assert row["trajectory reproduction"] == (m["path_max_m"] <= 5e-3)
    assert max(result["methods"]["gdmp"]["max_speed_ratio"], result["methods"]["gdmp"]["max_acc_ratio"]) <= 1.02
    assert result["methods"]["dmp"]["max_speed_ratio"] > 1.5  # the time-scaled DMP ignores the limits
    for png in ("fig09a_paths.png", "fig09b_z_profiles.png", "fig09c_table.png"):
        assert (tmp_path / png).stat().st_size > 0
    assert {name: tuple(row.values()) for name, row in result["table"].items()} == EXPECTED_FIG09


@pytest.mark.parametrize("robot", ["ideal"])
def test_fig18_writes_fig19_for_every_method(tmp_path, robot):
    run_script("fig18_insertion.py", tmp_path, "--robot", robot)
    result = json.loads((tmp_path / "fig19.json").read_text())
    keys = {"completed_fraction", "error_mean_m", "normal_force_mean_N", "completion_time_s", "reversible"}
    assert {"gdmp", "rdmp", "ssdmp", "aldmp"} <= set(result["methods"])
    for name, m in result["methods"].items():
        assert keys <= set(m), name
    assert result["methods"]["gdmp"]["completed_fraction"] == 1.0 and result["methods"]["gdmp"]["reversible"]
    assert result["methods"]["rdmp"]["completed_fraction"] == 0.0
    for name, row in result["table"].items():  # Fig. 19b, derived from the metrics
        assert row["task completion"] == (result["methods"][name]["completed_fraction"] >= 0.75), name
        assert row["reversibility"] == result["methods"][name]["reversible"], name
    assert {name: tuple(row.values()) for name, row in result["table"].items()} == EXPECTED_FIG19


def test_fig20_welding_guides_the_erring_hand(tmp_path):
    run_script("fig20_welding.py", tmp_path, "--duration", "12")
    methods = json.loads((tmp_path / "fig20.json").read_text())["methods"]
    assert set(methods) == {"gc", "dmp", "gdmp"} and all(m["finite"] for m in methods.values())
    # the fixture keeps the hand nearer the seam than gravity compensation, at a fraction of the
    # force the classical DMP's own clock costs (Sect. 7.4, Fig. 20b third row)
    assert methods["gdmp"]["error_mean_m"] < methods["gc"]["error_mean_m"]
    assert methods["gdmp"]["force_mean_N"] < 0.2 * methods["dmp"]["force_mean_N"]
    result = json.loads((tmp_path / "fig20.json").read_text())
    assert all(result["table"].values()) and np.allclose(result["goal"], make_demo("welding", tremor=0.0).y[-1])


def test_fig16_mjx_identifies_the_panda_and_compares_the_maps(tmp_path):
    pytest.importorskip("mujoco.mjx")
    run_script("fig16_mjx.py", tmp_path, "--n", "3", "--duration", "4")
    result = json.loads((tmp_path / "fig16_mjx.json").read_text())
    ident = result["identification"]
    # the torque arm (#25 part 3): its phase falls with frequency, an equivalent delay of 5-15 ms
    # over 5-40 rad/s and no gain peak above 1.1
    assert ident["robot"] == "panda" and all(a > b for a, b in zip(ident["phase_deg"], ident["phase_deg"][1:]))
    assert all(0.005 <= d <= 0.015 for w, d in zip(ident["frequencies_rad_s"], ident["equivalent_delay_s"]) if w <= 40)
    assert max(ident["gain"]) <= 1.1 and ident["lag_model"]["tau_s"] > 0
    # the position arm, identified alongside, lags tens of ms
    assert ident["compared"]["panda-position"]["equivalent_delay_s"][1] > 0.02
    for model in ("eq41_equivalent_delay", "lag_model", "compliant_loop_equivalent_delay"):
        assert 0.0 <= result[model]["agreement_with_mjx"] <= 1.0
    assert result["loops"] == 9 and (tmp_path / "fig16_mjx.png").stat().st_size > 0


def test_bench_closed_loop_compares_the_fused_kernel_and_warp_and_writes_its_json(tmp_path):
    """bench_closed_loop.py --fused-batches / --mjx-impls on the CPU (the kernel interpreted,
    Warp on its CPU backend): its float64 comparison finds the kernel equal to the scan on every
    loop, it counts the kernel's operations, and it records the Warp loop against the JAX one."""
    pytest.importorskip("warp", reason="--mjx-impls warp needs warp-lang (the test extra installs it)")
    env = {**os.environ, "GDMP_RESULTS": str(tmp_path), "GDMP_GIT_COMMIT": "test"}
    out = subprocess.run([sys.executable, os.path.join(ROOT, "experiments", "bench_closed_loop.py"), "--batches",
                          "--fused-batches", "8", "--steps", "600", "--block", "8", "--mjx-batches", "2",
                          "--mjx-steps", "100", "--mjx-impls", "jax", "warp", "--tag", "_test"],
                         capture_output=True, text=True, env=env, timeout=900)
    assert out.returncode == 0, out.stderr[-2000:]
    result = json.loads((tmp_path / "bench_closed_loop_cpu_test.json").read_text())
    assert result["git_commit"] == "test" and "--fused-batches" in result["command"]
    ops = result["fused"]["ops_per_step"]
    assert ops["loads"] == 18 and ops["stores"] == 6 and ops["arithmetic"] > 300 and ops["transcendental"] >= 20
    row = result["fused"]["batches"]["8"]
    assert row["agreement"]["finite_flags_agree"] == 1.0 and row["agreement"]["share_all_metrics_within_tol"] == 1.0
    assert row["fused_steps_per_s"] > 0 and row["ratio"] > 0
    assert 0 < row["roofline"]["compute_bound_steps_per_s"] < row["roofline"]["hbm_bound_steps_per_s"]
    warp = result["mjx"]["warp_solver_off"]["2"]
    assert warp["loop_speedup"] > 0 and warp["agreement_1e-3"]["share_all_metrics_within_tol"] == 1.0
