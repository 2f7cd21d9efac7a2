"""`sim-inspect dynamics` on bad input: exit code 2 and a one-line message on stderr.

Covers wrong row lengths, mismatched batch sizes, non-finite numbers (NaN and an overflowing
literal), malformed JSON, JSON of the wrong shape, a missing key, and models that cannot be read
(missing file, not XML, not MJCF). A good call on the same model is checked first, so that a
failure here is about error handling and not about the model.
"""

from __future__ import annotations

import json

import mujoco
import numpy as np
import pytest
from conftest import AMP_HUMANOID, random_batch, run_sim_inspect_raw


@pytest.fixture(scope="module")
def good_batch():
    m = mujoco.MjModel.from_xml_path(str(AMP_HUMANOID))
    batch = random_batch(m, 2, np.random.default_rng(0))
    return {k: v.tolist() for k, v in batch.items()}


def _assert_rejected(proc, what: str) -> None:
    err = proc.stderr.decode(errors="replace").strip()
    assert proc.returncode == 2, (
        f"{what}: exit code {proc.returncode}, expected 2 (stderr: {err!r})"
    )
    assert err, f"{what}: exit code 2 but nothing on stderr"
    assert "\n" not in err, f"{what}: stderr has more than one line: {err!r}"


def test_good_input_is_accepted(sim_inspect, good_batch):
    proc = run_sim_inspect_raw(sim_inspect, ["dynamics", str(AMP_HUMANOID)], json.dumps(good_batch))
    assert proc.returncode == 0, proc.stderr.decode(errors="replace")
    out = json.loads(proc.stdout)
    assert len(out["qacc"]) == 2


def _mutated(batch: dict, key: str, fn) -> dict:
    new = json.loads(json.dumps(batch))
    new[key] = fn(new[key])
    return new


@pytest.mark.parametrize(
    ("what", "mutate"),
    [
        ("q row too short", lambda b: _mutated(b, "q", lambda r: [r[0][:-1], r[1]])),
        ("q row too long", lambda b: _mutated(b, "q", lambda r: [r[0], r[1] + [0.0]])),
        ("qd row too short", lambda b: _mutated(b, "qd", lambda r: [r[0][:-1], r[1]])),
        ("tau row too long", lambda b: _mutated(b, "tau", lambda r: [r[0] + [1.0], r[1]])),
        ("fewer qd rows than q rows", lambda b: _mutated(b, "qd", lambda r: r[:1])),
        ("more tau rows than q rows", lambda b: _mutated(b, "tau", lambda r: r + r[:1])),
        ("missing key tau", lambda b: {"q": b["q"], "qd": b["qd"]}),
        ("q not a list of rows", lambda b: _mutated(b, "q", lambda r: r[0])),
    ],
)
def test_bad_shapes_are_rejected(sim_inspect, good_batch, what, mutate):
    text = json.dumps(mutate(good_batch))
    _assert_rejected(run_sim_inspect_raw(sim_inspect, ["dynamics", str(AMP_HUMANOID)], text), what)


@pytest.mark.parametrize("key", ["q", "qd", "tau"])
@pytest.mark.parametrize("literal", ["NaN", "Infinity", "1e999"])
def test_non_finite_values_are_rejected(sim_inspect, good_batch, key, literal):
    # Python's json writes NaN/Infinity tokens; 1e999 is valid JSON that overflows a double.
    text = json.dumps(_mutated(good_batch, key, lambda r: [[0.5] + r[0][1:], r[1]]))
    text = text.replace(f'"{key}": [[0.5', f'"{key}": [[{literal}', 1)
    assert literal in text
    what = f"{literal} in {key}"
    _assert_rejected(run_sim_inspect_raw(sim_inspect, ["dynamics", str(AMP_HUMANOID)], text), what)


@pytest.mark.parametrize(
    ("what", "text"),
    [
        ("truncated JSON", '{"q": [[0.0, 1.0'),
        ("empty input", ""),
        ("not JSON at all", "q = 1, 2, 3"),
        ("a JSON array instead of an object", "[[0.0]]"),
        ("strings instead of numbers", '{"q": [["a"]], "qd": [["b"]], "tau": [["c"]]}'),
    ],
)
def test_malformed_json_is_rejected(sim_inspect, what, text):
    _assert_rejected(run_sim_inspect_raw(sim_inspect, ["dynamics", str(AMP_HUMANOID)], text), what)


def test_missing_model_is_rejected(sim_inspect, good_batch, tmp_path):
    path = tmp_path / "no_such_model.xml"
    proc = run_sim_inspect_raw(sim_inspect, ["dynamics", str(path)], json.dumps(good_batch))
    _assert_rejected(proc, "missing model file")


@pytest.mark.parametrize(
    ("what", "content"),
    [
        ("a file that is not XML", "this is not xml <<<"),
        ("XML that is not MJCF", "<robot name='r'><link name='a'/></robot>"),
        ("MJCF with an unclosed element", "<mujoco><worldbody><body name='a'></worldbody>"),
    ],
)
def test_unreadable_model_is_rejected(sim_inspect, good_batch, tmp_path, what, content):
    path = tmp_path / "bad.xml"
    path.write_text(content)
    proc = run_sim_inspect_raw(sim_inspect, ["dynamics", str(path)], json.dumps(good_batch))
    _assert_rejected(proc, what)
