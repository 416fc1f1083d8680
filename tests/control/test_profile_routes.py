"""``ratetable run`` with a profile file flies the same trajectory as the Python API.

Two routes to one law on one profile CSV:

* ``run``: a run config ``[controller]`` (the gains ``ratetable design``
  writes, :func:`ratetable.control.report.write_gains`) plus ``[reference]
  profile = "<csv>"``, through :func:`ratetable.compose.run_job` (the
  reference it builds is :class:`ratetable.loop.ProfileReference`);
* Python: :func:`ratetable.control.make_controller` with the same
  ``[controller]`` table and :meth:`ratetable.profiles.Profile.from_csv` of
  the same file, on its own :class:`ratetable.plant.Plant` and
  :class:`ratetable.loop.LoopRunner`.

Sensors off, so both are deterministic: the rate trajectories must agree to
1e-9 relative (the two interpolate the same nodes by the same formulas; only
rounding may differ), for every designed law in both modes.  The profile is a
2 Hz sine of 20 deg/s peak with nodes every 2.5 ms (not on the 1 ms loop
grid, so the interpolation between nodes is exercised), ``phi_ref`` its
exact integral and ``v_ff`` the model's inverse dynamics.

Before the fix, ``run``'s reference had no ``phi_ref`` and no ``a_ref``: the
position modes integrated ``w_ref`` by a left rectangle sum (the reference
angle lagging by dt/2) and the LQR's current reference lacked ``J a_ref``;
PI/PID position and LQR rate/position failed here (the issue's 2 Hz case:
283 deg/h RMS via ``run`` against 11.3 deg/h, now 11.3 both).
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from ratetable.config.loader import load_config
from ratetable.control import design, make_controller
from ratetable.control.report import write_gains
from ratetable.loop import LoopRunner
from ratetable.plant import Plant
from ratetable.source import FmuTable
from ratetable.profiles import Profile
from ratetable.compose import run_job

A, F, T_END, H = math.radians(20.0), 2.0, 1.5, 2.5e-3
LAWS = [("pi", "rate"), ("pi", "position"), ("pid", "rate"), ("pid", "position"), ("lqr", "rate"), ("lqr", "position")]


@pytest.fixture(scope="module")
def profile_csv(tmp_path_factory):
    from ratetable.profiles import SymbolicPlant
    from ratetable.profiles.inverse import inverse_dynamics

    om = 2 * math.pi * F
    t = np.arange(0.0, T_END + H / 2, H)
    # w = A/2 (1 - cos om t): starts at rest with a = 0
    w = 0.5 * A * (1 - np.cos(om * t))
    phi = 0.5 * A * (t - np.sin(om * t) / om)
    a = 0.5 * A * om * np.sin(om * t)
    j = 0.5 * A * om * om * np.cos(om * t)
    v = inverse_dynamics(SymbolicPlant.from_model(), phi, w, a, j).v
    path = tmp_path_factory.mktemp("prof") / "sine.csv"
    Profile(t, phi, w, a, v).to_csv(path)
    return path


@pytest.mark.parametrize("kind, mode", LAWS)
def test_run_with_profile_file_equals_python_api(tmp_path, table_fmu, profile_csv, kind, mode):
    d = design(kind, rate=0.5 * A, bandwidth_hz=20.0, mode=mode, feedback="w",
               **({"angle_feedback": "phi"} if mode == "position" else {}))
    gains = write_gains(d.to_config(), tmp_path / "controller.toml")
    cfg_file = tmp_path / "run.toml"
    cfg_file.write_text(gains.read_text() + f'[run]\nname = "routes"\nplots = false\n[sensors]\nenabled = false\n'
                                            f'[reference]\nprofile = "{profile_csv.as_posix()}"\n')
    cfg = load_config(cfg_file)
    rec_run = run_job(cfg, tmp_path / "runs", progress=False, fmu_path=table_fmu).recording.recording()

    law = {k: v for k, v in cfg.controller.items() if v is not None}
    ctl = make_controller(law, Profile.from_csv(profile_csv), rate=cfg.loop["rate"], feedback=cfg.loop["feedback"])
    with Plant(table_fmu) as plant:
        rec_py = LoopRunner(FmuTable(plant), ctl, rate=cfg.loop["rate"]).run(T_END)

    np.testing.assert_array_equal(rec_run.t, rec_py.t)
    np.testing.assert_allclose(rec_run["w_ref"], rec_py["w_ref"], rtol=0, atol=1e-9 * A)
    scale = np.max(np.abs(rec_py["w"]))
    np.testing.assert_allclose(rec_run["w"], rec_py["w"], rtol=0, atol=1e-9 * scale)
    np.testing.assert_allclose(rec_run["phi"], rec_py["phi"], rtol=0, atol=1e-9 * np.max(np.abs(rec_py["phi"])))
    # and the law tracks: settled RMS rate error / A measured 1.2e-4 (built-in PI, v_ff without lead)
    # and 1.5e-6 .. 3.5e-6 (the designed laws); a sanity bound well above those
    settled = rec_py.t >= 0.5
    rms = float(np.sqrt(np.mean((rec_py["w"] - rec_py["w_ref"])[settled] ** 2)))
    assert rms < 1e-3 * A, rms / A


def test_profile_reference_samples_as_profile(profile_csv):
    """ProfileReference.sample equals Profile.__call__ at node, between-node and outside times."""
    from ratetable.loop import ProfileReference

    prof, ref = Profile.from_csv(profile_csv), ProfileReference.from_csv(profile_csv)
    rng = np.random.default_rng(1)
    ts = np.concatenate([[-0.1, 0.0, prof.t[1], prof.t[-1], T_END + 0.2], rng.uniform(0, T_END, 200)])
    for t in ts:
        np.testing.assert_allclose(ref.sample(float(t)), tuple(prof(float(t))), rtol=1e-14, atol=1e-15)


def test_profile_reference_without_angle_integrates_the_rate():
    """Without phi_ref the node angles are the exact integral of the Hermite rate (cubic: Simpson is exact)."""
    from scipy.integrate import quad

    from ratetable.loop import ProfileReference

    t = np.array([0.0, 0.3, 0.7, 1.0])
    w, a = np.array([0.0, 0.4, -0.2, 0.1]), np.array([1.0, -0.5, 2.0, 0.0])
    ref = ProfileReference(t, w, a_ref=a)
    for k in range(1, t.size):
        expect = sum(quad(lambda s: ref.sample(s)[1], t[i], t[i + 1])[0] for i in range(k))
        assert ref.sample(float(t[k]))[0] == pytest.approx(expect, rel=1e-12, abs=1e-15)
