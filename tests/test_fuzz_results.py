"""Property-based fuzzing of result files (format 2, one .npz): ``TrajectoryResult.load`` and
the commands that read a result.

Start: one real result (Example 1 on N = 20, solved once per module). Mutations:

* bytes: flip a bit, replace, insert or delete bytes, truncate, extend, at random offsets
  (biased towards the zip headers and the central directory, where a change is not just a CRC
  error);
* rebuilt archives (``np.savez``): one array replaced (NaN or inf rows, reversed or repeated
  time, a torque column too many, object arrays (pickles), empty arrays, other dtypes), a key
  missing or added, the summary JSON altered (values, invalid JSON, not an object, not UTF-8,
  another format version, no joints), the digest removed, altered or of another dtype; with
  the old digest kept or recomputed (a self-consistent file, so only the content checks can
  refuse it); and raw .npy members with hand-written headers (pickled dtype, huge shapes,
  Fortran order, members without .npy).

The contract: ``load`` returns a result equal to what was written (for the old digest: equal
to the original, which only a no-op mutation allows) or raises ResultFileError whose message
names the file; never another exception, never a message that mentions ``allow_pickle``.
Through the CLI (``show``, ``play --html``, ``robustness``): a file ``load`` refuses gives
exit 2 and one line naming it; any file: no traceback, no internal error.

The bugs this fuzzing found (zlib and npy-header errors escaping load, unchecked mu /
lam_points shapes and summary fields, an fd left open) are fixed; their regression tests are
at the end of the file. A new bug that cannot be fixed at once goes into ``KNOWN_LOAD_BUGS``
with a strict-xfail test, so that the fuzzing keeps looking for others.
``FIVEBAR_FUZZ_SCALE=10`` multiplies the number of examples (a longer exploration).
"""

from __future__ import annotations

import io
import json
import os
import struct
import warnings
import zipfile
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, event, given, reject, settings
from hypothesis import strategies as st

from fivebar_pin.cli import main
from fivebar_pin.errors import ResultFileError
from fivebar_pin.examples import load_fivebar
from fivebar_pin.ocp.transcription import TranscriptionSettings
from fivebar_pin.planner import plan_switch
from fivebar_pin.result import ARRAY_KEYS, DIGEST_KEY, SUMMARY_KEY, TrajectoryResult, content_digest
from conftest import example1_problem

SCALE = float(os.environ.get("FIVEBAR_FUZZ_SCALE", "1"))  # > 1 to explore longer


def _n(examples: int) -> int:
    return max(1, int(examples * SCALE))


FUZZ = dict(deadline=None, database=None, print_blob=True,
            suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow])


# Open bugs found by this fuzzing, each with a strict-xfail regression test at the end of the file:
# exception type escaping load -> that test. A draw that reaches one is discarded, so the
# fuzzing keeps looking for new ones. Remove an entry when its bug is fixed.
KNOWN_LOAD_BUGS: dict = {}  # none open (the first five found are fixed, tests at the end)


# ---------------------------------------------------------------------- the original
class Original:
    def __init__(self, path: Path):
        self.path = path
        self.data = path.read_bytes()
        self.result = TrajectoryResult.load(path)
        with np.load(path) as npz:
            self.members = {k: np.array(npz[k]) for k in npz.files}
        self.summary_text = self.members[SUMMARY_KEY].tobytes()
        self.summary = json.loads(self.summary_text)
        with zipfile.ZipFile(path) as z:
            self.headers = [i.header_offset for i in z.infolist()]
        self.central = self.data.find(b"PK\x01\x02")  # start of the central directory


@pytest.fixture(scope="module")
def original(tmp_path_factory) -> Original:
    mech = load_fivebar()
    problem = example1_problem(mech)
    result = plan_switch(problem, TranscriptionSettings(N=20, Nc=4), quiet=True)
    assert result.accepted
    return Original(result.save(tmp_path_factory.mktemp("original") / "example1"))


def same_result(a: TrajectoryResult, arrays: dict, summary: dict) -> bool:
    return (set(a.arrays) == set(arrays)
            and all(a.arrays[k].dtype == arrays[k].dtype and a.arrays[k].shape == arrays[k].shape
                    and np.array_equal(a.arrays[k], arrays[k],
                                       equal_nan=arrays[k].dtype.kind in "fc") for k in arrays)
            and json.dumps(a.summary, sort_keys=True) == json.dumps(summary, sort_keys=True))


# ---------------------------------------------------------------------- byte mutations
@st.composite
def byte_mutation(draw, orig: Original):
    """(description, mutated bytes): 1-3 edits of the original's bytes."""
    data = bytearray(orig.data)
    ops = []
    for _ in range(draw(st.integers(1, 3))):
        n = len(data)
        if n == 0:
            break
        hot = [h for h in orig.headers if h < n] + [min(orig.central, n - 1), max(0, n - 22)]
        offset = draw(st.one_of(
            st.integers(0, n - 1),
            st.builds(lambda h, d, n=n: min(max(h + d, 0), n - 1), st.sampled_from(hot),
                      st.integers(0, 60)),
            st.integers(max(0, orig.central - 10), n - 1) if orig.central < n else st.just(0),
        ))
        op = draw(st.sampled_from(["flip", "replace", "insert", "delete", "truncate", "extend"]))
        if op == "flip":
            data[offset] ^= 1 << draw(st.integers(0, 7))
        elif op == "replace":
            chunk = draw(st.binary(min_size=1, max_size=8))
            data[offset:offset + len(chunk)] = chunk
        elif op == "insert":
            data[offset:offset] = draw(st.binary(min_size=1, max_size=8))
        elif op == "delete":
            del data[offset:offset + draw(st.integers(1, 64))]
        elif op == "truncate":
            del data[offset:]
        else:
            data += draw(st.one_of(st.binary(min_size=1, max_size=64),
                                   st.just(orig.data[-22:]), st.just(b"PK\x05\x06" + bytes(18))))
        ops.append(f"{op}@{offset}")
    return "bytes " + " ".join(ops), bytes(data)


# ---------------------------------------------------------------------- rebuilt archives
MUST_FAIL = "must fail"  # an invalid file even with a recomputed digest
MAY_LOAD = "may load"  # a self-consistent, valid file once the digest is recomputed
# a self-consistent file that load should refuse but accepts: a known bug (see its test)


def _rows(arr):
    return arr.shape[0] if arr.ndim else 0


@st.composite
def structural_mutation(draw, orig: Original):
    """(description, members, expectation, summary_text): a rebuilt archive's members."""
    members = {k: v.copy() for k, v in orig.members.items()}
    text = orig.summary_text
    key = draw(st.sampled_from(sorted(k for k in members if k not in (SUMMARY_KEY, DIGEST_KEY))))
    essential = key in ARRAY_KEYS
    kind = draw(st.sampled_from([
        "nan_row", "inf_value", "reverse_t", "repeat_t", "tau_columns", "empty", "object",
        "pickled_list", "missing", "last_axis", "complex", "string", "bool", "float32", "int_t", "scalar",
        "transpose", "extra_key", "summary_value", "summary_invalid_json", "summary_not_object",
        "summary_not_utf8", "summary_format", "summary_no_joints", "summary_extra_joint",
        "summary_dtype", "summary_2d", "summary_missing", "digest_missing", "digest_altered",
        "digest_bytes", "digest_1d", "summary_nan", "summary_missing_field"]))
    expect = MUST_FAIL
    detail = ""
    if kind == "nan_row":
        arr = members[key].astype(float)
        if arr.size:
            arr[draw(st.integers(0, _rows(arr) - 1)) if arr.ndim else ...] = np.nan
        members[key] = arr
        expect = MUST_FAIL if essential else MAY_LOAD
    elif kind == "inf_value":
        arr = members[key].astype(float)
        flat = arr.reshape(-1)
        if flat.size:
            flat[draw(st.integers(0, flat.size - 1))] = draw(st.sampled_from([np.inf, -np.inf]))
        members[key] = arr
        expect = MUST_FAIL if essential else MAY_LOAD
    elif kind == "reverse_t":
        key = draw(st.sampled_from(["t", "t_points"]))
        members[key] = members[key][::-1].copy()
    elif kind == "repeat_t":
        t = members["t"].copy()
        i = draw(st.integers(1, t.size - 1))
        t[i] = t[i - 1]
        key, members["t"] = "t", t
    elif kind == "tau_columns":
        key = draw(st.sampled_from(["tau", "tau_points"]))
        arr = members[key]
        extra = np.zeros(arr.shape[:-1] + (1,))
        members[key] = (np.concatenate([arr, extra], axis=-1) if draw(st.booleans())
                        else arr[..., :-1].copy())
    elif kind == "last_axis":
        arr = members[key]
        if arr.ndim:
            members[key] = np.concatenate([arr, arr[..., :1]], axis=-1)
        expect = MAY_LOAD if not essential else MUST_FAIL
    elif kind == "empty":
        members[key] = np.zeros((0,) + members[key].shape[1:])
        expect = MUST_FAIL if essential else MAY_LOAD
    elif kind == "object":
        members[key] = members[key].astype(object)
    elif kind == "pickled_list":
        members[key] = np.array([{"evil": 1}, [1, 2]], dtype=object)
    elif kind == "missing":
        del members[key]
        expect = MUST_FAIL if essential else MAY_LOAD
    elif kind == "complex":
        members[key] = members[key].astype(complex)
        expect = MUST_FAIL if essential else MAY_LOAD
    elif kind == "string":
        members[key] = members[key].astype(str)
        expect = MUST_FAIL if essential else MAY_LOAD
    elif kind == "bool":
        members[key] = members[key] != 0
        expect = MUST_FAIL if essential else MAY_LOAD
    elif kind == "float32":
        members[key] = members[key].astype(np.float32)
        expect = MAY_LOAD
    elif kind == "int_t":
        key = "t"
        members["t"] = np.arange(members["t"].size)
        # integer times are numeric, finite and increasing, but t_points leave their elements
    elif kind == "scalar":
        members[key] = np.array(1.0)
        expect = MUST_FAIL if essential else MAY_LOAD
    elif kind == "transpose":
        members[key] = members[key].T.copy()
        expect = MUST_FAIL if essential and members[key].ndim > 1 else MAY_LOAD
    elif kind == "extra_key":
        members[draw(st.sampled_from(["extra", "t.npy", "__pycache__", "q_paper2"]))] = np.ones(3)
        expect = MAY_LOAD
    else:  # summary and digest
        summary = dict(orig.summary)
        if kind == "summary_value":  # any field, any JSON value
            field = draw(st.sampled_from(sorted(summary)))
            summary[field] = draw(st.one_of(
                st.sampled_from([None, "x", [1], {"a": 1}, float("nan"), -1, 1e308, True, []]),
                st.floats(), st.text(max_size=5)))
            detail = f" field={field}"
            expect = MAY_LOAD
        elif kind == "summary_nan":
            summary["joule_energy_J"] = float("nan")
            expect = MAY_LOAD
        elif kind == "summary_missing_field":
            field = draw(st.sampled_from(sorted(summary)))
            del summary[field]
            detail = f" field={field}"
            expect = MAY_LOAD
        elif kind == "summary_format":
            summary["format_version"] = draw(st.sampled_from([1, 3, "2", 2.0, None, True]))
            expect = MAY_LOAD if summary["format_version"] == 2 else MUST_FAIL
        elif kind == "summary_no_joints":
            summary[draw(st.sampled_from(["joint_names", "actuated_joints"]))] = []
        elif kind == "summary_extra_joint":
            summary["actuated_joints"] = list(summary["actuated_joints"]) + ["C"]
        if kind.startswith("summary_") and kind not in ("summary_invalid_json",
                                                         "summary_not_object",
                                                         "summary_not_utf8", "summary_dtype",
                                                         "summary_2d", "summary_missing"):
            text = json.dumps(summary, indent=2, sort_keys=True).encode()
        elif kind == "summary_invalid_json":
            text = text[: draw(st.integers(0, len(text) - 1))]
        elif kind == "summary_not_object":
            text = draw(st.sampled_from([b"[]", b"null", b"2", b'"x"', b"NaN"]))
        elif kind == "summary_not_utf8":
            text = b"\xff\xfe" + text
        key = SUMMARY_KEY if kind.startswith("summary") else DIGEST_KEY
        members[SUMMARY_KEY] = np.frombuffer(text, np.uint8).copy()
        if kind == "summary_dtype":
            members[SUMMARY_KEY] = members[SUMMARY_KEY].astype(np.int16)
        elif kind == "summary_2d":
            members[SUMMARY_KEY] = members[SUMMARY_KEY][None, :]
        elif kind in ("summary_missing", "digest_missing"):
            del members[key]
        elif kind == "digest_altered":
            d = str(members[DIGEST_KEY])
            members[DIGEST_KEY] = np.array(("0" if d[0] != "0" else "1") + d[1:])
        elif kind == "digest_bytes":
            members[DIGEST_KEY] = np.array(str(members[DIGEST_KEY]).encode())
        elif kind == "digest_1d":
            members[DIGEST_KEY] = members[DIGEST_KEY][None]
    redigest = draw(st.booleans())
    if redigest and DIGEST_KEY in members and SUMMARY_KEY in members and \
            not kind.startswith("digest"):
        arrays = {k: v for k, v in members.items() if k not in (SUMMARY_KEY, DIGEST_KEY)}
        summary_bytes = members[SUMMARY_KEY]
        if summary_bytes.dtype == np.uint8 and summary_bytes.ndim == 1 and \
                not any(v.dtype == object for v in arrays.values()):
            members[DIGEST_KEY] = np.array(content_digest(arrays, summary_bytes.tobytes()))
    else:
        redigest = False
    if not redigest:
        expect = MUST_FAIL  # content changed under the old digest (or a no-op)
    return f"rebuild {kind} {key}{detail} redigest={redigest}", members, expect


def write_members(path: Path, members: dict, compressed: bool) -> None:
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        (np.savez_compressed if compressed else np.savez)(path, **members)


# ---------------------------------------------------------------------- raw .npy members
def _npy(header: dict | str, payload: bytes, version=(1, 0)) -> bytes:
    text = header if isinstance(header, str) else repr(header)
    text = text + " " * ((64 - (10 + len(text) + 1) % 64) % 64) + "\n"
    fmt = "<H" if version == (1, 0) else "<I"
    return b"\x93NUMPY" + bytes(version) + struct.pack(fmt, len(text)) + text.encode("latin1") \
        + payload


@st.composite
def raw_member_mutation(draw, orig: Original):
    """A zip whose members are the original's, one of them replaced by a hand-made .npy."""
    key = draw(st.sampled_from(["t", "q", "w", SUMMARY_KEY, DIGEST_KEY]))
    arr = orig.members[key]
    shape = arr.shape
    kind = draw(st.sampled_from(["pickle_descr", "huge_shape", "negative_shape", "fortran",
                                 "bad_header", "short_payload", "no_npy_suffix", "duplicate",
                                 "wrong_descr", "version3", "stored_bomb", "not_dict"]))
    payload = np.ascontiguousarray(arr).tobytes()
    descr = np.lib.format.dtype_to_descr(arr.dtype)
    name, data = key + ".npy", None
    if kind == "pickle_descr":
        data = _npy({"descr": "|O", "fortran_order": False, "shape": shape}, b"\x80\x04N.")
    elif kind == "huge_shape":
        data = _npy({"descr": descr, "fortran_order": False,
                     "shape": (draw(st.sampled_from([2 ** 40, 2 ** 62, 10 ** 30])),)}, payload)
    elif kind == "negative_shape":
        data = _npy({"descr": descr, "fortran_order": False, "shape": (-1,)}, payload)
    elif kind == "fortran":
        data = _npy({"descr": descr, "fortran_order": True, "shape": shape}, payload)
    elif kind == "bad_header":
        data = _npy(draw(st.sampled_from(["{'descr': '<f8'", "{}", "__import__('os')",
                                          "{'descr': '<f8', 'fortran_order': False}"])), payload)
    elif kind == "short_payload":
        data = _npy({"descr": descr, "fortran_order": False, "shape": shape},
                    payload[: draw(st.integers(0, max(0, len(payload) - 1)))])
    elif kind == "no_npy_suffix":
        name, data = key, payload
    elif kind == "duplicate":
        data = _npy({"descr": descr, "fortran_order": False, "shape": shape}, payload)
    elif kind == "wrong_descr":
        data = _npy({"descr": draw(st.sampled_from(["<f4", "<c16", "|S8", "<M8[s]", "|V8",
                                                    "[('a', '<f8')]", "<q"])),
                     "fortran_order": False, "shape": shape}, payload)
    elif kind == "version3":
        data = _npy({"descr": descr, "fortran_order": False, "shape": shape}, payload, (3, 0))
    elif kind == "not_dict":
        data = _npy("[1, 2, 3]", payload)
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w", zipfile.ZIP_DEFLATED) as z, zipfile.ZipFile(orig.path) as src:
        for info in src.infolist():
            if info.filename == key + ".npy" and kind != "duplicate":
                continue
            z.writestr(info.filename, src.read(info.filename))
        if kind == "stored_bomb":  # a member whose declared size is absurd
            z.writestr(name, b"\x00" * 1024)
        else:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")  # "Duplicate name"
                z.writestr(name, data)
    out = buf.getvalue()
    if kind == "stored_bomb":  # patch the uncompressed size fields of the last member
        cd = out.rfind(b"PK\x01\x02")
        out = out[:cd + 24] + struct.pack("<I", 0xFFFFFFF0) + out[cd + 28:]
    return f"raw {kind} {key}", out


# ---------------------------------------------------------------------- any mutation
@st.composite
def mutated_file(draw, orig: Original, directory: Path):
    """Write a mutated file into ``directory``; (description, path, expectation, written
    arrays and summary or None)."""
    path = directory / draw(st.sampled_from(["m.npz", "with space.npz", "é.npz", "m.json.npz"]))
    which = draw(st.sampled_from(["bytes", "bytes", "rebuild", "rebuild", "raw"]))
    written = None
    if which == "bytes":
        desc, data = draw(byte_mutation(orig))
        path.write_bytes(data)
        expect = MUST_FAIL
    elif which == "raw":
        desc, data = draw(raw_member_mutation(orig))
        path.write_bytes(data)
        expect = MUST_FAIL
    else:
        desc, members, expect = draw(structural_mutation(orig))
        write_members(path, members, compressed=draw(st.booleans()))
        written = members
    event(desc.split(" redigest")[0].rsplit(" ", 1)[0] if which == "rebuild" else desc.split("@")[0])
    return desc, path, expect, written


def check_load(orig: Original, desc, path: Path, expect, written):
    """The contract of TrajectoryResult.load; returns the loaded result or None."""
    try:
        loaded = TrajectoryResult.load(path)
    except ResultFileError as exc:
        msg = str(exc)
        assert str(path) in msg, (desc, msg)
        assert "allow_pickle" not in msg, (desc, msg)
        assert "\n" not in msg, (desc, msg)
        event("load: ResultFileError " + msg[len(str(path)) + 2:][:30])
        return None
    except Exception as exc:  # noqa: BLE001 - the property under test
        if type(exc) in KNOWN_LOAD_BUGS:
            reject()
        pytest.fail(f"{desc}: load raised {type(exc).__name__}: {exc}")
    event("load: ok")
    if same_result(loaded, orig.result.arrays, orig.result.summary):
        return loaded  # a no-op (zip metadata, trailing bytes, compression)
    assert expect == MAY_LOAD, f"{desc}: load accepted a changed file"
    arrays = {k: v for k, v in written.items() if k not in (SUMMARY_KEY, DIGEST_KEY)}
    summary = json.loads(written[SUMMARY_KEY].tobytes())
    assert same_result(loaded, arrays, TrajectoryResult({}, summary).summary), \
        f"{desc}: loaded something else than was written"
    return loaded


# ---------------------------------------------------------------------- the tests
@settings(max_examples=_n(500), **FUZZ)
@given(data=st.data())
def test_fuzz_load(data, original, tmp_path):
    desc, path, expect, written = data.draw(mutated_file(original, tmp_path), label="mutation")
    check_load(original, desc, path, expect, written)


@settings(max_examples=_n(80), **FUZZ)
@given(data=st.data())
def test_fuzz_commands_on_mutated_files(data, original, tmp_path, capfd):
    desc, path, expect, written = data.draw(mutated_file(original, tmp_path), label="mutation")
    loaded = check_load(original, desc, path, expect, written)
    command = data.draw(st.sampled_from(["show", "show --json", "robustness", "play --html"]),
                        label="command").split()
    argv = command[:1] + [str(path)] + command[1:]
    if command[0] == "play":
        argv.append(str(tmp_path / "page.html"))
    capfd.readouterr()
    code = main(argv)
    out, err = capfd.readouterr()
    event(f"{command[0]}: exit {code}")
    assert "Traceback" not in err, (desc, argv, err)
    assert "internal error" not in err, (desc, argv, err)
    assert code in (0, 1, 2), (desc, argv, code, err)
    lines = err.strip().splitlines()
    if loaded is None:
        assert code == 2, (desc, argv, code, err)
        assert len(lines) == 1 and lines[0].startswith(f"fivebar-pin {command[0]}: error: "), \
            (desc, err)
        assert str(path) in lines[0], (desc, err)
    elif code == 2:
        assert len(lines) == 1 and lines[0].startswith("fivebar-pin"), (desc, err)
    assert not [p for p in tmp_path.iterdir() if p.name.endswith(".tmp")], (desc, "temporary left")


def test_unmutated_copy_loads_equal(original, tmp_path):
    copy = tmp_path / "copy.npz"
    copy.write_bytes(original.data)
    assert same_result(TrajectoryResult.load(copy), original.result.arrays,
                       original.result.summary)


# ---------------------------------------------------------------------- bugs found (regressions)
def _deflate_data(orig: Original, member: str) -> range:
    """Offsets of ``member``'s compressed bytes in the original file."""
    with zipfile.ZipFile(orig.path) as z:
        info = z.getinfo(member)
    name_len, extra_len = struct.unpack("<HH", orig.data[info.header_offset + 26:
                                                         info.header_offset + 30])
    start = info.header_offset + 30 + name_len + extra_len
    return range(start, start + info.compress_size)


def test_corrupt_deflate_stream_is_a_result_file_error(original, tmp_path, capfd):
    bad = tmp_path / "flipped.npz"
    escaped = []
    for offset in list(_deflate_data(original, "t.npy"))[:40]:
        for bit in range(8):
            data = bytearray(original.data)
            data[offset] ^= 1 << bit
            bad.write_bytes(data)
            try:
                TrajectoryResult.load(bad)
            except ResultFileError as exc:
                assert str(bad) in str(exc)
            except Exception as exc:  # noqa: BLE001
                escaped.append((offset, bit, type(exc).__name__, str(exc)))
        if escaped:
            break
    assert not escaped, f"load raised other than ResultFileError: {escaped[:3]}"
    # and through the CLI: exit 2, one line
    code = main(["show", str(bad)])
    err = capfd.readouterr().err
    assert code == 2 and "internal error" not in err, err


def _replace_member(orig: Original, member: str, data: bytes) -> bytes:
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w", zipfile.ZIP_DEFLATED) as z, zipfile.ZipFile(orig.path) as src:
        for info in src.infolist():
            z.writestr(info.filename, data if info.filename == member else src.read(info))
    return buf.getvalue()


def test_npy_header_that_does_not_parse_is_a_result_file_error(original, tmp_path, capfd):
    bad = tmp_path / "header.npz"
    bad.write_bytes(_replace_member(original, "t.npy", _npy("{'descr': '<f8'", b"")))
    try:
        TrajectoryResult.load(bad)
    except ResultFileError as exc:
        assert str(bad) in str(exc)
    except Exception as exc:  # noqa: BLE001
        raise AssertionError(f"load raised {type(exc).__name__}: {exc}") from None
    code = main(["show", str(bad)])
    err = capfd.readouterr().err
    assert code == 2 and "internal error" not in err, err


def _resave(orig: Original, path: Path, **changes) -> Path:
    """A self-consistent file (digest recomputed by save) with some arrays changed."""
    arrays = dict(orig.result.arrays, **changes)
    return TrajectoryResult(arrays, orig.result.summary).save(path)


def test_load_checks_the_shapes_of_mu_and_lam_points(original, tmp_path, capfd):
    res = original.result.arrays
    bad_mu = _resave(original, tmp_path / "mu", mu=np.zeros((0, res["mu"].shape[1])))
    lam = res["lam_points"]
    bad_lam = _resave(original, tmp_path / "lam",
                      lam_points=np.concatenate([lam, lam[..., :1]], axis=-1))
    code = main(["switch", "--example", "1", "--N", "8", "--max-iter", "0", "--quiet",
                 "--out", str(tmp_path / "out"), "--guess", str(bad_lam)])
    err = capfd.readouterr().err
    assert "internal error" not in err, err
    assert code == 2, err
    for bad in (bad_mu, bad_lam):
        with pytest.raises(ResultFileError, match="shape"):
            TrajectoryResult.load(bad)


@pytest.mark.parametrize("field", ["joint_names", "actuated_joints"])
@pytest.mark.parametrize("value", [None, 4.0])
def test_load_refuses_joint_lists_that_are_not_lists(original, tmp_path, field, value):
    summary = dict(original.result.summary, **{field: value})
    bad = TrajectoryResult(original.result.arrays, summary).save(tmp_path / "joints")
    try:
        TrajectoryResult.load(bad)
    except ResultFileError as exc:
        assert str(bad) in str(exc)
    except Exception as exc:  # noqa: BLE001
        raise AssertionError(f"load raised {type(exc).__name__}: {exc}") from None
    else:
        raise AssertionError("load accepted it")


@pytest.mark.parametrize("argv, field, value", [
    (["show"], "status", "DELETE"),  # e.g. TrajectoryResult(arrays, {joints only}).save(...)
    (["show"], "r_v_mps", None),
    (["play", "--html", "PAGE"], "crossings_s", "x"),
    (["robustness"], "joule_energy_J", "x"),
])
def test_commands_on_a_result_with_an_unusual_summary(original, tmp_path, capfd, argv, field,
                                                      value):
    summary = dict(original.result.summary)
    if value == "DELETE":
        del summary[field]
    else:
        summary[field] = value
    path = TrajectoryResult(original.result.arrays, summary).save(tmp_path / "unusual")
    with pytest.raises(ResultFileError, match=f"summary's '{field}' is"):
        TrajectoryResult.load(path)  # its digest is right, but a field the tools read is not
    argv = [argv[0], str(path)] + [str(tmp_path / "p.html") if a == "PAGE" else a
                                   for a in argv[1:]]
    code = main(argv)
    err = capfd.readouterr().err
    assert "internal error" not in err and "Traceback" not in err, err
    assert code == 2, err
    assert len(err.strip().splitlines()) == 1 and field in err, err


def test_load_of_a_corrupt_zip_closes_the_file(original, tmp_path):
    import gc

    bad = tmp_path / "truncated.npz"
    bad.write_bytes(original.data[: len(original.data) // 2])
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        with pytest.raises(ResultFileError):
            TrajectoryResult.load(bad)
        gc.collect()
    leaks = [str(w.message) for w in caught if issubclass(w.category, ResourceWarning)]
    assert not leaks, leaks
