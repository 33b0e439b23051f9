"""Robustness studies: backends agree, an interrupted study resumes exactly, the failure
rate and its interval match a case with a known answer."""

import json
import os
import signal
import subprocess
import sys
import time

import numpy as np
import pandas as pd
import pytest
from scipy.stats import beta, norm

from frictune.backends import DaskBackend, InProcessBackend, ProcessPoolBackend, get_backend
from frictune.cli import main
from frictune.errors import InputError
from frictune.model.friction import Friction
from frictune.model.schemes import Indri, Mallon
from frictune.studies.study import Criteria, FailureRate, Study, StudyResult, parse_spread


def small_study(**kw):
    args = dict(scheme=Indri(900.0, 60.0, 50.0, Jhat=0.026), inertia=[0.013, 0.052], samples=230,
                friction_spread="Fs=0.2,Fc=0.2,B=0.3", step=(0.2, 1.5), horizon=0.6, chunk_size=40, seed=7)
    args.update(kw)
    return Study(**args)


# ------------------------------------------------------------------ definition, seeds
def test_chunks_are_pure_functions_of_seed_and_index():
    st = small_study()
    a = st.cases(3)
    pd.testing.assert_frame_equal(a, st.cases(3))
    assert list(a["case"]) == list(range(120, 160)) and (a["chunk"] == 3).all()
    # more samples do not change the chunks that exist already; another seed does
    pd.testing.assert_frame_equal(a, small_study(samples=5000).cases(3))
    assert not np.allclose(a["J"], small_study(seed=8).cases(3)["J"])
    # the last chunk is short, all chunks cover every case once
    assert len(st.cases(st.n_chunks - 1)) == 230 - 5 * 40
    allc = pd.concat([st.cases(c) for c in range(st.n_chunks)])
    assert list(allc["case"]) == list(range(230))
    assert allc["J"].between(0.013, 0.052).all() and allc["step"].between(0.2, 1.5).all()
    assert allc["B_factor"].between(0.7, 1.3).all()
    # the capped Coulomb factor keeps Fs >= Fc in both directions
    f = Friction.preset("table1")
    for side in (f.positive, f.negative):
        assert (side.Fs * allc["Fs_factor"] >= side.Fc * allc["Fc_factor"]).all()


def test_grid_design_and_gain_grid_enumerate_all_combinations():
    st = Study(Mallon(0.4, 0.02, 80.0), [0.013, 0.026, 0.052], 3 * 4 * 2 * 2, design="grid",
               gain_grid={"L": [50, 100, 150, 200], "n1": [0.4, 0.8]}, chunk_size=10, horizon=0.2)
    df = pd.concat([st.cases(c) for c in range(st.n_chunks)])
    combos = df.groupby(["J", "L", "n1"]).size()
    assert len(combos) == 24 and (combos == 2).all()
    assert (df["n2"] == 0.02).all()


@pytest.mark.parametrize("spec, word", [("Fs=2", "[0, 1)"), ("mu=0.1", "cannot be spread"), ("Fs0.1,B=1", "KEY=VALUE")])
def test_bad_spreads_are_input_errors(spec, word):
    with pytest.raises(InputError, match=word.replace("[", r"\[").replace(")", r"\)")):
        parse_spread(spec)


def test_spreading_only_one_of_fs_fc_is_refused():
    with pytest.raises(InputError, match="together"):
        small_study(friction_spread="Fs=0.2")


# ------------------------------------------------------------------ backends
def test_backends_give_identical_results(tmp_path):
    st = small_study()
    ref = st.run(backend="inprocess", progress=False).table
    assert len(ref) == 230 and ref["case"].tolist() == list(range(230))
    assert ref["failed"].any() and not ref["failed"].all()  # a study where both outcomes occur
    with ProcessPoolBackend(2) as pool:
        pd.testing.assert_frame_equal(st.run(backend=pool, progress=False).table, ref, check_exact=True)
    with DaskBackend("local", workers=2, processes=False) as dask:
        pd.testing.assert_frame_equal(st.run(backend=dask, progress=False).table, ref, check_exact=True)
    # written through the store (CSV round trip) by the pool: the same numbers again
    disk = st.run(tmp_path / "r.csv", backend="pool", workers=2, progress=False).table
    pd.testing.assert_frame_equal(disk, ref, check_exact=True)


def test_sampled_controller_study():
    from frictune.model.sampling import Sampling

    digital = Sampling(2e-3, counts=4096, delay=1)
    st = small_study(samples=80, sampling=digital, dt=2e-4)
    a = st.run(backend="inprocess", progress=False).table
    pd.testing.assert_frame_equal(st.run(backend="pool", workers=2, progress=False).table, a, check_exact=True)
    cont = small_study(samples=80, dt=2e-4).run(backend="inprocess", progress=False).table
    pd.testing.assert_frame_equal(a[["case", "J", "step"]], cont[["case", "J", "step"]])  # same cases
    assert not np.allclose(a["ise"], cont["ise"])  # a different loop
    assert st.to_dict()["sampling"]["Ts"] == 2e-3 and "Ts = 2 ms" in str(st)
    with pytest.raises(InputError, match="must divide"):
        small_study(sampling=digital, dt=3e-4)


def test_dask_backend_at_a_scheduler_address():
    import logging

    from distributed import LocalCluster

    st = small_study(samples=80)
    ref = st.run(backend="inprocess", progress=False).table
    with LocalCluster(n_workers=1, processes=False, protocol="tcp", dashboard_address=None,
                      silence_logs=logging.ERROR) as cluster:
        assert cluster.scheduler_address.startswith("tcp://")
        res = st.run(scheduler=cluster.scheduler_address, progress=False)
    assert res.info["backend"].startswith("DaskBackend(address='tcp://")
    pd.testing.assert_frame_equal(res.table, ref, check_exact=True)


@pytest.mark.slow
def test_dask_process_cluster_gives_identical_results():
    st = small_study(samples=120)
    ref = st.run(backend="inprocess", progress=False).table
    with DaskBackend("local", workers=2, processes=True) as dask:
        pd.testing.assert_frame_equal(st.run(backend=dask, progress=False).table, ref, check_exact=True)


def _die_once(marker):
    """Kill this worker process the first time it is called (a marker file remembers)."""
    if not os.path.exists(marker):
        open(marker, "w").close()
        os._exit(1)
    return os.getpid()


def test_process_pool_survives_a_dying_worker(tmp_path):
    marker = str(tmp_path / "died")
    with ProcessPoolBackend(2) as pool:
        out = dict(pool.imap_unordered(_die_once, [marker] * 1))
        assert pool.restarts == 1 and len(out) == 1
        items = list(range(6))
        got = sorted(i for i, _ in pool.imap_unordered(_square_or_die, [(i, str(tmp_path / "d2")) for i in items]))
    assert got == [(i, str(tmp_path / "d2")) for i in items]


def _square_or_die(arg):
    i, marker = arg
    if i == 3:
        _die_once(marker)
    return i * i


@pytest.mark.slow
def test_dask_reruns_the_chunk_of_a_dying_worker(tmp_path):
    import cloudpickle

    cloudpickle.register_pickle_by_value(sys.modules[__name__])  # the workers cannot import this test file
    try:
        with DaskBackend("local", workers=2, processes=True) as dask:
            got = dict(dask.imap_unordered(_square_or_die, [(i, str(tmp_path / "d")) for i in range(6)]))
    finally:
        cloudpickle.unregister_pickle_by_value(sys.modules[__name__])
    assert (tmp_path / "d").exists()  # a worker did die
    assert {i: v for (i, _), v in got.items()} == {i: i * i for i in range(6)}


def test_get_backend_specs():
    assert isinstance(get_backend("inprocess"), InProcessBackend)
    pool = get_backend(None, workers=3)
    assert isinstance(pool, ProcessPoolBackend) and pool.workers == 3
    with pytest.raises(InputError, match="dask"):
        get_backend("pool", scheduler="local")
    with pytest.raises(InputError, match="tcp://"):
        DaskBackend("localhost:8786")


# ------------------------------------------------------------------ incremental store
def _gains_file(tmp_path, scheme=None):
    p = tmp_path / "gains.json"
    p.write_text(json.dumps((scheme or Indri(900.0, 60.0, 50.0, Jhat=0.026)).to_dict()))
    return p


N_KILL = 2400
VERIFY = ["--inertia", "0.013,0.052", "--friction-spread", "0.2", "--samples", str(N_KILL), "--chunk-size", "60",
          "--horizon", "1.0", "--seed", "11", "--backend", "inprocess", "-q"]


def test_killed_study_resumes_to_the_same_table(tmp_path):
    gains = _gains_file(tmp_path)
    full, cut = tmp_path / "full.csv", tmp_path / "cut.csv"
    assert main(["study", str(gains), *VERIFY, "--out", str(full)]) == 0
    cmd = [sys.executable, "-m", "frictune", "study", str(gains), *VERIFY, "--out", str(cut)]
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        deadline = time.monotonic() + 120
        while time.monotonic() < deadline and proc.poll() is None:
            if cut.exists() and cut.read_text().count("\n") > 1 + 5 * 60:  # more than 5 chunks written
                break
            time.sleep(0.02)
        assert proc.poll() is None, "the study finished before it could be interrupted"
        proc.send_signal(signal.SIGKILL)
        proc.wait(timeout=30)
    finally:
        if proc.poll() is None:
            proc.kill()
    partial = pd.read_csv(cut)
    assert 5 * 60 <= len(partial) < N_KILL
    assert main(["study", str(gains), *VERIFY, "--out", str(cut)]) == 0
    a, b = pd.read_csv(full), pd.read_csv(cut)
    assert b["case"].tolist() == list(range(N_KILL))  # none missing, none twice
    assert cut.read_bytes() == full.read_bytes()
    pd.testing.assert_frame_equal(a, b)


def test_half_written_chunk_is_dropped_and_rerun(tmp_path):
    st = small_study(samples=100, chunk_size=25)
    out = tmp_path / "r.csv"
    ref = st.run(out, backend="inprocess", progress=False).table
    text = out.read_text().splitlines(keepends=True)
    # keep the header, chunks 0 and 2 (out of order), and half a row of chunk 1
    rows = {c: [ln for ln in text[1:] if ln.split(",")[1] == str(c)] for c in range(4)}
    out.write_text(text[0] + "".join(rows[0] + rows[2] + rows[1][:7]) + rows[1][7][:20])
    res = st.run(out, backend="inprocess", progress=False)
    assert res.info["chunks_resumed"] == 2 and res.info["chunks_run"] == 2
    pd.testing.assert_frame_equal(res.table, ref, check_exact=True)
    # a finished file: nothing to run
    again = st.run(out, backend="inprocess", progress=False)
    assert again.info["chunks_run"] == 0
    pd.testing.assert_frame_equal(again.table, ref, check_exact=True)


def test_results_of_another_study_are_not_resumed(tmp_path):
    out = tmp_path / "r.csv"
    small_study(samples=40).run(out, backend="inprocess", progress=False)
    with pytest.raises(InputError, match="different study"):
        small_study(samples=40, seed=8).run(out, backend="inprocess", progress=False)
    other = tmp_path / "mine.csv"
    other.write_text("a,b\n1,2\n")
    with pytest.raises(InputError, match="not a study"):
        small_study(samples=40).run(other, backend="inprocess", progress=False)
    assert other.read_text() == "a,b\n1,2\n"
    res = small_study(samples=40, seed=8).run(out, backend="inprocess", progress=False, force=True)
    assert len(res) == 40


# ------------------------------------------------------------------ failure rate
def test_failure_rate_intervals_match_their_formulas():
    k, n, c = 37, 400, 0.95
    z = norm.ppf(0.975)
    p = k / n
    centre = (p + z * z / (2 * n)) / (1 + z * z / n)
    half = z / (1 + z * z / n) * np.sqrt(p * (1 - p) / n + z * z / (4 * n * n))
    w = FailureRate.estimate(k, n, c, "wilson")
    assert w.rate == p and w.low == pytest.approx(centre - half, rel=1e-9) and w.high == pytest.approx(centre + half, rel=1e-9)
    e = FailureRate.estimate(k, n, c, "exact")
    assert e.low == pytest.approx(beta.ppf(0.025, k, n - k + 1), rel=1e-9)
    assert e.high == pytest.approx(beta.ppf(0.975, k + 1, n - k), rel=1e-9)
    assert FailureRate.estimate(0, 50).low == 0.0 and "0 of 50" in str(FailureRate.estimate(0, 50))


def test_failure_rate_matches_the_frozen_polynomial_boundary():
    """Indri with a fixed Jhat on a linear plant: unstable iff rho = Jhat/J < rho*."""
    Kp, Kv, mu, Jhat = 900.0, 60.0, 50.0, 0.026
    rho_star = mu * Kp / ((Kv + mu) * (Kp + mu * Kv))
    J_crit = Jhat / rho_star  # 0.2479
    scheme = Indri(Kp, Kv, mu, Jhat=Jhat)
    assert scheme.frozen_stable(0.99 * J_crit) and not scheme.frozen_stable(1.01 * J_crit)
    lo, hi = 0.1, 0.4
    exact = (hi - J_crit) / (hi - lo)  # J uniform on [lo, hi]
    linear = Friction.symmetric(0.0, 0.0, 1.0, 1.0, 0.0)
    st = Study(scheme, [lo, hi], 1000, friction=linear, horizon=1.0, dt=1e-4, chunk_size=250, seed=3,
               criteria=Criteria(symptoms=("growing",)))
    res = st.run(backend="pool", workers=2, progress=False)
    fr = res.failure_rate(confidence=0.99)
    assert fr.low <= exact <= fr.high, (fr, exact)
    # case by case: only cases within 1 % of J_crit (the O(dt) shift of the boundary) may disagree
    t = res.table
    wrong = t[t["failed"] != (t["J"] > J_crit)]
    assert len(wrong) <= 10 and (abs(wrong["J"] / J_crit - 1) < 0.01).all()


# ------------------------------------------------------------------ result object, CLI
def test_result_prints_summary_and_plots(tmp_path):
    res = small_study().run(backend="inprocess", progress=False)
    text = str(res)
    assert "failure rate" in text and "Wilson CI" in text and "settling time [s]" in text
    assert res.summary().loc["settling time [s]", "cases"] == res.table["settling_time"].notna().sum()
    b = res.by("J", 4)
    assert b["cases"].sum() == len(res) and ((b["low"] <= b["failure_rate"]) & (b["failure_rate"] <= b["high"])).all()
    res.plot(path=tmp_path / "m.png")
    assert (tmp_path / "m.png").stat().st_size > 10000
    disk = small_study().run(tmp_path / "r.csv", backend="inprocess", progress=False)
    back = StudyResult.from_csv(tmp_path / "r.csv")
    pd.testing.assert_frame_equal(back.table, res.table, check_exact=True)
    assert str(back.failure_rate()) == str(disk.failure_rate()) == str(res.failure_rate())


def test_stability_map_over_two_gains(tmp_path):
    st = Study(Indri(900.0, 60.0, 50.0, Jhat=0.026), [0.1, 0.4], 4 * 3 * 5, gain_grid={"Kp": [100, 900, 3000, 9000], "mu": [5, 50, 500]},
               friction=Friction.symmetric(0.0, 0.0, 1.0, 1.0, 0.0), horizon=1.0, chunk_size=30,
               criteria=Criteria(symptoms=("growing",)))
    res = st.run(backend="inprocess", progress=False)
    fig = res.plot_map("Kp", "mu", path=tmp_path / "map.png")
    assert (tmp_path / "map.png").stat().st_size > 10000 and fig is not None
    # the map agrees with the Routh condition cell by cell where every J of the range is on one side
    for (kp, m), g in res.table.groupby(["Kp", "mu"]):
        s = Indri(kp, 60.0, m, Jhat=0.026)
        if s.frozen_stable(0.4) and s.frozen_stable(0.1):
            assert not g["failed"].any()
        elif not s.frozen_stable(0.1) and not s.frozen_stable(0.4):
            assert g["failed"].all()


def test_cli_verify_outputs_and_exit_codes(tmp_path, capsys):
    gains = _gains_file(tmp_path, Mallon(0.4, 0.02, 80.0))
    out, summ, fig = tmp_path / "r.csv", tmp_path / "s.json", tmp_path / "p.png"
    args = ["study", str(gains), "--inertia", "0.013:0.052:5", "--friction-spread", "0.1", "--samples", "60",
            "--chunk-size", "20", "--horizon", "3", "--backend", "inprocess", "-q", "--out", str(out)]
    code = main([*args, "--summary", str(summ), "--plot", str(fig), "--max-failure-rate", "0.0"])
    text = capsys.readouterr()
    # the seed's L = 80 ends stuck short of the target (docs/design.md, Mallon's observer rule): failures, exit 3
    assert code == 3 and "exceeds --max-failure-rate" in text.err
    doc = json.loads(summ.read_text())
    assert doc["failure_rate"]["cases"] == 60 and doc["counts"]["stuck"] > 0
    assert fig.stat().st_size > 10000
    df = pd.read_csv(out)
    assert len(df) == 60 and {"J", "Fs_factor", "n1", "L", "settling_time", "stuck", "failed"} <= set(df.columns)
    # bad input: one line, exit 2
    assert main([*args[:-1], str(tmp_path / "x.csv"), "--friction-spread", "mu=0.1"]) == 2
    assert main([*args[:-2], "--out", str(tmp_path / "y.txt")]) == 2
    assert main(["study", str(tmp_path / "missing.json"), "--inertia", "0.02", "--out", str(tmp_path / "z.csv")]) == 2
    err = capsys.readouterr().err
    assert err.count("error:") == 3 and "Traceback" not in err


def test_cli_takes_inertias_friction_and_tau_max_from_a_tuned_gains_file(tmp_path, capsys):
    doc = Indri(82.3, 15.0, 52.4, Jhat=0.026).to_dict()
    doc["task"] = {"inertias": [0.013, 0.026, 0.052], "tau_max": 1.0, "step": 0.5}
    doc["friction"] = Friction.preset("table1-symmetric").to_dict()
    gains = tmp_path / "tuned.json"
    gains.write_text(json.dumps(doc))
    out = tmp_path / "r.csv"
    assert main(["study", str(gains), "--samples", "40", "--chunk-size", "20", "--horizon", "1",
                 "--backend", "inprocess", "-q", "--out", str(out)]) == 0
    capsys.readouterr()
    meta = json.loads((tmp_path / "r.csv.study.json").read_text())
    assert meta["inertia"] == [0.013, 0.026, 0.052] and meta["step"] == 0.5
    assert meta["criteria"]["max_torque"] == 1.0 and meta["friction"]["positive"]["Fs"] == 0.5431
    df = pd.read_csv(out)
    assert df["J"].between(0.013, 0.052).all() and (df["step"] == 0.5).all()
    # the actuator limit from the task: every case over 1 N m fails
    over = df["max_torque"] > 1.0
    assert over.any() and df.loc[over, "failed"].all()


def test_criteria_thresholds():
    df = pd.DataFrame({"settling_time": [0.3, np.nan, 0.3, 0.3, 0.3], "final_error": [1e-4, 1e-4, 5e-3, 1e-4, np.inf],
                       "overshoot": [1.0, 1.0, 1.0, 30.0, 1.0], "max_torque": [1.0] * 5,
                       "stuck": [False, False, True, False, False], "limit_cycle": [False] * 5,
                       "diverged": [False] * 5, "growing": [False] * 5})
    assert Criteria().failed(df).tolist() == [False, True, True, False, True]
    relaxed = Criteria(symptoms=("not_settled",), max_final_error=1e-3, max_overshoot=20.0)
    assert relaxed.failed(df).tolist() == [False, True, True, True, True]
    assert Criteria(symptoms=(), max_settling_time=0.2).failed(df).tolist() == [True] * 5
    with pytest.raises(InputError, match="symptom"):
        Criteria(symptoms=("wobbly",))
