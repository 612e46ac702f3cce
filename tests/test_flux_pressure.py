"""The flux-form pressure projection (fpm_taichi.flow.flux_pressure): consistency of its
operators, energy of repeated projections at large density ratios (with the FPM form
as the negative control that shows the defect it removes), the automatic choice of
the form, and a static bubble 1000 times lighter than its surroundings."""

import numpy as np
import pytest
import taichi as ti

import fpm_taichi as fpm
from fpm_taichi.flow.flux_pressure import FluxPressure
from fpm_taichi.studies.laplace_study import run_laplace
from fpm_taichi.flow.projection import Stepper
from fpm_taichi.flow.scene import Numerics, Phase, Scene, pressure_form
from fpm_taichi.flow.shapes import Circle
from fpm_taichi.engine.state import FLUID, WALL



def _operator_errors(points):
    """Max errors of G_k(f) against grad f / rho and of L_k(f) against
    div(grad f / rho), for f = x^2 + x y + sin(2y), rho = 2 + x, away from the walls."""
    box = fpm.Box(0.0, 0.0, 1.0, 1.0)
    cloud = fpm.jittered_box(box, points, seed=3)
    walls_first = np.argsort(cloud.kind != WALL, kind="stable")
    kind, normal = cloud.kind[walls_first], cloud.normal[walls_first]
    state = fpm.ParticleState(capacity=cloud.n)
    state.set_particles(cloud.x[walls_first], kind=kind, normal=normal)
    nl = fpm.NeighborList(cloud.n, box, h=3.0 * cloud.dx)
    nl.build(state.x, cloud.n)
    x, y = cloud.x[walls_first].T
    values = {"f": x ** 2 + x * y + np.sin(2 * y), "rho": 2.0 + x}
    fields = {}
    for name, value in values.items():
        fields[name] = ti.field(float, cloud.n)
        fields[name].from_numpy(value)
    flux = FluxPressure(nl, alpha=6.25, n_walls=int((kind == WALL).sum()))
    flux.build(state.x)
    flux.assemble(fields["rho"], state.x, state.kind, state.normal)
    grad = ti.Vector.field(2, float, cloud.n)
    lap = ti.field(float, cloud.n)
    flux.gradient_k(fields["f"], state.kind, grad)
    flux.laplacian_k(fields["f"], lap)
    rho = values["rho"]
    fx, fy = 2 * x + y, x + 2 * np.cos(2 * y)
    exact_grad = np.column_stack([fx, fy]) / rho[:, None]
    # div(grad f / rho) = lap f / rho - (d rho/dx) f_x / rho^2
    exact_lap = (2.0 - 4 * np.sin(2 * y)) / rho - fx / rho ** 2
    inner = (kind == FLUID) & (np.minimum.reduce([x, y, 1 - x, 1 - y]) > 3.5 / points)
    grad_err = np.abs(grad.to_numpy() - exact_grad)[inner].max()
    lap_err = np.abs(lap.to_numpy() - exact_lap)[inner].max()
    return grad_err, lap_err


def test_flux_operators_are_consistent_and_converge():
    coarse, fine = _operator_errors(24), _operator_errors(48)
    assert fine[0] < 0.02 and fine[1] < 0.5
    assert coarse[0] / fine[0] > 2.5  # second order gradient of a smooth field
    assert coarse[1] / fine[1] > 1.5  # at least first order Laplacian


def _drop_scene(ratio, form, passes=1):
    return Scene(name="projection", domain=(0.0, 0.0, 1.0, 1.0), dx=1 / 24, t_end=1.0,
                 phases=(Phase("outside", 1.0), Phase("drop", ratio,
                                                      region=Circle(0.5, 0.5, 0.25))),
                 numerics=Numerics(pressure_form=form, pressure_passes=passes))


def _energy_of_repeated_projections(ratio, form, times=6):
    """Kinetic energy sum rho_i |v_i|^2 / 2 (equal volumes) after each projection of a
    random velocity field; the first entry is after the first projection."""
    stepper = Stepper(_drop_scene(ratio, form))
    n, nw = stepper.n, stepper.n_walls
    v = np.zeros((stepper.capacity, 2))
    v[nw:n] = np.random.default_rng(1).normal(size=(n - nw, 2))
    stepper.state.v.from_numpy(v)
    energies = []
    for _ in range(times):
        info = stepper.project(0.01)
        assert info.converged
        rho = stepper.fields.rho.to_numpy()[nw:n]
        speed2 = (stepper.state.v.to_numpy()[nw:n] ** 2).sum(axis=1)
        energies.append(0.5 * float((rho * speed2).sum()))
    return np.array(energies)


@pytest.mark.parametrize("ratio", [1000.0, 0.001])
def test_flux_projection_adds_no_energy_at_large_density_ratios(ratio):
    energy = _energy_of_repeated_projections(ratio, "flux")
    assert np.all(np.isfinite(energy))
    assert energy[-1] <= 1.02 * energy[0]


def test_fpm_projection_adds_no_energy_at_equal_densities():
    energy = _energy_of_repeated_projections(1.0, "fpm")
    assert energy[-1] <= 1.02 * energy[0]


def test_fpm_projection_gains_energy_at_ratio_1000():
    """The defect the flux form removes (the negative control of the test above)."""
    energy = _energy_of_repeated_projections(1000.0, "fpm")
    assert energy[-1] > 1.5 * energy[0]


def _divergence_after_a_step(form, passes):
    """RMS of h div v / max|v| over the fluid particles after one step of the drop at
    ratio 10 from a smooth velocity that is not divergence-free (the form's own
    divergence, at the step's positions), and the step's solves."""
    stepper = Stepper(_drop_scene(10.0, form, passes))
    n, nw = stepper.n, stepper.n_walls
    x = stepper.state.to_numpy()["x"][nw:n]
    v = np.zeros((stepper.capacity, 2))
    v[nw:n, 0] = np.sin(2 * np.pi * x[:, 1]) * np.sin(np.pi * x[:, 0])
    v[nw:n, 1] = np.cos(3 * np.pi * x[:, 0]) * np.sin(np.pi * x[:, 1])
    stepper.state.v.from_numpy(v)
    stepper.max_speed = float(np.abs(v).max())
    report = stepper.step()
    ops = stepper.flux.ops if stepper.flux else stepper.ops
    ops.divergence(stepper.state.v, stepper.fields.scratch)
    div = stepper.fields.scratch.to_numpy()[nw:stepper.n]
    speed = np.abs(stepper.state.v.to_numpy()[nw:stepper.n]).max()
    return float(np.sqrt(np.mean(div ** 2)) * stepper.h / speed), report.solves


@pytest.mark.parametrize("form", ["fpm", "flux"])
def test_each_pressure_pass_takes_divergence_off(form):
    """Numerics.pressure_passes: each further pass projects the corrected velocity
    again, so the divergence left after a step falls with the passes (measured: FPM
    form 0.072, 0.025, 0.015 for one, two and three passes; flux form 0.109, 0.070,
    0.050), and every pass's solve is reported and converged."""
    one, _ = _divergence_after_a_step(form, 1)
    three, solves = _divergence_after_a_step(form, 3)
    assert sorted(solves) == ["pressure", "pressure_pass2", "pressure_pass3"]
    assert all(info.converged for info in solves.values())
    assert three < (0.3 if form == "fpm" else 0.6) * one


@pytest.mark.parametrize("ratio, form, expected", [
    (1000.0, "auto", "flux"), (0.001, "auto", "flux"), (100.0, "auto", "flux"),
    (10.0, "auto", "fpm"), (1000.0, "fpm", "fpm"), (1.0, "flux", "flux")])
def test_pressure_form_auto_follows_the_density_ratio(ratio, form, expected):
    assert pressure_form(_drop_scene(ratio, form)) == expected


@pytest.mark.parametrize("ratio", [1000.0, 10.0])
def test_stepper_runs_the_pressure_form_it_reports(ratio):
    stepper = Stepper(_drop_scene(ratio, "auto"))
    assert stepper.pressure_form == pressure_form(stepper.scene)
    assert (stepper.flux is None) == (stepper.pressure_form == "fpm")


def test_numerics_rejects_an_unknown_pressure_form():
    with pytest.raises(ValueError, match="pressure_form"):
        Numerics(pressure_form="mac")


@pytest.mark.slow  # in CI's smoke run: 22 s of the default suite's time
@pytest.mark.smoke
def test_static_bubble_at_density_ratio_1000_stays_at_rest():
    """Air in water: a bubble 1000 times lighter than the liquid around it, with the
    default numerics (the flux form).  With the FPM form this run stops unstable at
    step 27 (a particle at 740 m/s)."""
    summary = run_laplace(density_ratio=0.001, t_end=100.0, max_steps=60,
                          progress=False)
    assert summary["steps"] == 60
    assert abs(summary["relative_error"]) < 0.02
    assert summary["capillary_number"] < 1e-3
    assert summary["speed_trend"] < 1.0  # the spurious currents decay
    assert summary["area_change"] < 0.01


def _bubble_velocity(stepper):
    """V_c: the mean vertical velocity of the bubble's particles (each of area dx^2)."""
    n = stepper.n
    v = stepper.state.v.to_numpy()[:n, 1]
    bubble = (stepper.state.kind.to_numpy()[:n] == FLUID) & \
        (stepper.state.phase.to_numpy()[:n] == 1)
    return v[bubble].mean()


@pytest.mark.slow  # in CI's smoke run: four steppers of their own
@pytest.mark.smoke
def test_the_flux_projection_gives_the_first_step_its_whole_acceleration():
    """The case-1 bubble at dx = 1/24 from rest, three steps: the increments
    (V_c^{n+1} - V_c^n) / dt of an exact projection are the same from the first step on,
    up to what viscosity takes as the flow starts (the reference's V_c / t is 0.537 at
    t = 0.002).  The flux form's are 0.460, 0.443, 0.424.  And a projection is
    idempotent: a step of dt = 1e-8 after the first (dt = 0.005) projects the velocity
    again with no time for a force to act, and moves V_c by 0.6 %.  The FPM form is an
    approximate projection: its corrected velocity keeps a divergence that the next
    step removes, so its first step reads about half the second (0.260, 0.410, 0.425)
    and the second projection raises V_c by 61 % (docs/validation.md, "The first steps,
    and the FPM pressure form's projection"), the negative control.  With three
    pressure passes (``Numerics.pressure_passes``) the FPM form's first step reads
    0.434 against its second's 0.444, and a second projection raises V_c by 5 %."""
    from dataclasses import replace

    from fpm_taichi.studies.scenes.rising_bubble import rising_bubble_scene

    scene = rising_bubble_scene(dx=1 / 24)
    increments, reprojected = {}, {}
    for form, passes in (("flux", 1), ("fpm", 1), ("fpm", 3)):
        numerics = replace(scene.numerics, pressure_form=form, pressure_passes=passes)
        stepper = Stepper(replace(scene, numerics=numerics))
        before, steps = 0.0, []
        for _ in range(3):
            report = stepper.step()
            now = _bubble_velocity(stepper)
            steps.append((now - before) / report.dt)
            before = now
        increments[form, passes] = steps
        stepper = Stepper(replace(scene, numerics=replace(numerics, dt_max=0.005)))
        stepper.step()
        first = _bubble_velocity(stepper)
        stepper.step(remaining=1e-8)
        reprojected[form, passes] = _bubble_velocity(stepper) / first - 1
    flux, fpm_form = increments["flux", 1], increments["fpm", 1]
    assert flux[0] == pytest.approx(flux[1], rel=0.1)
    assert flux[0] > 0.8 * 0.537
    assert abs(reprojected["flux", 1]) < 0.02
    assert fpm_form[0] < 0.7 * fpm_form[1]
    assert reprojected["fpm", 1] > 0.3
    passes = increments["fpm", 3]
    assert passes[0] == pytest.approx(passes[1], rel=0.05)
    assert abs(reprojected["fpm", 3]) < 0.1
