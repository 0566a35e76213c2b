"""Bad input and data safety (issue 13, classes 1, 2, 3 and 7): artifacts checked in full on load,
unreadable and misplaced files, outputs that never delete or overwrite what stsopt did not write,
and the Python API's refusals. One small functional manifold (~2 s) and one export (~2 s) serve all."""

from __future__ import annotations

import hashlib
import json
import os
import shutil
import stat
from pathlib import Path

import numpy as np
import pytest

import stsopt
from stsopt.cli import main as cli_main
from stsopt.errors import ArtifactError, StsoptError
from stsopt.files import check_output_file, prepare_output_dir, write_atomic
from stsopt.folders import output_folder
from stsopt.manifold.manifold import InputError

from conftest import DEFAULT_PROBLEM

SMALL = {"variant": "functional", "basis.n": 4, "sampling.constraint_samples": 11,
         "sampling.manifold_samples": 6, "sampling.force_samples": 5, "solver.compile": False}
needs_gcc = pytest.mark.skipif(shutil.which("gcc") is None, reason="gcc is not installed")


@pytest.fixture(scope="module")
def manifold(problem):
    nlp, solution = stsopt.solve_problem(problem.with_overrides(SMALL))
    assert solution.success
    return stsopt.Manifold.from_solution(nlp, solution)


@pytest.fixture
def artifact(manifold, tmp_path):
    return manifold.save(tmp_path / "m.json")


def rewrite(path: Path, mutate, checksum: bool = True) -> Path:
    """Change the payload of an artifact and (by default) give it a valid checksum again."""
    doc = json.loads(path.read_text())
    mutate(doc["payload"])
    if checksum:
        body = json.dumps(doc["payload"], sort_keys=True, separators=(",", ":"), allow_nan=True)
        doc["sha256"] = hashlib.sha256(body.encode()).hexdigest()
    path.write_text(json.dumps(doc, allow_nan=True))
    return path


def one_line_error(argv, capsys, message: str) -> str:
    code = cli_main(argv)
    out, err = capsys.readouterr()
    assert code == 2, (out, err)
    lines = [ln for ln in err.strip().splitlines() if not ln.startswith("[")]
    assert len(lines) == 1 and lines[0].startswith("stsopt: error: "), err
    assert message in lines[0], err
    return lines[0]


# 1. Artifacts are validated in full on load -----------------------------------------------
def _set(path: str, value):
    def mutate(payload):
        *parents, last = path.split(".")
        target = payload
        for key in parents:
            target = target[int(key)] if isinstance(target, list) else target[key]
        target[int(last) if isinstance(target, list) else last] = value
    return mutate


@pytest.mark.parametrize("mutate,message", [
    (lambda p: p["weights"][1].__setitem__(2, float("nan")), "manifold field weights[1][2] = nan: expected a finite"),
    (lambda p: p["problem"]["zmp"].__setitem__("delta", float("inf")), "problem.zmp.delta = inf"),
    (lambda p: p["solver"].__setitem__("objective", -float("inf")), "solver.objective = -inf"),
    (_set("hand_frames", []), "hand_frames: is empty"),
    (_set("joint_names", []), "joint_names: is empty"),
    (lambda p: p.pop("coordinates"), "lacks coordinates"),
    (_set("robot.soles", ["left_sole_link"]), "robot.soles: has 1 entries"),
    (lambda p: p["default_posture"].pop(), "default_posture: has 38 values, expected 39"),
    (lambda p: p["weights"].pop(), "weights: has shape"),
    (lambda p: p["weights"][0].append(0.0), "weights: rows have different lengths"),
    (_set("weights.0.0", "0.1"), "weights[0][0]: expected a number, got '0.1'"),
    (_set("coordination", [[1.0]]), "coordination: has shape (1, 1)"),
    (lambda p: (p.__setitem__("variant", "robusT"), p["problem"].__setitem__("variant", "robusT")),
     "variant: 'robusT': expected one of pointwise, functional"),
    (_set("problem.zmp.delta", -0.1), "manifold field problem: zmp.delta = -0.1"),
    (_set("problem.basis.n", 10 ** 6), "manifold field problem: basis.n"),
    (_set("f_max", 0), "f_max: 0: expected a force > 0"),
    (_set("hand_frames", ["gripper_left_joint"]), "hand_frames: ['gripper_left_joint'] differs from robot.hands"),
    (_set("band", [0.05, -0.05]), "band: [0.05, -0.05]: expected [lower, upper]"),
    (_set("nq", True), "nq: True: expected an integer"),
    (_set("basis.kind", "spline"), "manifold field basis:"),
])
def test_every_field_is_checked_even_with_a_valid_checksum(artifact, mutate, message):
    rewrite(artifact, mutate)
    with pytest.raises(ArtifactError) as info:
        stsopt.load_manifold(artifact)
    assert message in str(info.value)
    assert str(info.value).startswith(str(artifact))


def test_nonfinite_numbers_are_named_without_a_valid_checksum_too(artifact, capsys):
    text = artifact.read_text()
    doc = json.loads(text)
    doc["payload"]["band"][0] = float("nan")
    artifact.write_text(json.dumps(doc))  # "NaN" in the file: the checksum can no longer match
    assert "NaN" in artifact.read_text()
    one_line_error(["verify", str(artifact)], capsys, "manifold field band[0] = nan: expected a finite number")
    artifact.write_text(text.replace('"f_max": 200.0', '"f_max": 1e999'))  # overflows to inf
    one_line_error(["verify", str(artifact)], capsys, "f_max = inf")
    artifact.write_text(text.replace('"f_max": 200.0', '"f_max": ' + "9" * 400))
    one_line_error(["verify", str(artifact)], capsys, "f_max = an integer of 400 digits")
    artifact.write_text("[" * 100_000 + "]" * 100_000)
    one_line_error(["verify", str(artifact)], capsys, "nested too deeply")


def test_sizes_against_the_robot_are_checked_when_it_is_loaded(artifact, capsys):
    rewrite(artifact, lambda p: (p.__setitem__("nq", 40), p["default_posture"].append(0.0)))
    m = stsopt.load_manifold(artifact)  # consistent on its own
    with pytest.raises(ArtifactError, match="manifold field nq: 40, but robot talos has nq = 39"):
        m.configuration(0.5)
    one_line_error(["verify", str(artifact)], capsys, "nq = 39")


def test_unknown_joint_or_frame_in_the_artifact(artifact):
    rewrite(artifact, _set("joint_names.0", "leg_left_9_joint"))
    with pytest.raises(ArtifactError, match=r"joint_names\[0\]: 'leg_left_9_joint': no such joint in robot talos"):
        stsopt.load_manifold(artifact).load_robot()


def test_fingerprint_mismatch_says_what_differs(artifact, manifold):
    rewrite(artifact, lambda p: p["robot_fingerprint_parts"].__setitem__("link masses", "0" * 12)
            or p.__setitem__("robot_fingerprint", "0" * 16))
    with pytest.raises(ArtifactError) as info:
        stsopt.load_manifold(artifact).load_robot()
    msg = str(info.value)
    assert "differs in link masses from the one this manifold was solved for" in msg
    assert "the same example-robot-data" in msg and "model files or the posture were changed" in msg
    # an artifact made before the per-part digests still gets a message that does not repeat one version twice
    rewrite(artifact, lambda p: p.pop("robot_fingerprint_parts"))
    with pytest.raises(ArtifactError, match="predates per-part digests"):
        stsopt.load_manifold(artifact).load_robot()


# 2. Files ---------------------------------------------------------------------------
@pytest.mark.parametrize("content,message", [
    (b"\x89PNG\r\n\x1a\n\x00\x00", "is a binary file, not a manifold artifact"),
    ('{"format": "stsopt-manifold", "name": "caf\u00e9"}'.encode("latin-1"), "not UTF-8 text"),
])
def test_binary_and_non_utf8_artifacts(tmp_path, capsys, content, message):
    bad = tmp_path / "bad.json"
    bad.write_bytes(content)
    one_line_error(["verify", str(bad)], capsys, message)


def test_a_folder_where_an_artifact_is_expected(tmp_path, capsys):
    one_line_error(["verify", str(tmp_path)], capsys, "is a folder; expected a manifold artifact file")


@pytest.mark.parametrize("content", [b"name = \"caf\xe9\"\n", b"\x89PNG\x00\x00"])
def test_binary_and_non_utf8_problem_files(tmp_path, capsys, content):
    bad = tmp_path / "bad.toml"
    bad.write_bytes(content)
    one_line_error(["solve", str(bad)], capsys, "not a text problem file")


def test_a_file_in_the_output_path_is_named(tmp_path, manifold, capsys):
    blocker = tmp_path / "file"
    blocker.write_text("mine")
    for out in (blocker / "x.json", blocker / "sub" / "x.json"):
        err = one_line_error(["solve", "--out", str(out)], capsys, f"folder {blocker} is a file, not a folder")
        assert "does not exist" not in err
        with pytest.raises(ArtifactError, match=f"folder {blocker} is a file, not a folder"):
            manifold.save(out)
        with pytest.raises(StsoptError, match=f"cannot create the folder: {blocker} is a file, not a folder"):
            prepare_output_dir(out)
    assert blocker.read_text() == "mine"


def test_an_output_that_is_an_input_is_refused(tmp_path, capsys):
    problem = tmp_path / "p.toml"
    problem.write_text(DEFAULT_PROBLEM.read_text())
    before = problem.read_bytes()
    one_line_error(["solve", str(problem), "--out", str(problem)], capsys, "is also an input of this command")
    one_line_error(["solve", str(problem), "--out", str(tmp_path / "." / "p.toml")], capsys, "is also an input")
    assert problem.read_bytes() == before
    with pytest.raises(StsoptError, match="is also an input"):
        check_output_file(problem, inputs=[problem])
    with pytest.raises(StsoptError, match="is also an input"):
        prepare_output_dir(tmp_path, inputs=[tmp_path])


def test_a_failed_command_leaves_no_output_folder(tmp_path):
    out = tmp_path / "new" / "deeper"
    with pytest.raises(RuntimeError):
        with output_folder(out) as folder:
            write_atomic(folder / "partial.csv", "a,b\n")
            raise RuntimeError("solver crashed")
    assert list(tmp_path.iterdir()) == []
    existing = tmp_path / "kept"
    existing.mkdir()
    with pytest.raises(RuntimeError):
        with output_folder(existing):
            raise RuntimeError
    assert existing.is_dir()


def test_solve_without_out_says_the_result_was_not_saved(capsys):
    code = cli_main(["solve", "--no-compile", "--samples", "11", *sum((["--set", f"{k}={v}"] for k, v in SMALL.items()
                                                                        if k != "solver.compile"), [])])
    err = capsys.readouterr().err
    assert code == 0, err
    assert "no --out given: the manifold was not saved" in err


# 3. Never delete or overwrite what stsopt did not write --------------------------------
@pytest.fixture(scope="module")
def first_export(manifold, tmp_path_factory):
    from stsopt.export import export_manifold

    if shutil.which("gcc") is None:
        pytest.skip("gcc is not installed")
    folder = tmp_path_factory.mktemp("export") / "talos_c"
    old = os.umask(0o027)
    try:
        export_manifold(manifold, folder, prefix="talos", verify_samples=101)
    finally:
        os.umask(old)
    return folder


def copy_export(first_export, tmp_path) -> Path:
    folder = tmp_path / "talos_c"
    shutil.copytree(first_export, folder, copy_function=shutil.copy2)
    return folder


@needs_gcc
def test_every_export_file_has_the_same_permissions(first_export):
    from stsopt.export import METADATA
    from stsopt.folders import MARKER

    meta = json.loads((first_export / METADATA).read_text())
    modes = {p.name: stat.S_IMODE(p.stat().st_mode) for p in first_export.iterdir()}
    assert sorted(modes) == sorted([*meta["files"], METADATA, MARKER])  # MARKER: the folder's manifest
    assert modes.pop(meta["library"]) == 0o750  # umask 027: the library is also executable, like ld makes it
    assert set(modes.values()) == {0o640}, modes


@needs_gcc
def test_re_export_keeps_the_users_files(first_export, manifold, tmp_path):
    from stsopt.export import export_manifold, load_exported

    folder = copy_export(first_export, tmp_path)
    (folder / "controller.c").write_text("/* mine */\n")
    (folder / "build").mkdir()
    (folder / "build" / "notes.txt").write_text("mine too\n")
    export_manifold(manifold, folder, prefix="robot", verify_samples=101)  # other prefix: other file names
    names = sorted(p.name for p in folder.iterdir())
    assert "controller.c" in names and (folder / "build" / "notes.txt").read_text() == "mine too\n"
    assert not any(n.startswith(("talos_", "libtalos")) for n in names), names  # the old export's files are gone
    assert (folder / "controller.c").read_text() == "/* mine */\n"
    assert load_exported(folder).prefix == "robot_"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["talos_c"]  # no staging or backup folder left


@needs_gcc
def test_re_export_refuses_to_overwrite_a_changed_or_foreign_file(first_export, manifold, tmp_path, capsys):
    from stsopt.export import ExportError, export_manifold

    folder = copy_export(first_export, tmp_path)
    (folder / "main.c").write_text("/* my edits */\n")
    with pytest.raises(ExportError, match="main.c was changed since stsopt wrote it"):
        export_manifold(manifold, folder, prefix="talos", verify_samples=101)
    assert (folder / "main.c").read_text() == "/* my edits */\n"
    shutil.copy2(first_export / "main.c", folder / "main.c")
    (folder / "robot_manifold.h").write_text("/* a header of my own */\n")
    with pytest.raises(ExportError, match="robot_manifold.h is not a file of the previous export"):
        export_manifold(manifold, folder, prefix="robot", verify_samples=101)
    artifact = manifold.save(folder / "manifold.json")  # exporting the copy inside the export folder itself
    one_line_error(["export", str(artifact), "--out", str(folder)], capsys, "would be replaced")


@needs_gcc
def test_a_failed_re_export_changes_nothing(first_export, manifold, tmp_path):
    from stsopt.export import ExportError, export_manifold

    folder = copy_export(first_export, tmp_path)
    (folder / "controller.c").write_text("/* mine */\n")
    before = {p.name: p.read_bytes() for p in folder.iterdir()}
    with pytest.raises(ExportError, match="the C compiler failed"):
        export_manifold(manifold, folder, prefix="talos", cflags="-fno-such-flag-xyz", verify_samples=101)
    assert {p.name: p.read_bytes() for p in folder.iterdir()} == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["talos_c"]


# 7. Python API ------------------------------------------------------------------------
@pytest.mark.parametrize("bad", ["0.5", b"0.5", True, np.bool_(False), 0.5j, np.array([0.1, 0.2j]),
                                 ["0.1", "0.2"], float("nan"), np.array([0.1, np.inf]), None])
def test_manifold_methods_refuse_non_real_s(manifold, bad):
    for method in (manifold.configuration, manifold.active, manifold.active_derivative, manifold.coordinates):
        with pytest.raises(InputError) as info:
            method(bad)
        assert isinstance(info.value, ValueError) and isinstance(info.value, StsoptError)
        assert str(info.value).startswith("s")


def test_manifold_methods_still_take_numbers_and_arrays(manifold):
    assert manifold.configuration(np.float32(0.5)).shape == (39,)
    assert manifold.configuration(1).shape == (39,)
    assert manifold.active([0.0, 0.5]).shape == (2, 14)
    assert manifold.s_of_force(np.int64(100)) == 0.5


@pytest.mark.parametrize("bad", [float("nan"), float("inf"), -np.inf, np.array([1.0, np.nan]), "100", True, 3j])
def test_s_of_force_raises_like_the_c_status(manifold, bad):
    with pytest.raises(InputError, match="force"):
        manifold.s_of_force(bad)


@pytest.mark.parametrize("junk,message", [
    ({"export.json": b"\x00\x01binary"}, "is a binary file"),
    ({"export.json": b'{"format": "stsopt-export", "format_version": 1}'}, "field library is missing or malformed"),
    ({"export.json": b'{"format": "stsopt-export", "format_version": 1, "library": "../x.so"}'}, "field library"),
    ({"export.json": b"[1, 2"}, "cannot read"),
])
def test_load_exported_on_junk_folders(tmp_path, junk, message):
    from stsopt.export import load_exported

    for name, data in junk.items():
        (tmp_path / name).write_bytes(data)
    with pytest.raises(ArtifactError, match=message):
        load_exported(tmp_path)
    with pytest.raises(ArtifactError, match="is a file; expected an export folder"):
        load_exported(tmp_path / "export.json")
    with pytest.raises(ArtifactError, match="no such export folder"):
        load_exported(tmp_path / "nope")


@needs_gcc
def test_load_exported_with_a_damaged_library_or_metadata(first_export, tmp_path):
    from stsopt.export import load_exported

    folder = copy_export(first_export, tmp_path)
    meta = json.loads((folder / "export.json").read_text())
    (folder / meta["library"]).write_bytes(b"not a shared library")
    with pytest.raises(ArtifactError, match="the library is damaged \\(not an ELF shared library\\)"):
        load_exported(folder)
    shutil.copy2(first_export / meta["library"], folder / meta["library"])
    meta["functions"][0]["outputs"][0]["size"] = -1
    (folder / "export.json").write_text(json.dumps(meta))
    with pytest.raises(ArtifactError, match=r"field functions\[0\].outputs\[0\]"):
        load_exported(folder)
    meta["functions"][0]["outputs"][0]["size"] = 39
    meta["functions"][0]["key"] = "metadata"
    (folder / "export.json").write_text(json.dumps(meta))
    with pytest.raises(ArtifactError, match=r"field functions\[0\].key"):
        load_exported(folder)


@pytest.mark.parametrize("prefix,message", [
    ("_talos", "starting with an underscore are reserved"),
    ("__x", "starting with an underscore are reserved"),
    ("ta__los", "two underscores in a row"),
    ("talos__", "two underscores in a row"),
    ("casadi", "belong to the CasADi-generated code"),
    ("CasADi_f", "belong to the CasADi-generated code"),
    ("int", "is a C keyword"),
    ("static_", "is a C keyword"),
    ("t" * 33, "33 characters, at most 32"),
    ("9lives", "expected a C identifier"),
])
def test_prefixes_that_would_break_code_generation_are_refused_up_front(artifact, tmp_path, capsys, prefix, message):
    from stsopt.export import ExportError, normalise_prefix

    with pytest.raises(ExportError, match=message):
        normalise_prefix(prefix)
    one_line_error(["export", str(artifact), "--out", str(tmp_path / "c"), "--prefix", prefix], capsys, message)
    assert not (tmp_path / "c").exists()
    assert normalise_prefix("talos") == "talos_" and normalise_prefix("t" * 32) == "t" * 32 + "_"


INFEASIBLE = ["--set", "basis.n=4", "--set", "sampling.manifold_samples=6", "--set", "sampling.constraint_samples=11",
              "--set", "sampling.force_samples=5", "--set", "force.f_max=1500", "--set", "solver.compile=false"]


def test_a_failed_compare_leaves_no_new_folder(tmp_path, capsys):
    out = tmp_path / "new" / "cmp"
    code = cli_main(["compare", "--variants", "functional", "--no-render", "--out", str(out), *INFEASIBLE])
    assert code == 3, capsys.readouterr().err  # infeasible: f_max far beyond what the robot can hold
    assert not (tmp_path / "new").exists()


def test_a_failed_compare_leaves_the_folder_as_it_was_and_keeps_user_files(tmp_path, capsys):
    """Whole-folder semantics (stsopt.folders.OutputFolder): a report.md that no manifest lists is the user's
    and refused by name; a failed compare leaves the folder exactly as it was."""
    out = tmp_path / "cmp"
    out.mkdir()
    (out / "report.md").write_text("# Comparison\n\nGenerated by stsopt 0.1.0 on 2026-01-01\n")
    (out / "metrics.csv").write_text("variant,max_jump\nrobust,0.1\n")
    (out / "notes.md").write_text("my notes\n")
    (out / "metrics-mine.csv").write_text("variant,x\n")
    before = {p.name: p.read_bytes() for p in out.iterdir()}
    code = cli_main(["compare", "--variants", "functional", "--no-render", "--out", str(out), *INFEASIBLE])
    err = capsys.readouterr().err
    assert code == 2 and "report.md there was not written by stsopt compare" in err, err
    (out / "report.md").unlink()
    (out / "metrics.csv").unlink()
    del before["report.md"], before["metrics.csv"]
    code = cli_main(["compare", "--variants", "functional", "--no-render", "--out", str(out), *INFEASIBLE])
    assert code == 3, capsys.readouterr().err
    assert {p.name: p.read_bytes() for p in out.iterdir()} == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["cmp"]  # no staging folder or lock left
