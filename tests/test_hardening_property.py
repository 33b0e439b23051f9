"""Property-based: the CSV, EPOS, .mat and JSON readers against random malformed input (issue 14).

Each property starts from a valid input, applies one to three random defects (a cell
replaced by text, NaN, 1e300, a boolean...; rows deleted or duplicated; a separator
changed; the file truncated or spliced with random bytes; a key deleted, added or given a
random JSON value; a MATLAB variable made complex, text, empty, a cell, the wrong size)
and runs the command that reads it. The contract, whatever the input:

* exit 2 with exactly one stderr line ``error: ...`` naming the file or the option, and
  no output file; or
* a clean result: exit 0 (or 3 for a fit the tool judges implausible) with its output;
* never a traceback, never a library's raw warning, never exit 1.

The default run keeps 25 examples per reader (a few seconds each); the ``slow`` variants
run 300.
"""

from __future__ import annotations

import json
import tempfile
from pathlib import Path

import numpy as np
import pytest
import scipy.io
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from frictune.cli import main
from frictune.data import make_table1_data as t1
from frictune.model.friction import Friction

REPO = Path(__file__).resolve().parent.parent
EPOS_TEMPLATE = REPO / "data" / "screw_drives" / "driveNo1" / "10.csv"
EMPS = REPO / "data" / "emps" / "DATA_EMPS.mat"
FAST, LONG = 25, 300

TOKENS = ["", " ", "nan", "NaN", "inf", "-inf", "1e300", "-1e309", "1e-320", "abc", "0x10", "1,5", "true", "null",
          "--", "\u00b5", "1e12", "-0", "3.0.1", "\"0.5\""]
token = st.one_of(st.sampled_from(TOKENS), st.text(max_size=6), st.floats(allow_nan=True).map(repr))


def _settings(n: int):
    return settings(max_examples=n, deadline=None, database=None, derandomize=True,
                    suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow])


def check_contract(capsys, args: list[str], out_dir: Path, names: tuple[str, ...], clean_codes=(0,)) -> tuple[int, str]:
    """Run the CLI and assert the contract; return the exit code and the stderr. ``names``:
    what an error must name, the damaged file (its name or folder)."""
    before = sorted(p.name for p in out_dir.iterdir())
    rc = main([str(a) for a in args])
    _, err = capsys.readouterr()
    lines = err.strip().splitlines()
    assert "Traceback" not in err and "Warning:" not in err, err
    errors = [ln for ln in lines if not ln.startswith("warning: ")]
    if rc == 2:
        assert len(lines) == 1 and lines[0].startswith("error: "), err
        assert any(n in lines[0] for n in names), f"names none of {names}: {lines[0]}"
        assert sorted(p.name for p in out_dir.iterdir()) == before, "an output appeared on bad input"
    else:
        assert rc in clean_codes, (rc, err)
        assert len(errors) <= 1 and all(ln.startswith("error: ") for ln in errors), err
    return rc, err


# --------------------------------------------------------------------------- text mutations
def _mutate_lines(lines: list[str], ops, sep: str) -> list[str]:
    lines = list(lines)
    for kind, i, j, tok in ops:
        if not lines:
            break
        i %= len(lines)
        if kind == "cell":
            cells = lines[i].split(sep)
            cells[j % len(cells)] = tok
            lines[i] = sep.join(cells)
        elif kind == "delete":
            del lines[i]
        elif kind == "duplicate":
            lines.insert(i, lines[i])
        elif kind == "separator":
            lines[i] = lines[i].replace(sep, tok[:1] or " ")
        elif kind == "extra":
            lines[i] = lines[i] + sep + tok
        elif kind == "header":
            lines[0] = tok
        elif kind == "truncate":
            lines = lines[:i]
    return lines


line_ops = st.lists(st.tuples(st.sampled_from(["cell", "cell", "delete", "duplicate", "separator", "extra", "header",
                                               "truncate"]),
                              st.integers(0, 200), st.integers(0, 5), token), min_size=1, max_size=3)
byte_ops = st.one_of(st.none(), st.tuples(st.integers(0, 4000), st.binary(min_size=1, max_size=8)))


def _splice(text: str, bop) -> bytes:
    data = text.encode()
    if bop is None:
        return data
    at, junk = bop
    at %= max(len(data), 1)
    return data[:at] + junk + data[at:]


# --------------------------------------------------------------------------- CSV
def _csv_base() -> list[str]:
    speeds = np.geomspace(0.01, 3.0, 8)
    v, tau = t1.make(speeds=speeds)
    return ["velocity [rad/s],torque [N m]"] + [f"{a:.6f},{b:.6f}" for a, b in zip(v, tau)]


def _csv_property(n: int, capsys):
    base = _csv_base()

    @_settings(n)
    @given(ops=line_ops, bop=byte_ops)
    def prop(ops, bop):
        with tempfile.TemporaryDirectory() as d:
            d = Path(d)
            (d / "out").mkdir()
            data = d / "data.csv"
            data.write_bytes(_splice("\n".join(_mutate_lines(base, ops, ",")) + "\n", bop))
            check_contract(capsys, ["identify", "static", data, "-q", "--out", d / "out" / "f.json"], d / "out",
                           ("data.csv",), clean_codes=(0, 3))

    prop()


def test_csv_reader_contract(capsys):
    _csv_property(FAST, capsys)


@pytest.mark.slow
def test_csv_reader_contract_long(capsys):
    _csv_property(LONG, capsys)


# --------------------------------------------------------------------------- EPOS
def _epos_files() -> dict[str, list[str]]:
    head = EPOS_TEMPLATE.read_text().splitlines()[:14]  # header block, channel names, unit row
    files = {}
    rng = np.random.default_rng(0)
    for rpm in (10, 30, 80, 150):
        for sign in (1, -1):
            pct = sign * (30 + 0.05 * rpm) + rng.normal(0, 0.5, 40)
            rows = [f"{51.2 * k:.3f};{sign * rpm};{p:.1f}" for k, p in enumerate(pct)]
            files[f"{'n' if sign < 0 else ''}{rpm}.csv"] = head + rows
    return files


def _epos_property(n: int, capsys):
    base = _epos_files()
    names = sorted(base)

    @_settings(n)
    @given(which=st.integers(0, len(names) - 1), ops=line_ops, bop=byte_ops)
    def prop(which, ops, bop):
        with tempfile.TemporaryDirectory() as d:
            d = Path(d)
            (d / "out").mkdir()
            runs = d / "runs"
            runs.mkdir()
            for k, name in enumerate(names):
                lines = _mutate_lines(base[name], ops, ";") if k == which else base[name]
                (runs / name).write_bytes(_splice("\n".join(lines) + "\n", bop if k == which else None))
            check_contract(capsys, ["identify", "static", runs, "--nominal-torque", "9.84e-3", "-q", "--out",
                                    d / "out" / "f.json"], d / "out", ("runs", *names), clean_codes=(0, 3))

    prop()


def test_epos_reader_contract(capsys):
    _epos_property(FAST, capsys)


@pytest.mark.slow
def test_epos_reader_contract_long(capsys):
    _epos_property(LONG, capsys)


# --------------------------------------------------------------------------- .mat
def _mat_base() -> dict:
    d = {k: v for k, v in scipy.io.loadmat(str(EMPS)).items() if not k.startswith("__")}
    return {k: (v[:400] if v.shape[0] > 1 else v) for k, v in d.items()}


def _bad_value(kind: str, like: np.ndarray, rng_val: float):
    if kind == "complex":
        return like + 1j * (1 + abs(rng_val))
    if kind == "text":
        return "not a number"
    if kind == "empty":
        return np.zeros((0, 0))
    if kind == "cell":
        return np.array([["a"], ["b"]], dtype=object)
    if kind == "nan":
        out = np.array(like, dtype=float)
        out.flat[0] = np.nan
        return out
    if kind == "huge":
        return np.full(like.shape, 1e300)
    if kind == "short":
        return like[: max(1, like.shape[0] // 2)]
    if kind == "bool":
        return np.ones(like.shape, dtype=bool)
    if kind == "3d":
        return np.zeros((2, 2, 2))
    return np.full(like.shape, rng_val)


MAT_KINDS = ["complex", "text", "empty", "cell", "nan", "huge", "short", "bool", "3d", "value", "delete"]


def _mat_property(n: int, capsys):
    """The real readers of both identifications on a damaged record: the dynamic one
    (``read_timeseries`` and ``check_record``, what ``identify dynamic`` runs before a fit)
    and the static plateau reader (``read_emps``). A refusal is one line naming the file,
    and the command says that same line with exit 2 and no output; a record read cleanly
    is finite, strictly increasing in time and passes the checks (the fit itself is
    tests/test_identify_dynamic.py's)."""
    from frictune.errors import InputError
    from frictune.identify import read_emps
    from frictune.identify.readers.timeseries import check_record, read_timeseries

    base = _mat_base()
    keys = sorted(base)

    @_settings(n)
    @given(changes=st.lists(st.tuples(st.sampled_from(keys), st.sampled_from(MAT_KINDS),
                                      st.floats(-1e3, 1e3)), min_size=1, max_size=2),
           raw=st.one_of(st.none(), st.tuples(st.integers(0, 20000), st.binary(min_size=1, max_size=16))))
    def prop(changes, raw):
        d = dict(base)
        for key, kind, val in changes:
            if kind == "delete":
                d.pop(key, None)
            elif key in d:
                d[key] = _bad_value(kind, base[key], val)  # each defect on the valid variable
        with tempfile.TemporaryDirectory() as tmp:
            tmp = Path(tmp)
            (tmp / "out").mkdir()
            p = tmp / "rec.mat"
            scipy.io.savemat(str(p), d)
            if raw is not None:  # damage the file itself
                b = p.read_bytes()
                at = raw[0] % len(b)
                p.write_bytes(b[:at] + raw[1] + b[at + len(raw[1]):])
            try:
                rec = read_timeseries(p)
                check_record(rec)
            except InputError as exc:
                said = " ".join(str(exc).split())
                assert "\n" not in str(exc) and "rec.mat" in said, said
                rc, err = check_contract(capsys, ["identify", "dynamic", p, "--out", tmp / "out" / "d.json"],
                                         tmp / "out", ("rec.mat",))
                assert rc == 2 and err == f"error: {said}\n", (err, said)
            else:
                assert all(np.all(np.isfinite(x)) for x in (rec.t, rec.q, rec.tau)) and np.all(np.diff(rec.t) > 0)
            try:
                pts = read_emps(p)
            except InputError as exc:
                assert "\n" not in str(exc) and "rec.mat" in str(exc)
            else:
                assert np.all(np.isfinite(pts.velocity)) and np.all(np.isfinite(pts.torque))

    prop()


def test_mat_reader_contract(capsys):
    _mat_property(FAST, capsys)


@pytest.mark.slow
def test_mat_reader_contract_long(capsys):
    _mat_property(LONG, capsys)


# --------------------------------------------------------------------------- JSON
json_leaf = st.one_of(st.none(), st.booleans(), st.floats(-1e3, 1e3), st.integers(-10, 10),
                      st.sampled_from([1e300, -1e300, 0.0, float("nan"), float("inf"), 1e-320]), st.text(max_size=5))
json_value = st.recursive(json_leaf, lambda c: st.lists(c, max_size=3) | st.dictionaries(st.text(max_size=4), c,
                                                                                          max_size=3), max_leaves=6)


def _paths(doc, prefix=()):
    """Every key path of a JSON document (objects only)."""
    out = []
    if isinstance(doc, dict):
        for k, v in doc.items():
            out.append(prefix + (k,))
            out += _paths(v, prefix + (k,))
    return out


def _mutate_json(doc, ops):
    doc = json.loads(json.dumps(doc))
    for kind, i, val in ops:
        paths = _paths(doc)
        if kind == "whole" or not paths:
            doc = val
            continue
        path = paths[i % len(paths)]
        parent = doc
        for k in path[:-1]:
            parent = parent[k]
        if kind == "replace":
            parent[path[-1]] = val
        elif kind == "delete":
            del parent[path[-1]]
        elif kind == "add" and isinstance(parent, dict):
            parent[f"{path[-1]}x"] = val
    return doc


json_ops = st.lists(st.one_of(
    st.tuples(st.sampled_from(["replace", "replace", "delete", "add", "whole"]), st.integers(0, 100), json_value),
    st.tuples(st.just("replace"), st.integers(0, 100), st.floats(0.01, 10.0)),  # a plausible number: often clean
), min_size=1, max_size=3)
text_damage = st.one_of(st.none(), st.integers(0, 400))


def _json_property(n: int, capsys, base: dict, option: str, extra: list[str]):
    @_settings(n)
    @given(ops=json_ops, cut=text_damage)
    def prop(ops, cut):
        text = json.dumps(_mutate_json(base, ops), allow_nan=True)
        if cut is not None:
            text = text[: cut % (len(text) + 1)]
        with tempfile.TemporaryDirectory() as d:
            d = Path(d)
            (d / "out").mkdir()
            f = d / "in.json"
            f.write_text(text)
            check_contract(capsys, ["simulate", option, f, *extra, "--horizon", "0.05", "--out",
                                    d / "out" / "r.json"], d / "out", ("in.json",))

    prop()


FRICTION = Friction.preset("table1").to_dict()
GAINS = {"scheme": "mallon", "gains": {"n1": 0.4, "n2": 0.02, "L": 80.0}, "r": 1.0, "Jhat": 0.026, "bhat": 0.08,
         "task": {"step": 1.0, "inertias": [0.02, 0.03], "verify_horizon": 2.0}, "friction": FRICTION}


def test_friction_json_reader_contract(capsys):
    _json_property(FAST, capsys, FRICTION, "--friction", ["--scheme", "indri"])


def test_gains_json_reader_contract(capsys):
    _json_property(FAST, capsys, GAINS, "--gains", [])


@pytest.mark.slow
def test_json_readers_contract_long(capsys):
    _json_property(LONG, capsys, FRICTION, "--friction", ["--scheme", "indri"])
    _json_property(LONG, capsys, GAINS, "--gains", [])


# --------------------------------------------------------------------------- issue 22: gains reader, store, export
#: a sampled design as tune writes it: every part of a gains file a command reads
SAMPLED = {"scheme": "mallon", "gains": {"n1": 2.3445, "n2": 0.30565, "L": 585.11}, "Jhat": 0.026, "bhat": 0.0809,
           "r": 1.0, "standstill": 1e-4, "friction": FRICTION,
           "task": {"inertias": [0.013, 0.026, 0.052], "step": 1.0, "directions": [1.0, -1.0], "horizon": 2.0,
                    "verify_horizon": 1.0, "tau_max": 2.9, "J": 0.026,
                    "spec": {"settle": 1.0, "final_error": 1e-3, "band": 0.02, "overshoot": None, "chatter": 1.0,
                             "tau_tol": 0.02, "gap_tol": 0.15},
                    "sampling": {"Ts": 1e-3, "counts": 65536, "resolution": None, "delay": 0, "velocity_filter": None,
                                 "observer": "exact", "pole_limit": 0.6}}}


def _gains_reader_property(n: int):
    from frictune.codegen.export import _sampling_from
    from frictune.errors import InputError
    from frictune.model.schemes import load_gains
    from frictune.studies.study import Criteria

    @_settings(n)
    @given(ops=json_ops)
    def prop(ops):
        doc = _mutate_json(SAMPLED, ops)
        with tempfile.TemporaryDirectory() as d:
            f = Path(d) / "g.json"
            f.write_text(json.dumps(doc, allow_nan=True))
            try:
                scheme, out = load_gains(str(f))
            except InputError as exc:  # one line, naming the file
                assert str(exc).startswith(f"{f}: ") and "\n" not in str(exc), exc
                return
        # what the reader passes, every command can use: no TypeError or ValueError later
        task = out.get("task") or {}
        spec = task.get("spec") or {}
        for k, v in spec.items():
            assert v is None or isinstance(v, float) or k not in ("settle", "final_error", "band", "tau_tol"), (k, v)
        if spec:
            Criteria(Criteria().symptoms, spec.get("settle"), spec.get("overshoot"), task.get("tau_max"),
                     spec.get("final_error"), band=spec.get("band"))
        assert all(x in (1.0, -1.0) for x in task.get("directions") or [])
        assert all(isinstance(J, float) and J > 0 for J in task.get("inertias") or [])
        if isinstance(task.get("sampling"), dict):
            sampling, _ = _sampling_from(out, str(f), None, None, None, None)
            assert sampling.Ts == task["sampling"]["Ts"]
        assert float(getattr(scheme, "standstill", 0.0) or 0.0) >= 0.0

    prop()


def test_gains_file_reader_property():
    """Whatever the gains reader accepts, the commands can use (one definition of the checks);
    whatever it refuses, it refuses in one line naming the file."""
    _gains_reader_property(60)


def _study_args(g, out):
    return ["study", g, "--inertia", "0.02,0.03", "--samples", "8", "--chunk-size", "3", "--horizon", "0.1",
            "--simulator", "batch", "--backend", "inprocess", "-q", "--out", out]


#: damage to a finished store: what a kill leaves (a cut), and what another program or a
#: person does to it (bytes spliced in, lines deleted, duplicated or replaced by text
#: without commas, the file compressed, the description cut or replaced). Not in it: a
#: number changed into another number, a well-formed edit the store accepts as its own.
store_ops = st.lists(st.one_of(
    st.tuples(st.just("cut"), st.integers(0, 10**6), st.just(b"")),
    # bytes no results table holds (a control character or non-ASCII): a digit spliced into a
    # number would be a well-formed edit, which the store cannot tell from its own writing
    st.tuples(st.just("splice"), st.integers(0, 10**6), st.binary(min_size=1, max_size=6).filter(
        lambda b: any(c > 127 or (c < 32 and c not in (10, 13)) for c in b))),
    st.tuples(st.sampled_from(["delete-line", "duplicate-line"]), st.integers(0, 100), st.just(b"")),
    st.tuples(st.just("replace-line"), st.integers(0, 100), st.text(max_size=12).map(lambda t: t.replace(",", ";")
                                                                                     .encode())),
    st.tuples(st.sampled_from(["gzip", "meta-cut", "meta-junk"]), st.integers(0, 10**6), st.just(b"")),
), min_size=1, max_size=2)


def _damage(csv: Path, meta: Path, ops) -> None:
    import gzip

    for kind, i, junk in ops:
        data = csv.read_bytes() if csv.exists() else b""
        lines = data.splitlines(True)
        if kind == "cut":
            csv.write_bytes(data[:i % (len(data) + 1)])
        elif kind == "splice":
            at = i % (len(data) + 1)
            csv.write_bytes(data[:at] + junk + data[at:])
        elif kind in ("delete-line", "duplicate-line", "replace-line") and lines:
            k = i % len(lines)
            lines[k:k + 1] = {"delete-line": [], "duplicate-line": [lines[k]] * 2,
                              "replace-line": [junk + b"\n"]}[kind]
            csv.write_bytes(b"".join(lines))
        elif kind == "gzip":
            csv.write_bytes(gzip.compress(data))
        elif kind == "meta-cut":
            text = meta.read_bytes()
            meta.write_bytes(text[:i % len(text)])
        elif kind == "meta-junk":
            meta.write_text(json.dumps({"note": i}))


def _store_property(n: int, capsys):
    with tempfile.TemporaryDirectory() as d:
        d = Path(d)
        g = d / "g.json"
        g.write_text(json.dumps({"scheme": "indri", "gains": {"Kp": 900.0, "Kv": 60.0, "mu": 50.0}, "Jhat": 0.026}))
        ref = d / "ref.csv"
        assert main([str(a) for a in _study_args(g, ref)]) == 0
        capsys.readouterr()
        done, description = ref.read_bytes(), (d / "ref.csv.study.json").read_bytes()

    @_settings(n)
    @given(ops=store_ops)
    def prop(ops):
        with tempfile.TemporaryDirectory() as w:
            w = Path(w)
            g = w / "g.json"
            g.write_text(json.dumps({"scheme": "indri", "gains": {"Kp": 900.0, "Kv": 60.0, "mu": 50.0},
                                     "Jhat": 0.026}))
            csv, meta = w / "r.csv", w / "r.csv.study.json"
            csv.write_bytes(done)
            meta.write_bytes(description)
            _damage(csv, meta, ops)
            before = {p.name: p.read_bytes() for p in w.iterdir()}
            rc = main([str(a) for a in _study_args(g, csv)])
            err = capsys.readouterr().err
            if rc == 2:  # refused: one line naming the file, and nothing touched
                lines = err.strip().splitlines()
                assert len(lines) == 1 and "r.csv" in lines[0], err
                assert {p.name: p.read_bytes() for p in w.iterdir()} == before
            else:  # the store's own (a prefix, whole lines removed): resumed to the undisturbed result
                assert rc == 0, err
                assert csv.read_bytes() == done, (ops, err)

    prop()


def test_study_store_property(capsys):
    """A damaged store is either recognised as the tool's and resumed to the undisturbed
    result byte for byte, or refused with every file as it was: never exit 1, never half."""
    _store_property(FAST, capsys)


@pytest.mark.slow
def test_study_store_property_long(capsys):
    _store_property(LONG, capsys)


export_value = st.one_of(st.sampled_from(["0", "-1", "nan", "inf", "1e300", "1e-300", "abc", "", "2", "0.5",
                                          "600", "499", "1", "0.002", "0.0005"]), st.floats(-10, 1e4).map(repr))
export_name = st.one_of(st.sampled_from(["ctrl", "ctrl\n", "9x", "a-b", "int", "x" * 250, "ctrl_2", "é", " c"]),
                        st.text(max_size=8))


#: values each export option takes in a clean run, mixed with the malformed ones
EXPORT_VALID = {"--sample-time": ["0.001", "0.0005", "0.002"], "--delay": ["0", "1"], "--velocity-filter": ["100", "200"],
                "--standstill": ["0", "auto", "1e-4"], "--observer": ["exact", "euler"]}
export_opts = st.lists(st.sampled_from(sorted(EXPORT_VALID)), unique=True, max_size=3).flatmap(
    lambda keys: st.fixed_dictionaries({k: st.one_of(st.sampled_from(EXPORT_VALID[k]), export_value) for k in keys}))


def _export_property(n: int, capsys):
    @_settings(n)
    @given(opts=export_opts, name=st.one_of(st.none(), export_name))
    def prop(opts, name):
        with tempfile.TemporaryDirectory() as d:
            d = Path(d)
            (d / "w").mkdir()
            g = d / "g.json"
            doc = json.loads(json.dumps(SAMPLED))
            doc["scheme"], doc["gains"] = "indri", {"Kp": 76.176, "Kv": 14.436, "mu": 52.128}
            doc["task"]["inertias"], doc["task"]["verify_horizon"] = [0.026], 0.3
            g.write_text(json.dumps(doc))
            args = ["export", g, "--out", d / "w" / "ctrl"] + [x for k, v in opts.items() for x in (k, v)]
            args += [] if name is None else ["--name", name]
            rc = check_contract(capsys, args, d / "w", ("--", "g.json"))
            if rc == 0:
                files = sorted(p.name for p in (d / "w" / "ctrl").iterdir())
                stem = name or "frictune_ctrl"
                assert files == sorted([f"{stem}.h", f"{stem}.c", "test_vectors.csv", "README.md"])

    prop()


def test_export_options_property(capsys):
    """Random --sample-time, --delay, --velocity-filter, --standstill, --observer and --name:
    the four files, or one line and no folder; never exit 1."""
    _export_property(FAST, capsys)


@pytest.mark.slow
def test_export_options_property_long(capsys):
    _export_property(LONG, capsys)
