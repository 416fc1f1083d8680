"""Plant wrapper: names, status checks, agreement with the hand-written physics, reset, state."""

from __future__ import annotations

import ctypes

import numpy as np
import pytest

from ratetable.errors import FmuError
from ratetable.plant import Plant
from _support import physics

INPUTS = ["v_cmd", "tau_dist", "n_enc", "n_gyro", "n_at", "n_ac"]
OUTPUTS = ["phi", "w", "a", "i_motor", "enc_phi", "gyro_w", "acc_t", "acc_c"]


@pytest.fixture(scope="module")
def plant(table_fmu):
    with Plant(table_fmu) as p:
        yield p


def test_interface_names_are_the_contract(plant):
    assert plant.input_names == INPUTS
    assert plant.output_names == OUTPUTS
    assert plant.state_names == list(physics.STATE_NAMES)
    assert {"J", "R", "L", "kt", "ke", "b_g", "M_g", "enc_A[1]"} <= set(plant.parameter_names)


def test_derivatives_and_outputs_equal_the_hand_written_physics(plant):
    rng = np.random.default_rng(3)
    params = dict(plant.default_parameters)
    for k in range(1, 5):
        params[f"enc_A[{k}]"], params[f"enc_B[{k}]"] = 1e-5 * k, -2e-5 * k
    params.update(M_g=1.001, b_g=1e-5, mis_g=0.01, M_t=1.002, K_t=0.99, b_t=1e-4, M_c=0.998, K_c=1.01, b_c=-1e-4)
    plant.reset(params)
    worst = 0.0
    for _ in range(40):
        x = rng.normal(size=3) * [3.0, 0.05, 2.0] * [1, rng.choice([1e-2, 1, 10]), 1]
        u = dict(zip(INPUTS, rng.normal(size=6) * [30, 0.1, 1e-5, 1e-5, 1e-4, 1e-4]))
        plant.fmu.set_x(x)
        plant.set_inputs(u)
        d, y = plant.fmu.derivatives(), plant.outputs()
        d_ref, y_ref = physics.rhs(x, u, params), physics.outputs(x, u, params)
        worst = max(worst, np.max(np.abs(d - d_ref) / np.abs(d_ref)),
                    max(abs(y[n] - y_ref[n]) / abs(y_ref[n]) for n in OUTPUTS))
    plant.reset({})
    assert worst < 1e-13


def test_fmi_status_is_checked_and_named(plant):
    vr = (ctypes.c_uint32 * 1)(plant.fmu.variables["v_cmd"].vr)
    vals = (ctypes.c_double * 2)(1.0, 2.0)
    # one value reference but two values: the FMU returns fmi3Fatal
    with pytest.raises(FmuError, match=r"fmi3SetFloat64 failed with status 4 \(Fatal\)"):
        plant.fmu.call("fmi3SetFloat64", vr, 1, vals, 2)


def test_unknown_names_are_rejected_with_the_name(plant):
    with pytest.raises(FmuError, match="'v_command' is not an input"):
        plant.set_inputs(v_command=1.0)
    with pytest.raises(FmuError, match="'Jay' is not a parameter"):
        plant.reset({"Jay": 1.0})
    with pytest.raises(FmuError, match="no Float64 variable 'nope'"):
        plant.get("nope")


def _run(plant, n=150, dt=1e-3):
    out = []
    for k in range(n):
        plant.set_inputs(v_cmd=2.0 * np.sin(20 * k * dt), n_enc=1e-6 * k)
        out.append(list(plant.outputs().values()))
        plant.step(dt)
    return np.array(out), plant.x


def test_reset_reruns_identically_without_re_extraction(plant):
    unzip = plant.fmu._unzip
    plant.reset({})
    a, xa = _run(plant)
    plant.reset()
    b, xb = _run(plant)
    assert plant.fmu._unzip == unzip
    assert np.array_equal(a, b) and np.array_equal(xa, xb)
    assert abs(xa[1]) > 1e-3  # it moved


def test_parameter_overrides_apply_and_persist_over_reset(plant):
    plant.reset({"J": 2.0, "T_C": 0.0})
    assert plant.parameters["J"] == 2.0
    plant.reset()
    assert plant.parameters["J"] == 2.0
    plant.reset({})
    assert plant.parameters["J"] == plant.default_parameters["J"]


@pytest.mark.parametrize("solver", ["rk4", "cvode"])
def test_state_save_restore_continues_exactly(table_fmu, solver):
    dt, n = 1e-3, 60
    with Plant(table_fmu, solver=solver, parameters={"J": 0.4}) as p, \
            Plant(table_fmu, solver=solver) as q:
        p.set_inputs(v_cmd=1.5)
        for _ in range(n):
            p.step(dt)
        saved = p.get_state()
        for _ in range(n):
            p.step(dt)
        q.set_state(saved)  # another instance continues from the snapshot
        for _ in range(n):
            q.step(dt)
        assert q.parameters["J"] == 0.4 and q.inputs["v_cmd"] == 1.5
        assert q.time == pytest.approx(p.time, abs=1e-15)
        np.testing.assert_allclose(q.x, p.x, rtol=1e-13, atol=0)
