"""The two-phase stepper: composed stages, boundary conditions, balance, management,
output and stability stops.  Small clouds (at most a few thousand particles)."""

import json
from dataclasses import replace

import numpy as np
import pytest

from fpm_taichi.io.output import list_frames, read_diagnostics, read_frame
from fpm_taichi.flow.projection import Features, Stepper
from fpm_taichi.flow.scene import Numerics, Phase, Scene
from fpm_taichi.flow.shapes import Circle, Rectangle
from fpm_taichi.flow.simulation import SimulationUnstable, run_scene


CAP = 4096  # one capacity for every stepper here: its kernels are compiled once (conftest)
FREE = {s: "free-slip" for s in ("left", "right", "bottom", "top")}


def vortex(x, y):
    return -np.sin(np.pi * x) * np.cos(np.pi * y), np.cos(np.pi * x) * np.sin(np.pi * y)


def two_phase(sigma=1.0, rho=(1.0, 2.0), mu=(0.1, 0.2), **changes):
    base = dict(name="t", domain=(0, 0, 1, 1), dx=1 / 24, t_end=1.0, sigma=sigma,
                phases=(Phase("a", rho[0], mu[0]),
                        Phase("b", rho[1], mu[1], region=Circle(0.5, 0.5, 0.25))),
                velocity=lambda x, y: (0.1 * np.sin(np.pi * y), 0.05 * np.cos(np.pi * x)),
                numerics=Numerics(manage_every=0))
    base.update(changes)
    return Scene(**base)


def advance(scene, steps, **kwargs):
    st = Stepper(scene, capacity=CAP, **kwargs)
    for _ in range(steps):
        st.step()
    return st.state.to_numpy(), st


def test_features_follow_the_scene():
    f = Features.of(two_phase(sigma=0.0, rho=(1.0, 1.0), mu=(0.0, 0.0)))
    assert not (f.surface_tension or f.variable_density or f.viscous or f.interface)
    assert f.stage_names() == ["move", "neighbours", "stencils", "properties",
                               "body_force", "pressure", "correct"]
    assert Features.of(two_phase(gravity=(0, -1))).buoyancy
    g = Features.of(two_phase())
    assert g.surface_tension and g.variable_density and g.viscous and g.variable_viscosity
    assert Features.of(two_phase(sigma=0.0), all_stages=True).surface_tension


@pytest.mark.slow  # two steppers per scene, about 25 s: beside the other skipping checks
def test_skipping_surface_tension_changes_nothing():
    scene = two_phase(sigma=0.0)
    skipped, st = advance(scene, 4)
    general, gt = advance(scene, 4, all_stages=True)
    assert "interface_force" not in st.stage_seconds
    assert "interface_force" in gt.stage_seconds
    for key in ("x", "v", "p"):
        np.testing.assert_array_equal(skipped[key], general[key])


# slow: 30-40 s each (all-stages Steppers); the default suite keeps
# test_skipping_surface_tension_changes_nothing for the composition
@pytest.mark.slow
def test_skipping_density_and_viscosity_gradients_changes_nothing():
    """The general path computes grad rho and grad mu of constant fields, which are
    zero up to rounding; the solves (rtol 1e-8) then differ by rounding, so the two
    paths agree to the solver tolerance, not bitwise."""
    scene = two_phase(rho=(1.5, 1.5), mu=(0.1, 0.1))
    skipped, _ = advance(scene, 4)
    general, _ = advance(scene, 4, all_stages=True)
    tol = 100 * scene.numerics.rtol
    for key in ("x", "v", "p"):
        scale = np.abs(general[key]).max()
        np.testing.assert_allclose(skipped[key], general[key], rtol=0, atol=tol * scale)


# slow: 30-40 s each (all-stages Steppers); the default suite keeps
# test_skipping_surface_tension_changes_nothing for the composition
@pytest.mark.slow
def test_skipping_the_viscous_solve_matches_the_zero_viscosity_solve():
    """With mu = 0 the FPM viscous row is v*_i = v_i up to the least-squares fit of the
    neighbours, weighted 1 / viscous_pde_weight: the general path approaches the
    skipped one as that weight grows (by the factor of the weight)."""
    def scene(weight):
        return two_phase(sigma=0.0, rho=(1.0, 1.0), mu=(0.0, 0.0),
                         numerics=Numerics(manage_every=0, viscous_pde_weight=weight))

    skipped, _ = advance(scene(1e6), 3)  # no viscous solve: the weight plays no part
    diffs = []
    for weight in (1e4, 1e6):
        general, _ = advance(scene(weight), 3, all_stages=True)
        diffs.append(np.abs(skipped["v"] - general["v"]).max() / np.abs(skipped["v"]).max())
    assert diffs[1] < 1e-5
    assert diffs[0] / diffs[1] > 10


def test_fluid_at_rest_under_gravity_stays_at_rest_with_hydrostatic_pressure():
    """The wall condition dp/dn = rho g.n is consistent with v*.n = dt g.n on the walls:
    a single fluid at rest keeps v = 0 and p = rho g y exactly (p is linear, which the
    least-squares fit reproduces)."""
    scene = Scene(name="tank", domain=(0, 0, 1, 1), dx=1 / 24, t_end=1.0,
                  gravity=(0.0, -9.81), walls=FREE, phases=(Phase("water", 3.0, 0.1),))
    state, st = advance(scene, 5)
    fluid = state["kind"] == 0
    assert np.abs(state["v"][fluid]).max() < 1e-7
    slope = np.polyfit(state["x"][fluid, 1], state["p"][fluid], 1)[0]
    assert slope == pytest.approx(-9.81 * 3.0, rel=1e-6)


@pytest.mark.slow  # in CI's smoke run: 32 s of the default suite's time
@pytest.mark.smoke
def test_stratified_fluids_at_rest_stay_at_rest():
    """Heavy below light under gravity: the buoyancy is an interface force with the
    potential averaged over the band, balanced by the pressure like a drop.  What is
    left comes from the potential still varying across the band (the source treats it
    as constant per particle): 2.5e-5 of the gravity-wave speed sqrt(g h) after five
    steps, where the same scene with gravity as a body force reached 0.07.  Most of it
    is the band's tails (docs/validation.md, "The potential's tails"): with the
    potential's average weighted by the inverse of its error variance, 3.9e-7; with
    the source's grad s . grad c~ (``strength_gradient``), which takes the tails'
    variation of s into the pressure, 1.1e-5."""
    for choice, bound in (({}, 5e-5), ({"potential_weight": "inverse-variance"}, 4e-6),
                          ({"strength_gradient": True}, 2e-5)):
        scene = Scene(name="layers", domain=(0, 0, 1, 1), dx=1 / 24, t_end=1.0,
                      gravity=(0.0, -9.81), walls=FREE,
                      phases=(Phase("light", 1.0, 0.1),
                              Phase("heavy", 3.0, 0.1, region=Rectangle(0, 0, 1, 0.5))),
                      numerics=Numerics(**choice))
        state, _ = advance(scene, 5)
        fluid = state["kind"] == 0
        assert np.abs(state["v"][fluid]).max() < bound * np.sqrt(9.81 * scene.h)
        for lo, hi, rho in ((0.5 + 2 * scene.h, 1.0, 1.0),
                            (0.0, 0.5 - 2 * scene.h, 3.0)):
            sel = fluid & (state["x"][:, 1] > lo) & (state["x"][:, 1] < hi)
            slope = np.polyfit(state["x"][sel, 1], state["p"][sel], 1)[0]
            assert slope == pytest.approx(-9.81 * rho, rel=1e-3)


def test_laplace_small_drop_jump_within_two_percent():
    from fpm_taichi.studies.scenes.laplace import laplace_scene, measure_jump

    scene = laplace_scene(radius=0.25, dx=0.25 / 12)
    st = Stepper(scene, capacity=CAP)
    result = run_scene(scene, None, max_steps=60, progress=False, stepper=st)
    jump = measure_jump(scene, st.state.to_numpy(), 0.25)
    assert abs(jump["relative_error"]) <= 0.02, jump
    area = [r["area_drop"] for r in result.rows if np.isfinite(r["area_drop"])]
    assert len(area) == 6  # measured every 10 steps
    assert max(abs(a / st.initial["area_drop"] - 1) for a in area) < 0.01
    speeds = [r["max_speed"] for r in result.rows]
    assert speeds[-1] < speeds[5]  # the initial spurious currents decay
    # the energy budget of the stability stop (closed box, no gravity): the kinetic
    # energy now plus sigma times the interface length, which the smoothed colour gives
    # within a few per cent of 2 pi R
    from fpm_taichi.flow.simulation import closed_box_energy_budget

    budget = closed_box_energy_budget(st)
    kinetic = result.rows[-1]["kinetic_energy"]
    assert budget - kinetic == pytest.approx(scene.sigma * 2 * np.pi * 0.25, rel=0.05)


def test_particle_management_keeps_each_phase_area_within_one_percent():
    scene = Scene(name="vortex", domain=(0, 0, 1, 1), dx=1 / 32, t_end=1.0,
                  velocity=vortex, walls=FREE,
                  phases=(Phase("a", 1.0, 0.01),
                          Phase("b", 1.0, 0.01, region=Rectangle(0, 0.5, 1, 1))))
    st = Stepper(scene, capacity=CAP)
    result = run_scene(scene, None, progress=False, stepper=st)
    inserted = sum(r["inserted"] for r in result.rows)
    merged = sum(r["merged"] for r in result.rows)
    assert inserted > 0 and merged > 0  # the run needs management
    for name in ("a", "b"):
        change = result.rows[-1][f"area_{name}"] / st.initial[f"area_{name}"] - 1
        assert abs(change) < 0.01, (name, change)
    assert min(r["min_neighbours"] for r in result.rows) >= 6


def test_the_volumes_follow_particle_management_without_a_full_measurement():
    """A step that inserts or merges particles is not a full measurement (its areas are
    NaN): the volumes follow the particles instead (Diagnostics.follow).  Measured
    before each step, the volumes of the particles that stay add up to the sum before
    (a merged pair's to the survivor), each inserted particle has the mean volume of
    those that stayed, and the step's kinetic energy is within 1 % of that of a full
    measurement of the same particles (0.6 % at most measured over 60 steps).  With
    ``measure_after_management`` those steps are full measurements again."""
    scene = Scene(name="vortex", domain=(0, 0, 1, 1), dx=1 / 32, t_end=1.0,
                  velocity=vortex, walls=FREE,
                  phases=(Phase("a", 1.0, 0.01),
                          Phase("b", 1.0, 0.01, region=Rectangle(0, 0.5, 1, 1))))
    st = Stepper(scene, capacity=CAP)
    st.measure_every = 0
    managed = 0
    for _ in range(40):
        st.diagnostics.measure()
        before = st.diagnostics.volume.to_numpy()[:st.n].sum()
        report = st.step()
        if not (report.inserted or report.merged):
            continue
        managed += 1
        assert np.isnan(report.measured["area_a"])
        volume = st.diagnostics.volume.to_numpy()[:st.n]
        origin = st.manager.origin.to_numpy()[:st.n]
        new = origin < 0
        assert new.sum() == report.inserted
        assert volume[~new].sum() == pytest.approx(before, rel=1e-13)
        stayed = origin >= st.n_walls
        np.testing.assert_allclose(volume[new], volume[stayed].mean(), rtol=1e-13)
        fresh = st.diagnostics.measure()["kinetic_energy"]
        assert report.measured["kinetic_energy"] == pytest.approx(fresh, rel=0.01)
    assert managed >= 5
    st.measure_after_management = True  # the stress matrix's choice: such steps measure
    for _ in range(10):
        report = st.step()
        assert np.isfinite(report.measured["area_a"]) == bool(report.inserted
                                                             or report.merged)


def test_run_writes_frames_and_diagnostics_and_renders(tmp_path):
    from fpm_taichi.io.render import render_run

    scene = two_phase(t_end=1.0)
    run_scene(scene, tmp_path, frame_every=2, max_steps=4, progress=False,
              stepper=Stepper(scene, capacity=CAP))
    frames = list_frames(tmp_path)
    assert [read_frame(f)["step"] for f in frames] == [0, 2, 4]
    frame = read_frame(frames[-1])
    assert set(frame["meta"]) == {"scene", "version", "arch", "precision",
                                  "pressure_form", "restart"}
    assert frame["meta"]["pressure_form"] == "fpm"
    assert frame["meta"]["precision"] == "f64" and frame["x"].shape[1] == 2
    diag = read_diagnostics(tmp_path / "diagnostics.csv")
    for column in ("t", "dt", "pressure_iterations", "pressure_residual",
                   "viscous_x_iterations", "max_speed", "kinetic_energy", "area_b",
                   "cx_b", "cy_b"):
        assert len(diag[column]) == 4, column
    assert np.all(diag["pressure_converged"] == 1)
    import matplotlib.image

    pngs = render_run(tmp_path, "pressure", width=64)
    assert len(pngs) == 3 and matplotlib.image.imread(pngs[0]).shape[:2] == (64, 64)


def test_quick_measurement_matches_the_full_one_and_full_ones_come_when_due():
    scene = two_phase()
    st = Stepper(scene, capacity=CAP)
    result = run_scene(scene, None, frame_every=4, max_steps=7, progress=False, stepper=st,
                       measure_every=3)
    measured = [r["step"] for r in result.rows if np.isfinite(r["area_b"])]
    assert measured == [3, 4, 6, 7]  # every 3rd step, each frame and the last step
    quick, full = st.diagnostics.quick(), st.diagnostics.measure()
    assert np.isnan(quick["area_b"]) and full["area_b"] > 0
    for key in ("max_speed", "kinetic_energy", "min_neighbours", "max_neighbours"):
        assert quick[key] == full[key], key  # same particles, same volumes
    n, fluid = st.n, st.state.kind.to_numpy()[:st.n] == 0
    v = st.state.v.to_numpy()[:n][fluid]
    rho = st.fields.rho.to_numpy()[:n][fluid]
    energy = 0.5 * (rho * st.diagnostics.volumes[fluid] * (v ** 2).sum(axis=1)).sum()
    assert full["max_speed"] == np.sqrt((v ** 2).sum(axis=1).max())
    assert full["kinetic_energy"] == pytest.approx(energy, rel=1e-12)
    with pytest.raises(ValueError, match="measure_every"):
        run_scene(scene, None, progress=False, stepper=st, measure_every=0)


def test_second_viscous_component_copies_rows_bit_for_bit():
    """assemble(like=...) gives the rows and right-hand side of a fresh assembly, and
    its matrix records the rows it repeats (from a wall row on: the walls come first)
    until the first solver is assembled again; a fresh assembly records none."""
    st = Stepper(two_phase(), capacity=CAP)
    st.step()
    st.step()
    first, second = st.viscous
    x, normal = st.state.x, st.state.normal
    second.assemble(x, normal, like=first)
    copied = second.off.field().to_numpy(), second.rhs.to_numpy()
    repeats = second.matrix().repeats
    assert repeats.off is first.off.field() and 0 <= repeats.first_row <= st.n_walls
    start = st.neighbors.table()[2].to_numpy()
    shared = slice(start[repeats.first_row], start[st.n])
    assert np.array_equal(copied[0][shared], first.off.field().to_numpy()[shared])
    first.assemble(x, normal)
    assert second.matrix().repeats is None
    second.assemble(x, normal)
    fresh = second.off.field().to_numpy(), second.rhs.to_numpy()
    assert second.matrix().repeats is None
    n = st.n
    assert np.array_equal(copied[0][:n], fresh[0][:n])
    assert np.array_equal(copied[1][:n], fresh[1][:n]) and np.abs(fresh[1][:n]).max() > 0
    with pytest.raises(ValueError, match="same neighbour list"):
        second.assemble(x, normal, like=st.pressure)


def test_the_phase_averages_from_the_fits_weights_are_the_evaluated_ones_bit_for_bit():
    """smooth_phase_fields with the weights the stencils' fit kept (the step's path)
    gives what evaluating them gives; with other weights it does not."""
    import taichi as ti

    from fpm_taichi.engine.field_pool import allocate
    from fpm_taichi.flow import interface

    st = Stepper(two_phase(), capacity=CAP)
    st.step()
    st.step()
    s, nl = st.state, st.neighbors
    assert st.ops.built_on == nl.builds
    weights = st.ops.kept_fit().weights
    out = [interface.Properties(*(allocate(float, CAP) for _ in range(3)))
           for _ in range(3)]
    doubled = allocate(float, weights.shape[0])
    doubled.from_numpy(2.0 * weights.to_numpy())

    def average(props, kept, w):
        interface.smooth_phase_fields(
            nl.neighborhood(s.x, s.kind), s.n,
            interface.Phases(s.phase, st.density, st.viscosity), props, st.h, st.alpha,
            st.period, st._walls, 0, st._contact, kept, w)
        ti.sync()
        return np.stack([f.to_numpy()[:s.n] for f in props])

    evaluated = average(out[0], False, weights)
    assert np.array_equal(average(out[1], True, weights), evaluated)
    assert not np.array_equal(average(out[2], True, doubled), evaluated)


def test_progress_says_how_the_krylov_iterations_run(capsys):
    from fpm_taichi.engine import krylov

    st = Stepper(two_phase(), capacity=CAP)
    run_scene(st.scene, None, max_steps=1, progress=True, stepper=st)
    assert f"Krylov iterations: serial (below {krylov.SERIAL_BELOW_CPU} particles)" \
        in capsys.readouterr().err
    try:
        krylov.set_serial_below(0)
        run_scene(st.scene, None, max_steps=2, progress=True, stepper=st)
    finally:
        krylov.set_serial_below(None)
    assert "Krylov iterations: parallel" in capsys.readouterr().err


def test_unstable_run_stops_with_step_time_and_place(tmp_path):
    scene = two_phase()
    st = Stepper(scene, capacity=CAP)

    def poison(stepper, row):
        if stepper.step_index == 2:
            v = stepper.state.v.to_numpy()
            v[stepper.n_walls + 7] = np.nan
            stepper.state.v.from_numpy(v)

    with pytest.raises(SimulationUnstable, match=r"step 3, t = .*particle"):
        run_scene(scene, tmp_path, frame_every=100, progress=False, stepper=st,
                  on_step=poison)
    assert len(read_diagnostics(tmp_path / "diagnostics.csv")["t"]) == 2
    assert list_frames(tmp_path)  # the frames written so far are kept


def test_energy_beyond_what_the_forces_supply_stops_the_run(tmp_path):
    """A kinetic energy more than twice the closed box's budget stops the run, before
    the one-step check sees anything; no budget where a body force works without
    bound."""
    import math
    from types import SimpleNamespace

    from fpm_taichi.flow.simulation import ENERGY_MARGIN, closed_box_energy_budget

    scene = two_phase()
    st = Stepper(scene, capacity=CAP)
    budget = closed_box_energy_budget(st)
    assert 0 < budget < math.inf
    # psi = A sin(pi x) sin(pi y): divergence-free, no flow through the walls, kinetic
    # energy rho pi^2 A^2 / 4 >= 2 ENERGY_MARGIN budget (rho >= 1); its top speed pi A
    # moves no particle h in a step
    amplitude = math.sqrt(8 * ENERGY_MARGIN * budget) / math.pi

    def pump(stepper, row):
        if stepper.step_index == 2:
            x, v = stepper.state.x.to_numpy(), stepper.state.v.to_numpy()
            fluid = slice(stepper.n_walls, stepper.n)
            px, py = np.pi * x[fluid, 0], np.pi * x[fluid, 1]
            v[fluid, 0] = amplitude * np.pi * np.sin(px) * np.cos(py)
            v[fluid, 1] = -amplitude * np.pi * np.cos(px) * np.sin(py)
            stepper.state.v.from_numpy(v)

    with pytest.raises(SimulationUnstable, match=r"step 3, .*kinetic energy .* more "
                                                 r"than 2 x the .* forces can supply"):
        run_scene(scene, tmp_path, frame_every=100, progress=False, stepper=st,
                  on_step=pump)
    moving_lid = SimpleNamespace(scene=replace(scene, wall_velocity={"top": (1.0, 0.0)}))
    assert closed_box_energy_budget(moving_lid) == math.inf


def test_adaptive_dt_is_the_smallest_limit_and_names_it():
    """The limits written out by hand (timestep.py) for the initial speed: advection
    0.2 h / max|v|, capillary 0.5 sqrt((rho_1 + rho_2) h^3 / (4 pi sigma)), gravity
    0.25 sqrt(h / |g|), dt_max t_end / 20; each in turn made the smallest, and the
    first step of a stepper takes the smallest and names it."""
    import math

    from fpm_taichi.flow.timestep import TimeStepLimits

    def by_hand(scene, speed):
        h, rho, sigma = scene.h, scene.densities.sum(), scene.sigma
        return {"advection": 0.2 * h / speed,
                "capillary": 0.5 * math.sqrt(rho * h ** 3 / (4 * math.pi * sigma)),
                "gravity": 0.25 * math.sqrt(h / 1.0), "dt_max": scene.t_end / 20}

    for name, changes, speed in (("capillary", {}, 0.15), ("advection", dict(sigma=0.01), 3.0),
                                 ("gravity", dict(sigma=0.01, t_end=10.0), 0.15),
                                 ("dt_max", dict(sigma=0.01, t_end=0.1), 0.15)):
        scene = two_phase(gravity=(0.0, -1.0), **changes)
        limits = by_hand(scene, speed)
        assert min(limits, key=limits.get) == name
        dt, limit = TimeStepLimits(scene).dt(speed)
        assert limit == name and dt == pytest.approx(limits[name], rel=1e-12)
    scene = two_phase(gravity=(0.0, -1.0))
    st = Stepper(scene, capacity=CAP)
    speed = np.abs(st.state.v.to_numpy()[:st.n]).max()
    report = st.step()
    limits = by_hand(scene, speed)
    assert report.limit == min(limits, key=limits.get) == "capillary"
    assert report.dt == pytest.approx(limits["capillary"], rel=1e-12)


@pytest.mark.slow
@pytest.mark.parametrize("ratio", [pytest.param(1.0, marks=pytest.mark.smoke), 10.0])
def test_laplace_fine_drop_jump_within_one_percent(ratio):
    """25 spacings per radius, 400 steps: the jump within 1 % (validation.md's target at
    this resolution).  The ratio-1 drop is in CI's smoke run (``pytest -m smoke``)."""
    from fpm_taichi.studies.laplace_study import run_laplace

    s = run_laplace(0.25, 1.0, ratio, 0.01, None, max_steps=400, progress=False)
    assert abs(s["relative_error"]) <= 0.01, s
    assert s["area_change"] < 0.01


@pytest.mark.slow
def test_laplace_drop_stable_for_2000_steps_with_small_spurious_currents(tmp_path):
    from fpm_taichi.studies.laplace_study import run_laplace

    s = run_laplace(0.25, 1.0, 1.0, 0.25 / 12, tmp_path, t_end=100.0, max_steps=2000,
                    progress=False)
    assert s["steps"] == 2000
    assert s["capillary_number"] < 1e-4 and s["speed_trend"] <= 1.05, s
    assert s["area_change"] < 0.01 and abs(s["relative_error"]) <= 0.02
    assert json.loads((tmp_path / "summary.json").read_text())["steps"] == 2000
