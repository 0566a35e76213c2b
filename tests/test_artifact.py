"""Manifold artifact: exact round trip, atomic writes, corrupt and foreign files refused."""

from __future__ import annotations

import json

import numpy as np
import pytest

import stsopt
from stsopt.errors import ArtifactError


@pytest.fixture(scope="module")
def small_manifold(problem):
    p = problem.with_overrides({"variant": "functional", "basis.n": 4, "sampling.constraint_samples": 11,
                                "sampling.manifold_samples": 11})
    nlp = stsopt.build(p)
    return stsopt.Manifold.from_solution(nlp, stsopt.solve(nlp))


def test_round_trip_is_exact(small_manifold, tmp_path):
    path = small_manifold.save(tmp_path / "m.json")
    loaded = stsopt.load_manifold(path)
    assert loaded.payload == small_manifold.payload
    s = np.linspace(0, 1, 101)
    np.testing.assert_array_equal(loaded.active(s), small_manifold.active(s))
    np.testing.assert_array_equal(loaded.configuration(s), small_manifold.configuration(s))
    assert [p.name for p in tmp_path.iterdir()] == ["m.json"]  # no temporary left behind


def test_public_api(small_manifold, robot):
    m = small_manifold
    assert m.robot == "talos" and m.f_max == 200.0 and m.delta == pytest.approx(0.05)
    assert m.hand_frames == ["gripper_left_joint", "gripper_right_joint"]
    q = m.configuration(0.5)
    assert q.shape == (robot.model.nq,)
    assert np.isclose(np.linalg.norm(q[3:7]), 1.0)
    assert m.active(0.5).shape == (14,)
    assert m.configuration(np.array([0.0, 1.0])).shape == (2, robot.model.nq)
    assert m.s_of_force(-5) == 0.0 and m.s_of_force(100) == 0.5 and m.s_of_force(500) == 1.0


def test_derivative_matches_finite_differences(small_manifold):
    s = np.linspace(0.1, 0.9, 9)
    h = 1e-6
    fd = (small_manifold.active(s + h) - small_manifold.active(s - h)) / (2 * h)
    np.testing.assert_allclose(small_manifold.active_derivative(s), fd, atol=1e-6)


def test_corrupt_truncated_and_foreign_files_are_refused(small_manifold, tmp_path):
    path = small_manifold.save(tmp_path / "m.json")
    text = path.read_text()

    truncated = tmp_path / "truncated.json"
    truncated.write_text(text[: len(text) // 2])
    with pytest.raises(ArtifactError, match="truncated or corrupt"):
        stsopt.load_manifold(truncated)

    doc = json.loads(text)
    doc["payload"]["weights"][0][0] += 1e-9
    corrupt = tmp_path / "corrupt.json"
    corrupt.write_text(json.dumps(doc))
    with pytest.raises(ArtifactError, match="checksum mismatch"):
        stsopt.load_manifold(corrupt)

    foreign = tmp_path / "foreign.json"
    foreign.write_text(json.dumps({"hello": "world"}))
    with pytest.raises(ArtifactError, match="not an stsopt manifold artifact"):
        stsopt.load_manifold(foreign)

    binary = tmp_path / "binary.json"
    binary.write_bytes(b"\x89PNG\r\n\x1a\n\xff\xfe")
    with pytest.raises(ArtifactError):
        stsopt.load_manifold(binary)

    with pytest.raises(ArtifactError, match="no such manifold file"):
        stsopt.load_manifold(tmp_path / "missing.json")


def test_write_into_missing_folder_fails_cleanly(small_manifold, tmp_path):
    with pytest.raises(ArtifactError, match="does not exist"):
        small_manifold.save(tmp_path / "nope" / "m.json")
