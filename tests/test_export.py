"""`frictune export`: the C99 controller is the Python sampled controller (issue 17).

The export is compiled with the system C compiler under ``-std=c99 -Wall -Wextra -Werror
-pedantic -O2`` and driven through ctypes: on the readings of sampled closed-loop runs it
gives the torques of :class:`frictune.model.sampling.SampledController` to 1e-12 relative, for
both schemes, with and without delay; in closed loop with the exact sampled plant it
reproduces the sampled verification's metrics.
"""

import ctypes
import math
import shutil
import subprocess

import numpy as np
import pandas as pd
import pytest

from frictune.cli import main
from frictune.codegen.export import export_gains
from frictune.model.friction import Friction
from frictune.simulation.metrics import step_metrics
from frictune.model.sampling import SampledController, Sampling
from frictune.model.schemes import Indri, Mallon, Plant
from frictune.simulation.simulate import simulate, simulate_held

CC = shutil.which("cc")
pytestmark = pytest.mark.skipif(CC is None, reason="needs a C compiler (cc)")
CFLAGS = ["-std=c99", "-Wall", "-Wextra", "-Werror", "-pedantic", "-O2"]
FRICTION = Friction.preset("table1")
S16 = {"Ts": 1e-3, "counts": 65536, "resolution": None, "delay": 0, "velocity_filter": None, "observer": "exact"}
#: the demo's tuned gains for the 1 kHz, 16-bit drive, rounded
MALLON = Mallon(2.3445, 0.30565, 585.11, Jhat=0.026, bhat=0.0809)
INDRI = Indri(76.176, 14.436, 52.128, Jhat=0.026)


def gains_doc(scheme, horizon=1.5, **sampling):
    """A GAINS.json document as tune writes it (no tuning needed to test the export)."""
    return {**scheme.to_dict(), "friction": FRICTION.to_dict(),
            "task": {"inertias": [0.026], "step": 1.0, "directions": [1.0, -1.0], "verify_horizon": horizon,
                     "spec": {"final_error": 1e-3}, "sampling": {**S16, **sampling}}}


class Compiled:
    """An export compiled into a shared library, called through ctypes."""

    def __init__(self, res, tmp):
        tmp.mkdir(exist_ok=True)
        out = res.write(tmp / "export")
        src = out / f"{res.name}.c"
        proc = subprocess.run([CC, *CFLAGS, "-c", str(src), "-o", str(tmp / "o.o")], capture_output=True, text=True)
        assert proc.returncode == 0 and proc.stderr == "", proc.stderr  # warning-free under -Werror
        lib = tmp / f"lib{res.name}.so"
        subprocess.run([CC, *CFLAGS, "-fPIC", "-shared", str(src), "-o", str(lib), "-lm"], check=True)
        self.lib = ctypes.CDLL(str(lib))
        self._step = getattr(self.lib, f"{res.name}_step")
        self._step.restype, self._step.argtypes = ctypes.c_double, [ctypes.c_void_p, ctypes.c_double, ctypes.c_double]
        self._init = getattr(self.lib, f"{res.name}_init")
        self._init.restype, self._init.argtypes = None, [ctypes.c_void_p, ctypes.c_double]
        size = getattr(self.lib, f"{res.name}_state_size")()
        self.state = ctypes.create_string_buffer(size)
        self.vectors = pd.read_csv(out / "test_vectors.csv")

    def init(self, q0):
        self._init(self.state, q0)

    def step(self, q_ref, q_meas):
        return self._step(self.state, q_ref, q_meas)


def _rel(a, b):
    a, b = np.asarray(a, float), np.asarray(b, float)
    return np.where(a == b, 0.0, np.abs(a - b) / np.maximum(np.abs(b), 1e-300))


CASES = {
    "mallon-standstill-delay0": (MALLON, "auto", {}),
    "mallon-exact-delay1": (MALLON, None, {"delay": 1}),
    "indri-delay0": (INDRI, None, {}),
    "indri-filter-delay1": (INDRI, None, {"delay": 1, "velocity_filter": 150.0}),
    "mallon-standstill-delay3": (MALLON, "auto", {"delay": 3}),
}


@pytest.mark.parametrize("case", list(CASES))
def test_compiled_export_matches_the_python_sampled_controller(case, tmp_path):
    scheme, standstill, over = CASES[case]
    res = export_gains(gains_doc(scheme, **over), standstill=standstill)
    c = Compiled(res, tmp_path)
    v = c.vectors
    assert v.run.nunique() == 2 and len(v) == 3000 and (v.tau > 0.1).any() and (v.tau < -0.1).any()
    sampling, sch = res.sampling, res.scheme
    assert sampling.delay == over.get("delay", 0)
    worst = 0.0
    for run, g in v.groupby("run"):
        qr = float(g.q_ref.iloc[0])
        # the Python controller, fed the same readings (q_meas = floor(q/res) res is a fixed point
        # of that floor only because the reading is passed, never re-quantised)
        py = SampledController(sch, sampling, 0.0, qr)
        ref = np.array([float(py.step(m)) for m in g.q_meas])
        np.testing.assert_array_equal(ref, g.tau.to_numpy())  # the vectors are that controller's
        c.init(float(g.q_meas.iloc[0]))
        out = np.array([c.step(qr, m) for m in g.q_meas])
        worst = max(worst, float(_rel(out, ref).max()))
        if sampling.delay:  # the first torque leaves after `delay` samples
            d = sampling.delay
            assert np.all(out[:d] == 0.0) and out[d] != 0.0
    assert worst <= 1e-12, worst
    # the comparison can fail: a gain off by one part in 1e9 is seen
    wrong = export_gains(gains_doc(scheme.with_gains(**{k: v_ * (1 + 1e-9) for k, v_ in scheme.gains().items()}),
                                   **over), standstill=standstill)
    cw = Compiled(wrong, tmp_path / "w")
    g = v[v.run == 0]
    cw.init(float(g.q_meas.iloc[0]))
    assert _rel([cw.step(float(g.q_ref.iloc[0]), m) for m in g.q_meas], g.tau).max() > 1e-10


def _closed_loop(c, plant, s, qr, n, engine):
    """The compiled controller driving the exact sampled plant, one held-torque sample at a time."""
    c.init(float(s.measure(0.0)))
    q, v, qs, vs, taus = 0.0, 0.0, [], [], []
    for _ in range(n):
        tau = c.step(qr, float(s.measure(q)))
        seg = simulate_held(plant, [tau], s.Ts, q0=q, v0=v, engine=engine)
        qs.append(q), vs.append(v), taus.append(tau)
        q, v = float(seg.q[-1]), float(seg.v[-1])
    return np.array(qs + [q]), np.array(vs + [v]), np.array(taus + [tau])


@pytest.mark.parametrize("scheme", [MALLON.with_standstill(6.8e-5), INDRI], ids=["mallon", "indri"])
def test_closed_loop_through_ctypes_reproduces_the_sampled_verification(scheme, tmp_path):
    """The compiled controller drives the exact sampled plant of the Python simulator
    (simulate_held, one held-torque sample at a time): settling time, final error, max
    torque and chatter are those of the sampled simulation of the same gains.

    With an ideal encoder: to rounding. On the 16-bit drive the encoder's floor is
    discontinuous: the last bit of ``exp`` (libm in C, numpy in Python) moves the axis by
    1e-16 rad, and when it then crosses a count edge at another sample the two runs part by
    up to a count. Settling time and max torque stay equal, the final error within a count.
    """
    horizon, n = 2.0, 2000
    for counts in (None, 65536):
        res = export_gains(gains_doc(scheme, horizon=0.1, counts=counts))
        c = Compiled(res, tmp_path / str(counts))
        s = res.sampling
        for J, qr in ((0.013, 1.0), (0.052, -1.0)):
            plant = Plant(J, FRICTION)
            ref = simulate(res.scheme, plant, qr=qr, horizon=horizon, dt_out=s.Ts, sampling=s)
            q, v, tau = _closed_loop(c, plant, s, qr, n, ref.info.get("engine", "auto"))
            got, want = (step_metrics(ref.t, *x, qr, 0.0, band=0.02, stuck_tol=1e-3)
                         for x in ((q, v, tau), (ref.q, ref.v, ref.tau)))
            assert np.isfinite(want["settling_time"][0]) and want["max_torque"][0] > 1.0
            fe = 1e-9 * abs(want["final_error"][0]) if counts is None else s.step
            assert got["settling_time"][0] == pytest.approx(want["settling_time"][0], abs=1e-12)
            assert got["max_torque"][0] == pytest.approx(want["max_torque"][0], rel=1e-12)
            assert abs(got["final_error"][0] - want["final_error"][0]) <= fe, (counts, J)
            assert got["chatter"][0] == want["chatter"][0]


def test_cli_export_writes_a_folder_and_refuses_bad_input(tmp_path, capsys):
    import json

    g = tmp_path / "gains.json"
    g.write_text(json.dumps(gains_doc(INDRI, horizon=0.2)))
    out = tmp_path / "ctrl"
    assert main(["export", str(g), "--out", str(out), "--name", "axis1"]) == 0
    assert sorted(p.name for p in out.iterdir()) == ["README.md", "axis1.c", "axis1.h", "test_vectors.csv"]
    assert "axis1_step" in (out / "axis1.h").read_text() and "q_meas = count *" in (out / "README.md").read_text()
    capsys.readouterr()

    def refused(args, match):
        before = sorted(p.name for p in tmp_path.iterdir())
        assert main(["export", *args]) == 2
        err = capsys.readouterr().err
        assert match in err and err.count("\n") == 1 and "Traceback" not in err, err
        assert sorted(p.name for p in tmp_path.iterdir()) == before  # no partial folder

    refused([str(g), "--out", str(out)], "--force")
    refused([str(g), "--out", str(tmp_path / "b"), "--name", "9x"], "C identifier")
    refused([str(g), "--out", str(tmp_path / "b"), "--sample-time", "0.05"], "not realisable at Ts = 0.05")
    # the test vectors' sampled run sized before it starts (0.2 s at 0.1 ns: 2e9 samples, exit 2 not a hang)
    refused([str(g), "--out", str(tmp_path / "b"), "--sample-time", "1e-10"], "controller samples")
    cont = tmp_path / "cont.json"
    cont.write_text(json.dumps({**gains_doc(INDRI), "task": {"inertias": [0.026]}}))
    refused([str(cont), "--out", str(tmp_path / "b")], "--sample-time")
    refused([str(tmp_path / "none.json"), "--out", str(tmp_path / "b")], "not found")
    refused([str(g), "--out", str(tmp_path / "b"), "--standstill", "1e-3"], "no switching friction compensation")
    (out / "notes.txt").write_text("mine")
    refused([str(g), "--out", str(out), "--force"], "notes.txt")
    (out / "notes.txt").unlink()
    assert main(["export", str(g), "--out", str(out), "--force"]) == 0
    assert sorted(p.name for p in out.iterdir()) == ["README.md", "frictune_ctrl.c", "frictune_ctrl.h",
                                                      "test_vectors.csv"]


def test_export_reads_without_requantising():
    """Why the API takes the reading, not the position: floor((k res)/res) is k - 1 for
    some counts, so a controller that quantised q_meas again would see another input."""
    res = 2 * math.pi / 65536
    k = np.arange(-200000, 200000, dtype=float)
    again = Sampling(1e-3, counts=65536).measure(k * res)
    assert np.mean(again != k * res) > 0.01
