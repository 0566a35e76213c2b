"""stsopt export: the compiled C functions equal the toolkit, misuse is refused cleanly.

Three small manifolds (robust Bernstein / simplified ZMP, functional RBF / full
ZMP model with a vertical force, pointwise table) are solved and exported once
per module. q_of_s, active_of_s, dq_ds and s_of_f are compared with the
Manifold's NumPy evaluation (numeric Pinocchio root placement) at >= 1000 inputs
to 1e-12; com, hands and zmp_static with numeric Pinocchio and the paper's ZMP
formulas at 1000 inputs to 1e-10; the generated example and the README's build
lines are compiled with gcc and run.
"""

from __future__ import annotations

import json
import os
import re
import shutil
import subprocess
from pathlib import Path

import casadi as ca
import numpy as np
import pytest

import stsopt
from stsopt.cli import main as cli_main
from stsopt.errors import ArtifactError, StsoptError
from stsopt.export import (FUNCTIONS, STATUS_NONFINITE_INPUT, STATUS_NONFINITE_RESULT, EvaluationError,
                           ExportError, export_manifold, load_exported, quaternion_from_rotation, root_placement)
from stsopt.model.zmp import GRAVITY

TOL = 1e-12
SMALL = {"basis.n": 5, "sampling.manifold_samples": 6, "sampling.constraint_samples": 11,
         "sampling.force_samples": 5}
CASES = {
    "robust": {"variant": "robust"},
    "rbf_full": {"variant": "functional", "basis.kind": "rbf", "zmp.model": "full",
                 "force.vertical_ratio": 0.3},
    "table": {"variant": "pointwise"},
}
needs_gcc = pytest.mark.skipif(shutil.which("gcc") is None, reason="gcc is not installed")
pytestmark = needs_gcc


def run_cli(argv: list[str], capsys) -> tuple[int, str, str]:
    """``stsopt export ...`` through the stsopt command."""
    code = cli_main(argv)
    out, err = capsys.readouterr()
    return code, out, err


def listing(folder: Path) -> list[str]:
    return sorted(p.name for p in folder.iterdir())


@pytest.fixture(scope="module")
def manifolds(problem):
    out = {}
    for name, extra in CASES.items():
        nlp, solution = stsopt.solve_problem(problem.with_overrides({**SMALL, **extra}))
        assert solution.success, (name, solution.status)
        out[name] = stsopt.Manifold.from_solution(nlp, solution)
    return out


@pytest.fixture(scope="module")
def exported(manifolds, tmp_path_factory):
    """name -> (manifold, export folder, loaded library); the robust one through the CLI."""
    root = tmp_path_factory.mktemp("exports")
    out = {}
    for name, manifold in manifolds.items():
        folder = root / name
        if name == "robust":
            artifact = manifold.save(root / "robust.json")
            code = cli_main(["export", str(artifact), "--out", str(folder), "--prefix", "talos"])
            assert code == 0
        else:
            export_manifold(manifold, folder)
        out[name] = (manifold, folder, load_exported(folder))
    return out


@pytest.fixture(params=list(CASES))
def case(request, exported):
    return exported[request.param]


# Every function equals the toolkit ------------------------------------------
def s_values(rng):
    return np.concatenate([np.linspace(0.0, 1.0, 1001), rng.uniform(0.0, 1.0, 500), [0.5 - 1e-13, 1e-300]])


def test_q_of_s_equals_configuration(case, rng):
    manifold, _, lib = case
    s = s_values(rng)
    q = lib.q_of_s(s)
    np.testing.assert_allclose(q, manifold.configuration(s), rtol=0, atol=TOL)
    np.testing.assert_allclose(np.linalg.norm(q[:, 3:7], axis=1), 1.0, atol=1e-14)


def test_active_and_derivative_equal_the_manifold(case, rng):
    manifold, _, lib = case
    s = s_values(rng)
    np.testing.assert_allclose(lib.active_of_s(s), manifold.active(s), rtol=0, atol=TOL)
    np.testing.assert_allclose(lib.dq_ds(s), manifold.active_derivative(s), rtol=0, atol=TOL)


def test_s_of_f_is_the_clamped_ratio(case, rng):
    manifold, _, lib = case
    f = np.concatenate([np.linspace(-0.5, 1.5, 1001) * manifold.f_max, rng.normal(0, 300, 500),
                        [0.0, manifold.f_max, -1e300, 1e300]])
    np.testing.assert_allclose(lib.s_of_f(f), manifold.s_of_force(f), rtol=0, atol=TOL)


def random_joint_inputs(manifold, rng, count=1000):
    q = manifold.active(rng.uniform(0, 1, count)) + rng.normal(0.0, 0.2, (count, len(manifold.joint_names)))
    fx = rng.uniform(-1.5, 1.5, count) * manifold.f_max
    fz = rng.uniform(-1.0, 1.0, count) * manifold.f_max
    return q, fx, fz


def pinocchio_reference(manifold, q_active):
    """CoM, hand positions and total mass from numeric Pinocchio, not from the toolkit's kinematics.

    The root is placed with `Robot.full_configuration` (numeric Pinocchio).
    """
    import pinocchio as pin

    robot = manifold.load_robot()
    model = robot.model
    joints = [robot.active_joint(n) for n in manifold.joint_names]
    data = model.createData()
    com, hands = [], []
    for qa in q_active:
        full = robot.full_configuration(joints, qa)
        com.append(pin.centerOfMass(model, data, full).copy())
        pin.framesForwardKinematics(model, data, full)
        hands.append(np.column_stack([data.oMf[model.getFrameId(h)].translation for h in manifold.hand_frames]))
    return np.array(com), np.array(hands), pin.computeTotalMass(model)


def test_com_hands_and_zmp_equal_numeric_pinocchio(case, rng):
    """CoM, hands and ZMP at 1000 joint values (on and off the manifold): numeric Pinocchio and the
    paper's ZMP formulas (eq. 1 full, eq. 2 simplified) written out here."""
    manifold, _, lib = case
    q, fx, fz = random_joint_inputs(manifold, rng)
    com, hands, mass = pinocchio_reference(manifold, q)
    np.testing.assert_allclose(lib.com(q), com, rtol=0, atol=1e-10)
    np.testing.assert_allclose(lib.hands(q), hands, rtol=0, atol=1e-10)
    assert lib.metadata["mass"] == pytest.approx(mass, rel=1e-14)
    x_com, x_hand, z_hand = com[:, 0], hands[:, 0].mean(axis=1), hands[:, 2].mean(axis=1)
    weight = mass * GRAVITY
    if manifold.payload["problem"]["zmp"]["model"] == "full":
        assert (fz < weight).all()  # the model's domain; outside: test_full_model_outside_its_domain_...
        expected = (weight * x_com + fx * z_hand - fz * x_hand) / (weight - fz)
    else:
        expected = x_com + fx * z_hand / weight
    np.testing.assert_allclose(lib.zmp_static(q, fx, fz), expected, rtol=0, atol=1e-10)


def test_casadi_external_gives_the_same_values(exported, rng):
    manifold, _, lib = exported["robust"]
    s = rng.uniform(0, 1, 200)
    ext = lib.casadi("q_of_s")
    assert ext.name() == "talos_q_of_s"
    np.testing.assert_array_equal(np.array(ext.map(len(s))(s[None, :])).T, lib.q_of_s(s))
    q, fx, fz = random_joint_inputs(manifold, rng, count=20)
    zmp = lib.casadi("zmp_static")
    np.testing.assert_array_equal([float(zmp(a, b, c)) for a, b, c in zip(q, fx, fz)], lib.zmp_static(q, fx, fz))


def test_symbolic_root_placement_equals_pinocchio_anywhere(exported, rng):
    """The symbolic root equals Robot.place_root also off the manifold (random joint values)."""
    manifold, _, _ = exported["robust"]
    robot = manifold.load_robot()
    joints = [robot.active_joint(n) for n in manifold.joint_names]
    sym = ca.SX.sym("q", len(joints))
    root = ca.Function("root", [sym], [root_placement(robot, joints, manifold.default_posture, sym)])
    lower = np.array([j.lower for j in joints])
    upper = np.array([j.upper for j in joints])
    for _ in range(300):
        qa = rng.uniform(lower, upper)
        np.testing.assert_allclose(np.array(root(qa)).ravel(), robot.full_configuration(joints, qa)[:7],
                                   rtol=0, atol=TOL)


def test_quaternion_matches_pinocchio_in_every_branch(rng):
    import pinocchio as pin

    rot = ca.SX.sym("R", 3, 3)
    fn = ca.Function("quat", [rot], [quaternion_from_rotation(rot)])
    axes = np.vstack([rng.normal(size=(300, 3)), np.eye(3), -np.eye(3)])
    branches = set()
    for k, axis in enumerate(axes):
        angle = rng.uniform(0.0, np.pi) if k % 2 else rng.uniform(2.5, np.pi)  # half of them near pi
        r = pin.exp3(axis / np.linalg.norm(axis) * angle)
        expected = pin.SE3ToXYZQUAT(pin.SE3(r, np.zeros(3)))[3:]
        np.testing.assert_allclose(np.array(fn(r)).ravel(), expected, rtol=0, atol=1e-15)
        branches.add("t>0" if np.trace(r) > 0 else int(np.argmax(np.diag(r))))
    assert branches == {"t>0", 0, 1, 2}


# Defined behaviour out of range and for non-finite inputs -------------------
def test_s_outside_the_unit_interval_is_clamped(case):
    _, _, lib = case
    for fn in (lib.q_of_s, lib.active_of_s, lib.dq_ds):
        low, high = fn(0.0), fn(1.0)
        for s in (-1e300, -2.0, -1e-9, -0.0):
            np.testing.assert_array_equal(fn(s), low)
        for s in (1.0 + 1e-12, 1.5, 1e300):
            np.testing.assert_array_equal(fn(s), high)


def sample_inputs(lib_fn, manifold):
    values = {"s": 0.5, "f": 100.0, "fx": 100.0, "fz": 10.0, "q_active": manifold.active(0.5)}
    return [np.atleast_1d(np.array(values[i["name"]], dtype=float)) for i in lib_fn.inputs]


@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf])
def test_nonfinite_inputs_return_status_1_and_leave_outputs_untouched(case, bad):
    manifold, _, lib = case
    for key in FUNCTIONS:
        fn = lib.functions[key]
        good = sample_inputs(fn, manifold)
        out = [np.zeros(o["size"]) for o in fn.outputs]
        assert fn.raw(*good, out=out) == 0 and all(np.isfinite(o).all() for o in out)
        for k, value in enumerate(good):
            for pos in (0, value.size - 1):
                args = [v.copy() for v in good]
                args[k][pos] = bad
                sentinel = [np.full(o["size"], 12345.678) for o in fn.outputs]
                assert fn.raw(*args, out=sentinel) == STATUS_NONFINITE_INPUT, (key, k, pos)
                assert all((o == 12345.678).all() for o in sentinel), (key, k, pos)
                with pytest.raises(EvaluationError, match="status 1") as info:
                    fn(*args)
                assert isinstance(info.value, StsoptError) and info.value.status == 1


def test_full_model_outside_its_domain_returns_status_2(exported):
    manifold, _, lib = exported["rbf_full"]
    weight = lib.metadata["mass"] * GRAVITY
    q = manifold.active(0.5)
    assert np.isfinite(lib.zmp_static(q, 100.0, weight * (1 - 1e-9)))
    for fz in (weight, weight * 1.5, 1e300):
        sentinel = np.full(1, -7.0)
        assert lib.zmp_static.raw(q, 100.0, fz, out=[sentinel]) == STATUS_NONFINITE_RESULT
        assert sentinel[0] == -7.0
    with pytest.raises(EvaluationError, match="status 2"):
        lib.zmp_static(q, 100.0, weight)


def test_simplified_model_ignores_the_vertical_force(exported):
    manifold, _, lib = exported["robust"]
    q = manifold.active(0.3)
    assert lib.zmp_static(q, 50.0, 0.0) == lib.zmp_static(q, 50.0, 1e6)


# The folder: example, README, metadata --------------------------------------
def parse_example(stdout: str) -> list[dict]:
    rows = []
    for line in stdout.splitlines():
        if line.startswith("#"):
            continue
        fields = dict(re.findall(r"(\w+)=(\S+)", line))
        row = {"f": float(fields["f"]), "status": int(fields["status"]), "s": float(fields["s"])}
        if "q" in fields:
            row["q"] = np.array([float(v) for v in line.split(" q=")[1].split()])
        rows.append(row)
    return rows


def check_example_output(stdout: str, manifold) -> None:
    rows = parse_example(stdout)
    assert len(rows) == 8
    for row in rows[:-1]:
        assert row["status"] == 0
        assert row["s"] == pytest.approx(manifold.s_of_force(row["f"]), abs=TOL)
        np.testing.assert_allclose(row["q"], manifold.configuration(row["s"]), rtol=0, atol=TOL)
    assert {r["f"] for r in rows[:-1]} >= {-20.0, 0.0, 200.0, 250.0}  # below, at and beyond the range
    nan_row = rows[-1]
    assert np.isnan(nan_row["f"]) and nan_row["status"] == STATUS_NONFINITE_INPUT
    assert nan_row["s"] == rows[-2]["s"]  # output untouched


def test_c_example_compiles_links_the_library_and_matches_python(exported, tmp_path):
    manifold, folder, lib = exported["robust"]
    exe = tmp_path / "example"
    subprocess.run(["gcc", "-O2", "-Wall", "-Wextra", "-Werror", "-I", str(folder), "-o", str(exe),
                    str(folder / "main.c"), "-L", str(folder), f"-l{lib.metadata['base']}",
                    f"-Wl,-rpath,{folder}", "-lm"], check=True, capture_output=True, text=True)
    run = subprocess.run([str(exe)], check=True, capture_output=True, text=True)
    check_example_output(run.stdout, manifold)


def test_readme_documents_the_interface_and_its_build_lines_work(exported, tmp_path):
    manifold, folder, lib = exported["robust"]
    readme = (folder / "README.md").read_text()
    for spec in lib.metadata["functions"]:
        assert f"`{spec['c_name']}`" in readme
    for words in ("clamped to [0, 1]", "NaN", "untouched", "TALOS_MANIFOLD_STATUS_NONFINITE_INPUT", "[N]", "[m]",
                  "[rad]", "gcc"):
        assert words in readme, words
    # the "build it yourself" lines, run in a copy of the folder without the built library
    block = readme.split("To build it yourself")[1].split("```sh\n")[1].split("```")[0]
    work = tmp_path / "copy"
    shutil.copytree(folder, work)
    (work / f"lib{lib.metadata['base']}.so").unlink()
    for line in block.strip().splitlines():
        run = subprocess.run(line, shell=True, cwd=work, capture_output=True, text=True)
        assert run.returncode == 0, (line, run.stderr)
    check_example_output(run.stdout, manifold)


def test_header_and_symbols(exported):
    _, folder, lib = exported["robust"]
    header = (folder / "talos_manifold.h").read_text()
    assert "int talos_q_of_s(const casadi_real** arg, casadi_real** res, casadi_int* iw" in header
    assert (folder / "talos_manifold_casadi.h").exists() and (folder / "talos_manifold_casadi.c").exists()
    nm = shutil.which("nm")
    assert nm, "nm (binutils, installed with gcc) is needed to list the library's exported symbols"
    symbols = subprocess.run([nm, "-D", "--defined-only", str(folder / "libtalos_manifold.so")],
                             capture_output=True, text=True, check=True).stdout
    names = {line.split()[-1] for line in symbols.splitlines() if line.strip()}
    for key in FUNCTIONS:
        assert f"talos_{key}" in names and f"talos_{key}_work" in names
    assert not [n for n in names if n.endswith("_unchecked")]  # only the checked layer is exported
    meta = json.loads((folder / "export.json").read_text())
    assert meta["prefix"] == "talos_" and meta["verify"]["passed"]
    assert max(meta["self_check"].values()) <= TOL
    assert stsopt.load_manifold(folder / "manifold.json").payload == exported["robust"][0].payload


# Refusals: clear error, exit code 2, nothing half-written ---------------------
@pytest.fixture
def artifact(manifolds, tmp_path):
    return manifolds["robust"].save(tmp_path / "m.json")


def assert_refused(argv, capsys, message, folder: Path):
    before = listing(folder)
    code, out, err = run_cli(argv, capsys)
    assert code == 2, (out, err)
    assert message in err, err
    assert "Traceback" not in err
    assert listing(folder) == before  # no output folder, no temporary left behind
    return err


def test_no_compiler_on_path(artifact, tmp_path, capsys, monkeypatch):
    empty = tmp_path / "empty-bin"
    empty.mkdir()
    monkeypatch.setenv("PATH", str(empty))
    assert_refused(["export", str(artifact), "--out", str(tmp_path / "c")], capsys,
                   "no C compiler found on PATH", tmp_path)


def test_no_compiler_in_a_real_process_exits_2_with_one_line(artifact, tmp_path):
    import sys

    empty = tmp_path / "empty-bin"
    empty.mkdir()
    env = {**os.environ, "PATH": str(empty)}
    run = subprocess.run([sys.executable, "-m", "stsopt.cli", "export", str(artifact), "--out", str(tmp_path / "c")],
                         env=env, capture_output=True, text=True)
    assert run.returncode == 2
    assert run.stderr.strip().splitlines() == [
        "stsopt: error: no C compiler found on PATH (looked for $CC, gcc, cc); install one "
        "(e.g. apt-get install gcc) or add its folder to PATH"]
    assert not (tmp_path / "c").exists()


@pytest.fixture
def unwritable_dir(tmp_path):
    """A folder this process cannot create files in (chmod, or a read-only system folder as root)."""
    folder = tmp_path / "locked"
    folder.mkdir()
    folder.chmod(0o500)
    try:
        (folder / "probe").touch()
    except OSError:
        yield folder
        folder.chmod(0o700)
        return
    (folder / "probe").unlink()
    folder.chmod(0o700)
    for candidate in (Path("/sys/kernel"), Path("/proc/sys")):  # root ignores permissions
        probe = candidate / ".stsopt-probe"
        try:
            probe.mkdir()
        except OSError:
            yield candidate
            return
        probe.rmdir()
    pytest.skip("no unwritable folder available")


def test_unwritable_output_folder(artifact, unwritable_dir, capsys):
    out = unwritable_dir / "c_export"
    code, _, err = run_cli(["export", str(artifact), "--out", str(out)], capsys)
    assert code == 2 and "cannot write in" in err and not out.exists()


def test_unverified_artifact_is_refused(manifolds, tmp_path, capsys):
    payload = json.loads(json.dumps(manifolds["robust"].payload))
    weights = np.array(payload["weights"])
    weights[1] += 0.6  # knee coordinate: the hands leave their 10 cm ball
    payload["weights"] = weights.tolist()
    bad = stsopt.Manifold(payload)
    assert not stsopt.verify(bad).passed
    path = bad.save(tmp_path / "bad.json")
    err = assert_refused(["export", str(path), "--out", str(tmp_path / "c")], capsys,
                         "did not verify, refusing to export", tmp_path)
    assert "FAIL" in err
    with pytest.raises(ExportError, match="did not verify"):
        export_manifold(bad, tmp_path / "c2")
    assert not (tmp_path / "c2").exists()


@pytest.mark.parametrize("damage,message", [
    (lambda text: text[: len(text) // 2], "truncated or corrupt"),
    (lambda text: text.replace('"variant": "robust"', '"variant": "robusT"'), "checksum mismatch"),
    (lambda text: "{}", "not an stsopt manifold artifact"),
])
def test_corrupt_artifact_is_refused(artifact, tmp_path, capsys, damage, message):
    artifact.write_text(damage(artifact.read_text()))
    assert_refused(["export", str(artifact), "--out", str(tmp_path / "c")], capsys, message, tmp_path)


def test_missing_artifact_bad_prefix_and_foreign_folder(artifact, tmp_path, capsys):
    assert_refused(["export", str(tmp_path / "nope.json"), "--out", str(tmp_path / "c")], capsys,
                   "no such manifold file", tmp_path)
    assert_refused(["export", str(artifact), "--out", str(tmp_path / "c"), "--prefix", "9lives"], capsys,
                   "expected a C identifier", tmp_path)
    assert_refused(["export", str(artifact), "--out", str(tmp_path / "no" / "c")], capsys,
                   "does not exist", tmp_path)
    foreign = tmp_path / "src"
    foreign.mkdir()
    (foreign / "controller.c").write_text("int main(void) { return 0; }\n")
    assert_refused(["export", str(artifact), "--out", str(foreign)], capsys, "holds no stsopt export", foreign)
    assert listing(foreign) == ["controller.c"]


def test_compiler_failure_leaves_nothing(artifact, tmp_path, capsys):
    assert_refused(["export", str(artifact), "--out", str(tmp_path / "c"), "--cflags=-fno-such-flag-xyz"],
                   capsys, "the C compiler failed", tmp_path)


def test_disagreement_with_the_toolkit_stops_the_export(manifolds, tmp_path, monkeypatch):
    # export_manifold looks the self-check up in its own module
    monkeypatch.setattr("stsopt.export.export.check_against_toolkit",
                        lambda *a, **k: {"q_of_s": 3e-9, "com": 0.0})
    with pytest.raises(ExportError, match="compiled q_of_s differs from the toolkit by 3e-09"):
        export_manifold(manifolds["robust"], tmp_path / "c")
    assert listing(tmp_path) == []


def test_re_export_replaces_a_previous_export_and_reloads_new_code(exported, manifolds, tmp_path):
    folder = tmp_path / "c"
    shutil.copytree(exported["robust"][1], folder)
    first = load_exported(folder)
    np.testing.assert_allclose(first.q_of_s(0.25), manifolds["robust"].configuration(0.25), atol=TOL)
    export_manifold(manifolds["rbf_full"], folder, prefix="talos", cflags="-O1")
    assert listing(tmp_path) == ["c"]  # the previous export was swapped out, no leftovers
    second = load_exported(folder)
    np.testing.assert_allclose(second.q_of_s(0.25), manifolds["rbf_full"].configuration(0.25), rtol=0, atol=TOL)
    assert second.metadata["variant"] == "functional" and second.metadata["cflags"] == ["-O1"]


def test_load_exported_refuses_other_folders(tmp_path):
    with pytest.raises(ArtifactError, match="not an stsopt export folder"):
        load_exported(tmp_path)
    (tmp_path / "export.json").write_text('{"format": "something-else"}')
    with pytest.raises(ArtifactError, match="not an stsopt export"):
        load_exported(tmp_path)


def test_python_callables_validate_their_inputs(exported):
    manifold, _, lib = exported["robust"]
    with pytest.raises(TypeError, match="takes 3 inputs"):
        lib.zmp_static(manifold.active(0.1))
    with pytest.raises(ValueError, match="input q_active has shape"):
        lib.com(np.zeros(3))
    assert lib.q_of_s(np.array([0.1, 0.2])).shape == (2, lib.metadata["nq"])
    assert lib.hands(manifold.active(0.1)).shape == (3, len(manifold.hand_frames))
    assert isinstance(lib.s_of_f(50.0), float)


def test_docs_example_runs(tmp_path, monkeypatch, capsys):
    """The Python block of docs/export.md runs as written (default robust problem, ~4 s)."""
    root = Path(__file__).resolve().parent.parent
    blocks = re.findall(r"```python\n(.*?)```", (root / "docs" / "export.md").read_text(), flags=re.S)
    assert len(blocks) == 1
    (tmp_path / "problems").symlink_to(root / "problems")
    monkeypatch.chdir(tmp_path)
    exec(compile(blocks[0], "docs/export.md", "exec"), {"__name__": "__docs__"})
    assert capsys.readouterr().out.strip().endswith("True")
    assert (tmp_path / "talos_c" / "libtalos_manifold.so").exists()
