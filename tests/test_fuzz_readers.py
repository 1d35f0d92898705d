"""Property: the survey, field, obstacle and plan readers give a result or a MissionError
(exit 2) for *any* input, never another exception and never a hang.

Arbitrary bytes find the decoding paths; near-valid documents (a valid file with one value
replaced, one key dropped, nesting added) reach the checks behind the parser. The readers are
called in-process (fast); a few CLI runs check the same end to end. Every example is bounded by
``deadline`` and the whole file by ``max_examples``.
"""

from __future__ import annotations

import copy
import json
import os
import subprocess
import sys
from datetime import timedelta
from pathlib import Path
from typing import Any

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from test_fieldio import FRAME, SQUARE, collection, feature, polygon

from mission.errors import MissionError
from mission.fieldio import read_field, read_obstacles
from mission.planfile import load_plan, plan_path, plan_problem
from mission.survey import read_survey

ROOT = Path(__file__).resolve().parent.parent
DATA = Path(__file__).parent / "data"
FUZZ = settings(
    max_examples=int(os.environ.get("FUZZ_EXAMPLES", "100")),  # more locally, for a deeper run
    deadline=timedelta(seconds=5),  # generous on a loaded machine; a hang still fails
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large],
)

# Integers of hundreds to thousands of digits: valid JSON, beyond the float range, under
# Python's 4300-digit int limit (so they parse as int, then overflow float()).
HUGE_INT = st.builds(
    lambda n, neg: (-1 if neg else 1) * (10**n - 1), st.integers(300, 4000), st.booleans()
)

# JSON values of every kind, with the numbers and strings that tend to break readers.
JSON = st.recursive(
    st.none()
    | st.booleans()
    | st.integers(min_value=-(2**70), max_value=2**70)
    | HUGE_INT
    | st.floats(allow_nan=True, allow_infinity=True)
    | st.sampled_from([0, -1, 1e308, -1e308, 91.0, 181.0, 1e-320, ""])
    | st.text(max_size=12),
    lambda inner: (
        st.lists(inner, max_size=4) | st.dictionaries(st.text(max_size=8), inner, max_size=4)
    ),
    max_leaves=12,
)


@pytest.fixture(scope="module")
def workdir(tmp_path_factory) -> Path:
    return tmp_path_factory.mktemp("fuzz")


def _plan_doc() -> dict:
    from test_mavlink_items import make_plan

    return make_plan(obstacle_vertices=8)


FIELD_DOC = feature(polygon([(-10, -10), (60, -10), (60, 60), (-10, 60)]), name="field")
OBSTACLES_DOC = collection(feature(polygon(SQUARE), name="shed"))
SURVEY_GEOJSON = json.loads((DATA / "survey_points.geojson").read_text())
SURVEY_CSV = (DATA / "survey_latlon.csv").read_bytes()
PLAN_DOC = _plan_doc()


def _paths(doc: Any, prefix: tuple = ()) -> list[tuple]:
    """Every path to a sub-value (dict key or list index), the root included."""
    out = [prefix]
    if len(prefix) > 12:
        return out  # inside nesting a mutation added: deep enough
    if isinstance(doc, dict):
        for k, v in doc.items():
            out += _paths(v, (*prefix, k))
    elif isinstance(doc, list):
        for i, v in enumerate(doc[:6]):  # long lists: their first entries stand for the rest
            out += _paths(v, (*prefix, i))
    return out


def _mutate(doc: Any, data: st.DataObject) -> Any:
    """One or two of: replace a value, drop a key, wrap a value in deep nesting."""
    doc = copy.deepcopy(doc)
    for _ in range(data.draw(st.integers(1, 2))):
        if _depth(doc) > 40:
            break  # nested already: more would only exercise this helper
        paths = _paths(doc)
        path = data.draw(st.sampled_from(paths))
        action = data.draw(st.sampled_from(["replace", "drop", "nest", "huge"]))
        if not path:
            if action == "replace":
                doc = data.draw(JSON)
            continue
        parent = doc
        for key in path[:-1]:
            parent = parent[key]
        last = path[-1]
        if action == "drop" and isinstance(parent, dict):
            del parent[last]
        elif action == "drop" and isinstance(parent, list):
            parent.pop(last)
        elif action == "huge" and _is_number(parent[last]):
            parent[last] = data.draw(HUGE_INT)  # where a number belongs: the likeliest crash
        elif action == "nest":
            value = parent[last]
            for _ in range(data.draw(st.sampled_from([2, 50, 900, 5000]))):
                value = [value]
            parent[last] = value
        else:
            parent[last] = data.draw(JSON)
    return doc


def _is_number(value: Any) -> bool:
    return isinstance(value, int | float) and not isinstance(value, bool)


def _depth(doc: Any) -> int:
    depth = 0
    while isinstance(doc, list | dict) and doc and depth <= 40:
        doc = doc[0] if isinstance(doc, list) else next(iter(doc.values()))
        depth += 1
    return depth


def _dump(doc: Any) -> bytes:
    """JSON text; very deep nesting is written by hand (json.dumps would recurse too deep)."""
    try:
        return json.dumps(doc).encode()
    except (RecursionError, ValueError):
        return b"[" * 3000 + b"]" * 3000


def _survey(path: Path) -> None:
    read_survey(path)


def _field(path: Path) -> None:
    read_field(path, FRAME)


def _obstacles(path: Path) -> None:
    read_obstacles(path, FRAME, read_field(_write_field_once(), FRAME))


_FIELD_FILE: list[Path] = []


def _write_field_once() -> Path:
    if not _FIELD_FILE:
        import tempfile

        fd, name = tempfile.mkstemp(suffix=".geojson")
        with os.fdopen(fd, "w") as fh:
            json.dump(FIELD_DOC, fh)
        _FIELD_FILE.append(Path(name))
    return _FIELD_FILE[0]


def _plan(path: Path) -> None:
    plan = load_plan(path)
    plan_problem(plan)  # what `mission validate` does next with what load_plan accepted
    plan_path(plan)


READERS = {
    "survey.csv": _survey,
    "survey.geojson": _survey,
    "survey": _survey,  # no extension: sniffed
    "field.geojson": _field,
    "obstacles.geojson": _obstacles,
    "plan.json": _plan,
}


def _check(reader, path: Path, content: bytes) -> None:
    path.write_bytes(content)
    try:
        reader(path)
    except MissionError as exc:
        assert exc.exit_code == 2, exc
        assert str(path) in str(exc) or path.name in str(exc), f"message does not name it: {exc}"


@pytest.mark.parametrize("name", sorted(READERS))
@FUZZ
@given(content=st.binary(max_size=600))
def test_any_bytes_give_a_result_or_exit_2(workdir: Path, name: str, content: bytes) -> None:
    _check(READERS[name], workdir / name, content)


@pytest.mark.parametrize("name", sorted(READERS))
@FUZZ
@given(
    prefix=st.sampled_from([b"{", b"[", b"\xef\xbb\xbf{", b"\xff\xfe", b"id,lat,lon\n"]),
    rest=st.text(alphabet='{}[]":,.-0123456789eE ntrufalsNI\\\n\x00', max_size=300),
)
def test_json_and_csv_shaped_text(workdir: Path, name: str, prefix: bytes, rest: str) -> None:
    _check(READERS[name], workdir / name, prefix + rest.encode("utf-8"))


BASES = {
    "survey.geojson": SURVEY_GEOJSON,
    "field.geojson": FIELD_DOC,
    "obstacles.geojson": OBSTACLES_DOC,
    "plan.json": PLAN_DOC,
}


@pytest.mark.parametrize("name", sorted(BASES))
@FUZZ
@given(data=st.data())
def test_near_valid_documents(workdir: Path, name: str, data: st.DataObject) -> None:
    doc = _mutate(BASES[name], data)
    _check(READERS[name], workdir / name, _dump(doc))


@FUZZ
@given(data=st.data())
def test_near_valid_csv(workdir: Path, data: st.DataObject) -> None:
    text = bytearray(SURVEY_CSV)
    for _ in range(data.draw(st.integers(1, 4))):
        i = data.draw(st.integers(0, len(text)))
        op = data.draw(st.sampled_from(["insert", "replace", "delete"]))
        piece = data.draw(
            st.sampled_from([b",", b";", b'"', b"\n", b"\x00", b"nan", b"1e308", b"-", b"\r"])
            | st.binary(max_size=3)
        )
        if op == "insert":
            text[i:i] = piece
        elif op == "replace":
            text[i : i + len(piece)] = piece
        else:
            del text[i : i + 3]
    _check(_survey, workdir / "survey.csv", bytes(text))


def test_the_bases_are_valid(workdir: Path) -> None:
    """The mutations start from files the readers accept (else they test nothing)."""
    for name, doc in BASES.items():
        path = workdir / f"base-{name}"
        path.write_bytes(_dump(doc))
        READERS[name](path)


CLI_CASES = [
    (["plan", "{f}"], b"[" * 100_000),
    (["plan", "{f}", "--field", "{f}"], b'{"type": "Feature", "geometry": ' * 5000),
    (["validate", "--plan", "{f}"], b"\x00\xff garbage"),
    (["plan", "{f}"], b"id,lat,lon\nw\x00,45.8,15.9\n"),
]


@pytest.mark.parametrize(("argv_tail", "content"), CLI_CASES)
def test_cli_in_process_exits_2(tmp_path: Path, capsys, argv_tail: list[str], content: bytes):
    from mission.cli import main

    f = tmp_path / ("in.geojson" if b"Feature" in content else "in.json")
    if content.startswith(b"id,"):
        f = tmp_path / "in.csv"
    f.write_bytes(content)
    argv = [a.replace("{f}", str(f)) for a in argv_tail]
    if argv[0] == "plan":
        argv += ["-o", str(tmp_path / "out.json")]
    assert main(argv) == 2
    assert str(f) in capsys.readouterr().err
    assert not (tmp_path / "out.json").exists()


@pytest.mark.parametrize(("argv_tail", "content"), [CLI_CASES[0], CLI_CASES[3]])
def test_cli_exits_2_without_traceback(tmp_path: Path, argv_tail: list[str], content: bytes):
    f = tmp_path / ("in.json" if "--plan" in argv_tail or b"[" in content[:1] else "in.csv")
    if b"Feature" in content:
        f = tmp_path / "in.geojson"
    f.write_bytes(content)
    argv = [a.replace("{f}", str(f)) for a in argv_tail]
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    proc = subprocess.run(
        [sys.executable, "-m", "mission", *argv, "-o", str(tmp_path / "out.json")]
        if argv[0] == "plan"
        else [sys.executable, "-m", "mission", *argv],
        capture_output=True,
        text=True,
        timeout=120,
        env=env,
        cwd=tmp_path,
    )
    assert proc.returncode == 2, proc.stderr
    assert "Traceback" not in proc.stderr and str(f) in proc.stderr, proc.stderr
    assert not (tmp_path / "out.json").exists()


@pytest.fixture(scope="module")
def small_log(tmp_path_factory) -> bytes:
    from test_replay_hostile import _log

    return _log(tmp_path_factory.mktemp("log") / "run.mcap", fixes=5).read_bytes()


@FUZZ
@given(data=st.data())
def test_damaged_run_logs_read_or_exit_2(workdir: Path, small_log: bytes, data) -> None:
    """The run-log reader under the same rule: a cut, flipped or spliced log is read up to the
    damage or refused with RunLogError (exit 2 in `mission analyze`)."""
    from replay.logformat import RunLogError, read_run_log

    buf = bytearray(small_log)
    for _ in range(data.draw(st.integers(1, 3))):
        i = data.draw(st.integers(0, len(buf) - 1))
        op = data.draw(st.sampled_from(["flip", "cut", "insert", "set64"]))
        if op == "flip":
            buf[i] ^= data.draw(st.integers(1, 255))
        elif op == "cut":
            del buf[i:]
            if not buf:
                break
        elif op == "insert":
            buf[i:i] = data.draw(st.binary(min_size=1, max_size=16))
        else:  # a length or size field set to something huge
            buf[i : i + 8] = data.draw(st.sampled_from([2**63 - 1, 2**32, 1 << 30])).to_bytes(
                8, "little"
            )
    path = workdir / "run.mcap"
    path.write_bytes(bytes(buf))
    try:
        log = read_run_log(path, require_plan=False, require_trajectory=False)
    except RunLogError as exc:
        assert str(path) in str(exc)
    else:
        assert log.path == str(path)
