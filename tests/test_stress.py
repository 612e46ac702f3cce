"""``fpm-taichi stress``: the covering of the factors, the scenes, the invariants and
how a case's end is classified; the reduced matrix runs (docs/stability.md)."""

import itertools
import math

import numpy as np
import pytest

from fpm_taichi.flow.scene import Numerics
from fpm_taichi.studies import stress
from fpm_taichi.studies.stress import FACTORS, SCENES, StressCase


def test_every_pair_of_levels_of_every_two_factors_meets_in_a_case():
    cases = stress.pairwise_cases("static-drop")
    for a, b in itertools.combinations(FACTORS, 2):
        for la, lb in itertools.product(FACTORS[a], FACTORS[b]):
            assert any(getattr(c, a) == la and getattr(c, b) == lb for c in cases), \
                (a, la, b, lb)
    # far fewer than the product, and no case twice
    assert len(cases) < 20 < math.prod(len(v) for v in FACTORS.values())
    assert len(set(cases)) == len(cases)
    assert len(stress.matrix()) == len(SCENES) * len(cases)


def test_a_case_refuses_levels_outside_its_factors():
    with pytest.raises(ValueError, match="density_ratio must be one of"):
        StressCase("static-drop", density_ratio=3)
    with pytest.raises(ValueError, match="scene must be one of"):
        StressCase("sloshing")


@pytest.mark.parametrize("scene", list(SCENES))
def test_scenes_have_their_densities_viscosities_and_interface(scene):
    case = StressCase(scene, density_ratio=100, surface_tension="strong",
                      viscosity="high", viscosity_ratio=100, dt_safety=2.0)
    built, length = stress.build(case)
    rho = {ph.name: ph.density for ph in built.phases}
    mu = {ph.name: ph.viscosity for ph in built.phases}
    assert rho == {"heavy": 1.0, "light": 0.01}
    assert mu["heavy"] == pytest.approx(100 * mu["light"])
    assert mu["heavy"] == pytest.approx(0.5 * 0.25 / 10)  # Re = 10
    assert built.sigma == pytest.approx(0.0625)             # Bond 1
    assert built.numerics.cfl == pytest.approx(0.4)          # twice the default
    # the interface length against the lattice's: cross-phase lattice edges times dx,
    # which overestimates a slanted curve by 4/pi on average
    particles = built.initial_particles()
    fluid = particles.kind == 0
    x, phase = particles.x[fluid], particles.phase[fluid]
    dx = built.dx
    key = {tuple(np.floor(p / dx).astype(int)): k for p, k in zip(x, phase)}
    edges = sum(1 for (i, j), k in key.items() for n in ((i + 1, j), (i, j + 1))
                if n in key and key[n] != k)
    assert edges * dx * (math.pi / 4 if scene != "falling-column" else 1) == \
        pytest.approx(length, rel=0.1)


def test_numerics_given_to_a_case_keep_its_dt_factors():
    """``stress --set``: the given Numerics, with the case's dt safety applied to them."""
    case = StressCase("rising-bubble", dt_safety=0.5)
    built, _ = stress.build(case, Numerics(seeding="fitted", cfl=0.3))
    assert built.numerics.seeding == "fitted"
    assert built.numerics.cfl == pytest.approx(0.15)
    assert built.numerics.capillary_safety == pytest.approx(0.25)
    assert stress.build(case)[0].numerics.seeding == "lattice"


def test_energy_bound_is_interface_energy_plus_the_fall_to_the_lowest_corner():
    case = StressCase("falling-column", surface_tension="moderate")
    built, length = stress.build(case)
    particles = vars(built.initial_particles())
    bound = stress.energy_bound(built, particles, length)
    fluid = particles["kind"] == 0
    mass = built.densities[particles["phase"][fluid]] * built.dx ** 2
    fall = (mass * particles["x"][fluid, 1]).sum()  # g = 1, the floor at y = 0
    assert bound == pytest.approx(built.sigma * 0.9 + fall, rel=1e-12)


def _row(**values):
    base = {"kinetic_energy": 0.1, "area_heavy": 1.0, "area_light": 2.0,
            "min_neighbours": 20, "max_neighbours": 40, "pressure_converged": 1}
    return {**base, **values}


def test_invariants_name_the_one_that_broke():
    built, _ = stress.build(StressCase("static-drop"))
    initial = {"area_heavy": 1.0, "area_light": 2.0}
    ok = stress.invariants(built, [_row(), _row()], initial, bound=1.0)
    assert all(ok[k] <= stress.LIMITS[k] for k in stress.RATIOS)
    cases = {"energy": _row(kinetic_energy=1.5), "area": _row(area_heavy=1.02),
             "neighbours": _row(min_neighbours=5), "solves": _row(pressure_converged=0)}
    for name, bad in cases.items():
        checks = stress.invariants(built, [_row(), bad], initial, bound=1.0)
        broken = [k for k in stress.RATIOS if checks[k] > stress.LIMITS[k]]
        assert broken == [name]
    # strays: the worst full measurement's fraction counts
    strays = [0.0, 1.5 * stress.STRAY_LIMIT, 0.0]
    checks = stress.invariants(built, [_row(), _row()], initial, 1.0, strays)
    assert [k for k in stress.RATIOS if checks[k] > stress.LIMITS[k]] == ["strays"]
    assert checks["stray_fraction"] == strays[1]
    assert stress.worst_invariant({**checks, "outcome": "violated"}) == "strays 1.50"
    # NaN areas (quick steps) are not measurements
    assert stress.invariants(built, [_row(area_heavy=math.nan)], initial, 1.0)["area"] == 0


def test_stray_particles_are_those_cut_off_from_their_phase():
    """A lattice of spacing 1, phase 1 on the right half: no strays at reach 1.98 (a
    hole's diameter in spacings); one phase-1 particle moved into phase 0 is one stray of
    phase 1; a pair of them side by side has each other, so neither is a stray; a
    phase of one particle is all stray."""
    gx, gy = np.meshgrid(np.arange(20.0), np.arange(10.0))
    x = np.column_stack([gx.ravel(), gy.ravel()])
    phase = (x[:, 0] >= 10).astype(int)
    reach = 1.98
    assert stress.stray_particles(x, phase, 2, reach).tolist() == [0, 0]
    carried = phase.copy()
    carried[np.flatnonzero((x[:, 0] == 3) & (x[:, 1] == 5))] = 1
    assert stress.stray_particles(x, carried, 2, reach).tolist() == [0, 1]
    carried[np.flatnonzero((x[:, 0] == 4) & (x[:, 1] == 5))] = 1
    assert stress.stray_particles(x, carried, 2, reach).tolist() == [0, 0]
    # the gap that counts is the nearest one of the same phase, not of any phase
    sparse = np.array([[0.0, 0.0], [2.5, 0.0], [1.0, 0.0]])
    assert stress.stray_particles(sparse, np.array([0, 0, 1]), 2, reach).tolist() == [2, 1]
    # a phase with no particle has no stray
    assert stress.stray_particles(x, np.zeros(len(x), int), 3, reach).tolist() == [0, 0, 0]


def test_a_clean_stop_and_a_crash_are_told_apart(monkeypatch):
    from fpm_taichi.flow.simulation import SimulationUnstable

    def row_of_a_stepper_raising(exc):
        def failing(scene):
            raise exc

        monkeypatch.setattr(stress, "Stepper", failing)
        return stress.run_case(StressCase("static-drop"))

    row = row_of_a_stepper_raising(
        SimulationUnstable("unstable at step 7, t = 0.1: a non-finite velocity"))
    assert row["outcome"] == "stopped" and "step 7" in row["message"]
    row = row_of_a_stepper_raising(IndexError("list index out of range"))
    assert row["outcome"] == "crashed" and "IndexError" in row["message"]
    assert "crashed" in stress.table([row])


# the default suite runs the reduced matrix for 250 steps a case (27 s in a clean-clone
# run); CI's smoke run for the matrix's full 1,000 (58 to 73 s)
@pytest.mark.parametrize("steps", [
    250, pytest.param(stress.STEPS, marks=[pytest.mark.slow, pytest.mark.smoke])])
def test_reduced_matrix_ends_every_case_cleanly_and_writes_its_table(steps, tmp_path,
                                                                      capsys):
    """The reduced matrix's two cases through the CLI: none crashes; a stopped case
    names its step, time and place; a case that ran to the end ran every step and
    reports every invariant."""
    import json

    from fpm_taichi.cli.main import main

    argv = ["stress", "--reduced", "--quiet", "--json", str(tmp_path / "s.json"),
            "--table", str(tmp_path / "s.md")]
    if steps != stress.STEPS:
        argv += ["--steps", str(steps)]
    assert main(argv) == 0
    rows = json.loads((tmp_path / "s.json").read_text())["rows"]
    assert [r["label"] for r in rows] == [c.label for c in stress.REDUCED]
    for r in rows:
        assert r["outcome"] in ("completed", "violated", "stopped"), r
        if r["outcome"] == "stopped":
            assert r["steps"] < steps
            for word in ("unstable at step", "t =", " at ("):
                assert word in r["message"]
        else:
            assert r["steps"] == steps
            assert all(k in r for k in stress.RATIOS)
    table = (tmp_path / "s.md").read_text()
    assert sum(line.startswith("| ") for line in table.splitlines()) == len(rows) + 1
    assert f"of {len(rows)}" in capsys.readouterr().out


def test_stress_command_refuses_unknown_scenes_and_reduced_with_scenes(capsys):
    from fpm_taichi.cli.main import main

    assert main(["stress", "--scenes", "static-drop,sloshing"]) == 2
    assert "--scenes takes names from static-drop" in capsys.readouterr().err
    assert main(["stress", "--reduced", "--scenes", "static-drop"]) == 2
    assert "--reduced is a fixed set of cases" in capsys.readouterr().err
    assert main(["stress", "--reduced", "--set", "seeds=fitted"]) == 2
    assert "--set takes NAME=VALUE" in capsys.readouterr().err


def test_stress_runs_one_case_by_its_label_and_keeps_its_frames(tmp_path, capsys):
    """--case picks cases by label; --frames writes each one's frames (the first and
    the last here) where ``render`` finds them, and the row is the one without frames;
    a second run into the same place needs --overwrite; unknown labels are refused."""
    import json

    from fpm_taichi.cli.main import main
    from fpm_taichi.io.output import list_frames

    case = stress.REDUCED[0]
    argv = ["stress", "--reduced", "--case", case.label, "--steps", "3", "--quiet",
            "--json", str(tmp_path / "s.json"), "--frames", str(tmp_path / "frames")]
    assert main(argv) == 0
    (row,) = json.loads((tmp_path / "s.json").read_text())["rows"]
    assert row["label"] == case.label and row["steps"] == 3
    frames = list_frames(tmp_path / "frames" / case.slug)
    assert [f.name for f in frames] == ["frame_000000.npz", "frame_000003.npz"]
    bare = stress.run_case(case, steps=3)
    for key in ("outcome", "t", "kinetic_energy", "area_change", "stray_fraction"):
        assert row[key] == bare[key], key
    assert main(argv) == 2
    assert "--overwrite" in capsys.readouterr().err
    assert main(argv + ["--overwrite"]) == 0
    assert main(["stress", "--case", "static-drop r7"]) == 2
    assert "is not a case of the matrix" in capsys.readouterr().err
    assert main(["stress", "--reduced", "--overwrite"]) == 2
    assert "give --frames" in capsys.readouterr().err


@pytest.mark.slow  # 75 cases of 1,000 steps: about 47 minutes on one core of the 2-core VM
def test_full_matrix_has_no_crash():
    """The whole matrix (docs/stability.md): every case ends completed, violated or
    stopped with its step, time and place; none crashes."""
    rows = stress.run_matrix(stress.matrix(), progress=False)
    assert len(rows) == 75
    crashed = [(r["label"], r["message"]) for r in rows if r["outcome"] == "crashed"]
    assert not crashed
    for r in rows:
        if r["outcome"] == "stopped":
            assert "unstable at step" in r["message"] and " at (" in r["message"], r
