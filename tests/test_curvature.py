"""Curvature that varies along the interface (issue 9): the exact shapes, the
closest-point search, the mode fit, and the interface fields of real clouds."""

import json
import math

import numpy as np
import pytest

from fpm_taichi.flow.scene import Numerics
from fpm_taichi.studies import curvature_study as cs

SHAPES = [cs.PerturbedCircle(0.25, 0.05, m, 0.5, 0.5) for m in cs.MODES] \
    + [cs.PerturbedCircle(0.25, 0.05, 4, 0.5, 0.5, math.pi / 8),
       cs.Ellipse(0.3125, 0.2, 0.5, 0.5)]


def _finite_differences(shape, t, step=1e-4):
    """c', c'' and the curvature (x' y'' - y' x'') / |c'|^3 from central differences of
    the curve's points."""
    before, at, after = shape.point(t - step), shape.point(t), shape.point(t + step)
    d1 = (after - before) / (2 * step)
    d2 = (after - 2 * at + before) / step ** 2
    kappa = (d1[:, 0] * d2[:, 1] - d1[:, 1] * d2[:, 0]) / np.linalg.norm(d1, axis=1) ** 3
    return d1, d2, kappa


def test_circle_curvature_is_one_over_radius():
    circle = cs.PerturbedCircle(0.3)
    t = np.linspace(0.0, 2 * math.pi, 50)
    assert np.allclose(circle.curvature(t), 1 / 0.3, rtol=1e-14)
    assert np.allclose(np.linalg.norm(circle.point(t), axis=1), 0.3, rtol=1e-14)


@pytest.mark.parametrize("shape", SHAPES, ids=lambda s: s.name)
def test_exact_curvature_and_derivatives_match_finite_differences(shape):
    t = np.linspace(0.0, 2 * math.pi, 97)
    d1, d2, kappa = _finite_differences(shape, t)
    exact_d1, exact_d2 = shape.derivatives(t)
    scale = shape.curvature(t).max()
    assert np.allclose(shape.curvature(t), kappa, rtol=1e-5, atol=1e-5 * scale)
    assert np.allclose(exact_d1, d1, atol=1e-6)
    assert np.allclose(exact_d2, d2, atol=1e-4)


@pytest.mark.parametrize("m", cs.MODES)
def test_small_perturbation_curvature_is_first_order_mode(m):
    """kappa R = 1 + eps (m^2 - 1) cos(m theta) + O(eps^2)."""
    eps = 1e-5
    shape = cs.PerturbedCircle(1.0, eps, m)
    t = np.linspace(0.0, 2 * math.pi, 64)
    assert np.allclose((shape.curvature(t) - 1) / eps, (m * m - 1) * np.cos(m * t),
                       atol=1e-3 * m * m)


@pytest.mark.parametrize("shape", SHAPES, ids=lambda s: s.name)
def test_closest_points_of_points_on_the_normals(shape):
    """A point at distance d along the outward normal of c(t0) has its foot at t0
    (|d| well below the radius of curvature)."""
    t0 = np.linspace(0.0, 2 * math.pi, 40, endpoint=False) + 0.01
    d = np.resize([-0.02, -0.005, 0.005, 0.02], len(t0))
    d1, _ = shape.derivatives(t0)
    outward = np.column_stack([d1[:, 1], -d1[:, 0]]) / np.linalg.norm(d1, axis=1)[:, None]
    points = shape.point(t0) + d[:, None] * outward
    t, theta, dist, inward = cs.foot_geometry(shape, points)
    assert np.allclose(np.angle(np.exp(1j * (t - t0))), 0.0, atol=1e-9)
    assert np.allclose(dist, d, atol=1e-12)
    assert np.allclose(inward, -outward, atol=1e-9)
    foot = shape.point(t0)
    assert np.allclose(theta, np.arctan2(foot[:, 1] - 0.5, foot[:, 0] - 0.5))


def test_mode_fit_recovers_synthetic_amplitudes():
    rng = np.random.default_rng(3)
    theta = rng.uniform(0.0, 2 * math.pi, 400)
    values = 3.0 + 0.7 * np.cos(4 * theta) - 0.2 * np.sin(4 * theta)
    assert np.allclose(cs.mode_fit(theta, values, 4), (3.0, 0.7, -0.2), atol=1e-12)
    weights = rng.uniform(0.0, 1.0, 400)
    weights[:50] = 0.0
    values[:50] = 1e3  # ignored: zero weight
    assert np.allclose(cs.mode_fit(theta, values, 4, weights), (3.0, 0.7, -0.2),
                       atol=1e-10)
    noisy = 3.0 + 0.7 * np.cos(4 * theta) + rng.normal(0.0, 0.1, 400)
    _, a, b = cs.mode_fit(theta, noisy, 4)
    assert abs(a - 0.7) < 0.05 and abs(b) < 0.05  # about 7 standard errors


def test_kappa_errors_read_a_halved_mode():
    theta = np.linspace(0.0, 2 * math.pi, 200, endpoint=False)
    exact = 4.0 * (1 + 0.3 * np.cos(2 * theta))
    kappa = 4.0 * (1 + 0.15 * np.cos(2 * theta))
    near = np.ones(200, bool)
    out = cs.kappa_errors(kappa, exact, np.ones(200), near, 0.25, theta, 2)
    assert out["mode_ratio"] == pytest.approx(0.5, abs=1e-12)
    assert out["mode_quadrature"] == pytest.approx(0.0, abs=1e-12)
    assert out["mean_error"] == pytest.approx(0.0, abs=1e-12)
    assert out["max_error"] == pytest.approx(0.15, rel=1e-9)
    assert out["l2_error"] == pytest.approx(0.15 / math.sqrt(2), rel=1e-9)
    # a turned mode: the ratio is the part in phase with the exact mode, the
    # quadrature the part a quarter period off
    exact = 4.0 * (1 + 0.3 * np.sin(2 * theta))
    kappa = 4.0 * (1 + 0.15 * np.sin(2 * theta) + 0.06 * np.cos(2 * theta))
    out = cs.kappa_errors(kappa, exact, np.ones(200), near, 0.25, theta, 2)
    assert out["mode_ratio"] == pytest.approx(0.5, abs=1e-12)
    assert abs(out["mode_quadrature"]) == pytest.approx(0.2, abs=1e-12)


def test_a_turned_shape_is_the_same_curve_turned():
    turned = cs.PerturbedCircle(0.25, 0.05, 4, 0.5, 0.5, math.pi / 8)
    plain = cs.PerturbedCircle(0.25, 0.05, 4, 0.5, 0.5)
    t = np.linspace(0.0, 2 * math.pi, 64)
    assert np.allclose(turned.curvature(t + math.pi / 8), plain.curvature(t), rtol=1e-13)
    assert turned.name == "r = R(1 + 0.05 cos 4(theta - 22.5 deg))"
    assert [s.turn for s in cs.study_shapes() if s.mode == 4] == [0.0, math.pi / 8]


def test_target_needs_every_mode_within_tolerance_and_converging():
    def row(shape, mode, resolution, ratio):
        return {"shape": shape, "mode": mode, "resolution": resolution,
                "kappa": {cs.DEFAULT_KEY: {"mode_ratio": ratio}}}

    good = [row("a", 2, 12, 0.9), row("a", 2, 25, 0.99), row("a", 2, 50, 0.995),
            row("b", 8, 25, 0.1)]  # mode 8 is not part of the target
    assert cs.targets_met(good) is True
    assert cs.targets_met(good + [row("c", 4, 25, 0.97)]) is False
    assert cs.targets_met(good[:2] + [row("a", 2, 50, 0.985)]) is False  # not converging
    assert cs.targets_met([row("a", 2, 12, 1.0)]) is None


def test_bad_resolutions_are_a_clear_error():
    with pytest.raises(ValueError, match="at least 6; got 4"):
        cs.check_resolutions([12, 4])


# ------------------------------------------------------------------ real clouds
UNCOMPENSATED = cs.DEFAULT_SMOOTHING[:2] + (False,)  # the default filter alone


@pytest.fixture(scope="module")
def clouds():
    """Circle at R/dx = 12; mode 4 at R/dx = 12 and 18 (with the default filter without
    its compensation too); the circle at R/dx = 12 with the fitted seeding (the default
    smoothing only)."""
    centre = lambda n: cs.box_side(n) / 2  # noqa: E731
    default = (cs.DEFAULT_SMOOTHING,)
    circle = cs.measure_shape(cs.PerturbedCircle(0.25, cx=centre(12), cy=centre(12)), 12,
                              smoothings=default)
    fitted = cs.measure_shape(
        cs.PerturbedCircle(0.25, cx=centre(12), cy=centre(12)), 12, smoothings=default,
        numerics=Numerics(seeding="fitted"))
    with_twin = default + (UNCOMPENSATED,) if cs.DEFAULT_SMOOTHING[2] else default
    mode4 = {n: cs.measure_shape(cs.PerturbedCircle(0.25, cs.EPSILON, 4, centre(n),
                                                    centre(n)), n, smoothings=with_twin)
             for n in (12, 18)}
    return circle, mode4, fitted


def test_circle_cloud_mean_curvature_within_two_percent(clouds):
    circle, _, _ = clouds
    key = cs.DEFAULT_KEY
    assert abs(circle["kappa"]["raw"]["mean_error"]) < 0.02
    assert abs(circle["kappa"][key]["mean_error"]) < 0.02
    # the band average removes most of the raw curvature's scatter
    assert circle["kappa"][key]["l2_error"] < 0.5 * circle["kappa"]["raw"]["l2_error"]
    assert circle["interface_particles"] > 2 * math.pi * 12


def test_rows_along_the_circle_put_its_normal_ten_times_closer(clouds):
    """The lattice's staircase leaves the normal 4.4 degrees off (RMS) at R/dx = 12;
    the fitted seeding's rows 0.11 (docs/validation.md, "Rows along the interface")."""
    circle, _, fitted = clouds
    assert circle["normal"]["rms_deg"] > 3.0
    assert fitted["normal"]["rms_deg"] < 0.1 * circle["normal"]["rms_deg"]
    assert fitted["kappa"]["raw"]["l2_error"] < 0.25 * circle["kappa"]["raw"]["l2_error"]
    assert abs(fitted["kappa"][cs.DEFAULT_KEY]["mean_error"]) < 0.01


def _largest_gain(num):
    """max over y = k^2 h^2 / (4 alpha) of the default filter's transfer (scene.py,
    Numerics.curvature_filter and curvature_compensation): exp(-n y) or
    1 - (1 - exp(-n y))^3, times 1 + s (1 - exp(-y)) with the compensation's s stages."""
    y, n = np.linspace(0.0, 2.0, 200001), num.curvature_passes
    gain = np.exp(-n * y) if num.curvature_filter == "gaussian" \
        else 1 - (1 - np.exp(-n * y)) ** 3
    stages = (num.colour_passes + 2) * num.curvature_compensation
    return float((gain * (1 + stages * (1 - np.exp(-y)))).max())


def test_mode_4_raw_amplitude_converges_and_smoothing_flattens_it(clouds):
    _, mode4, _ = clouds
    key = cs.DEFAULT_KEY
    raw = {n: row["kappa"]["raw"]["mode_ratio"] for n, row in mode4.items()}
    assert abs(raw[18] - 1) < abs(raw[12] - 1)
    for row in mode4.values():
        # the default filter is low-pass: it can only take amplitude away from the raw
        # curvature's, but for the compensation's gain in its passband
        assert row["kappa"][key]["mode_ratio"] < \
            _largest_gain(Numerics()) * row["kappa"]["raw"]["mode_ratio"]
        # shape and lattice are symmetric about the x axis: no sin(m theta) part
        assert abs(row["kappa"]["raw"]["mode_quadrature"]) < 1e-4


def test_on_rows_the_mode_ratio_does_not_depend_on_how_the_lattice_is_turned(clouds):
    """Mode 4 at R/dx = 12 turned by a quarter period (sin 4 theta): on the fitted rows
    the default curvature keeps the same part of it in both turns (measured 0.6748 and
    0.6721, the quadrature below 1e-3); on the lattice the staircase meets the two
    turns at other places and the ratio moves by a third (0.527 and 0.699), the
    negative control (docs/validation.md, "Curvature that varies")."""
    c = cs.box_side(12) / 2
    key = cs.DEFAULT_KEY
    _, mode4, _ = clouds
    ratio = {("lattice", 0.0): mode4[12]["kappa"][key]["mode_ratio"]}
    for seeding, turn in (("lattice", math.pi / 8), ("fitted", 0.0), ("fitted", math.pi / 8)):
        shape = cs.PerturbedCircle(0.25, cs.EPSILON, 4, c, c, turn)
        row = cs.measure_shape(shape, 12, smoothings=(cs.DEFAULT_SMOOTHING,),
                               numerics=Numerics(seeding=seeding))
        ratio[seeding, turn] = row["kappa"][key]["mode_ratio"]
        if seeding == "fitted":
            assert abs(row["kappa"][key]["mode_quadrature"]) < 0.005
    assert abs(ratio["fitted", math.pi / 8] - ratio["fitted", 0.0]) < 0.01
    assert abs(ratio["lattice", math.pi / 8] - ratio["lattice", 0.0]) > 0.1


def _mode4_stepper():
    """A stepper on the mode-4 cloud at R/dx = 12 (5 Gaussian passes) with its interface
    fields computed, and the shape's centre coordinate."""
    from fpm_taichi.engine import runtime
    from fpm_taichi.flow.projection import FIELD_TREES, Stepper

    c = cs.box_side(12) / 2
    shape = cs.PerturbedCircle(0.25, cs.EPSILON, 4, c, c)
    runtime.make_room(FIELD_TREES)
    stepper = Stepper(cs.curvature_scene(shape, 12, smoothing=("gaussian", 5, False)))
    stepper.interface_fields()
    return stepper, c


@pytest.mark.slow  # an option's path with a stepper of its own: kept out of the suite's time
def test_flat_filter_and_compensation_are_gaussian_filters_combined():
    """curvature_filter = "flat" with n passes is F = 3 B^n - 3 B^2n + B^3n (to
    rounding), B^k kappa the Gaussian filter of k passes, and curvature_compensation
    with s stages is (1 + s) F - s B F, on the mode-4 cloud at R/dx = 12 (one stepper,
    its band average run for each); each keeps more of mode 4 than the one before:
    B^n < F < the compensated F."""
    stepper, c = _mode4_stepper()
    f, n = stepper.fields, stepper.n
    kappa = {}
    for passes, flat, stages in ((5, False, 0), (6, False, 0), (10, False, 0),
                                 (11, False, 0), (15, False, 0), (16, False, 0),
                                 (5, True, 0), (5, True, 3)):
        stepper._band_average(f.kappa_raw, f.kappa, passes, True, False, flat, stages)
        kappa[passes, flat, stages] = f.kappa.to_numpy()[:n]
    B = {k: kappa[k, False, 0] for k in (5, 6, 10, 11, 15, 16)}
    flat = 3 * B[5] - 3 * B[10] + B[15]
    compensated = 4 * flat - 3 * (3 * B[6] - 3 * B[11] + B[16])
    scale = np.abs(compensated).max()
    assert np.abs(kappa[5, True, 0] - flat).max() < 1e-12 * scale
    assert np.abs(kappa[5, True, 3] - compensated).max() < 1e-12 * scale
    x = stepper.state.x.to_numpy()[:n] - c
    theta = np.arctan2(x[:, 1], x[:, 0])
    band = B[5] != 0

    def amplitude(k):
        return cs.mode_fit(theta[band], k[band], 4)[1]

    assert amplitude(kappa[5, True, 3]) > amplitude(kappa[5, True, 0]) \
        > amplitude(B[5]) > 0


def test_the_band_average_visits_the_band_only_and_leaves_zero_off_it():
    """mark_band lists the particles with near_band 1 in increasing index, and a band
    average (the flat filter and the compensation, both work fields) gives the same
    values whatever its work fields held before (NaN here) and zero off the band."""
    stepper, c = _mode4_stepper()
    f, n = stepper.fields, stepper.n
    near = f.near_band.to_numpy()[:n] == 1
    assert 0 < near.sum() < n
    assert np.array_equal(f.band_members.to_numpy()[:f.band_size[None]], np.flatnonzero(near))
    stepper._band_average(f.kappa_raw, f.kappa, 5, True, False, True, 3)
    kappa = f.kappa.to_numpy()[:n]
    f.scratch.fill(np.nan)
    f.band_work.fill(np.nan)
    stepper._band_average(f.kappa_raw, f.kappa, 5, True, False, True, 3)
    again = f.kappa.to_numpy()[:n]
    assert np.array_equal(again, kappa)
    assert np.all(again[~near] == 0.0) and np.all(np.isfinite(again[near]))
    assert np.abs(again[near]).min() > 0


def test_passes_in_launches_of_six_give_what_one_pass_at_a_time_gives():
    """A band average of n passes, run interface.PASSES_PER_LAUNCH (6) to a launch and
    the rest in one more, equals n one-pass averages in a row bit for bit, for n below,
    at and past one launch's passes (7 and 13 end with a launch of one, the result in
    the other work field), and each pass changes the curvature."""
    from fpm_taichi.flow import interface

    assert interface.PASSES_PER_LAUNCH == 6
    stepper, _ = _mode4_stepper()
    f, n = stepper.fields, stepper.n
    chained = {}
    for k in range(1, 14):
        stepper._band_average(f.kappa_raw if k == 1 else f.kappa, f.kappa, 1, True, False)
        chained[k] = f.kappa.to_numpy()[:n]
    for passes in (5, 6, 7, 12, 13):
        stepper._band_average(f.kappa_raw, f.kappa, passes, True, False)
        assert np.array_equal(f.kappa.to_numpy()[:n], chained[passes]), passes
        assert not np.array_equal(chained[passes], chained[passes - 1]), passes


def test_band_passes_on_one_thread_give_the_parallel_passes_values(monkeypatch):
    """A band smaller than interface.SERIAL_BAND_BELOW_CPU runs its passes on one
    thread on the CPU (and one of that many members or more in parallel), and the
    flat filter with its compensation gives the same curvature either way, bit for
    bit."""
    from fpm_taichi.flow import interface

    stepper, _ = _mode4_stepper()
    f, n, band = stepper.fields, stepper.n, stepper._band
    size = band.size[None]
    assert interface.serial_band(band) is True  # a small band at the default limit
    kappa = {}
    for limit, serial in ((size + 1, True), (size, False)):
        monkeypatch.setattr(interface, "SERIAL_BAND_BELOW_CPU", limit)
        assert interface.serial_band(band) is serial
        stepper._band_average(f.kappa_raw, f.kappa, 5, True, False, True, 3)
        kappa[serial] = f.kappa.to_numpy()[:n]
    assert np.array_equal(kappa[True], kappa[False])
    assert np.count_nonzero(kappa[True]) > 0


def test_a_band_pass_reads_the_band_neighbours_only_in_their_order():
    """band_weights lists, for each particle near the band, its fluid neighbours that
    have a normal, in the neighbour table's order, from the particle's first slot on
    (what a pass sums over), and nothing for the others."""
    from fpm_taichi.engine.state import FLUID

    stepper, _ = _mode4_stepper()
    f, n, nl = stepper.fields, stepper.n, stepper.neighbors
    stepper._band_average(f.kappa_raw, f.kappa, 1, True, False)  # sets the weights
    kind = stepper.state.kind.to_numpy()[:n]
    near = (f.near_band.to_numpy()[:n] == 1) & (kind == FLUID)
    band = (f.has_normal.to_numpy()[:n] == 1) & (kind == FLUID)
    start, count = nl.start.to_numpy(), f.band_count.to_numpy()[:n]
    index = stepper._band_index.field().to_numpy()
    weight = stepper._band_slots.field().to_numpy()
    for i, js in enumerate(nl.to_lists()):
        want = [j for j in js if band[j]] if near[i] else []
        assert list(index[start[i]:start[i] + count[i]]) == want, i
        assert np.all(weight[start[i]:start[i] + count[i]] >= 0.0)
    assert count[near].sum() > 0 and count[~near].sum() == 0


@pytest.mark.skipif(not cs.DEFAULT_SMOOTHING[2], reason="the default has no compensation")
def test_compensation_gives_back_what_the_raw_curvature_lost(clouds):
    """Mode 4 on the lattice at R/dx = 12 and 18 is below 1 raw and after the filter
    (0.7 and 0.5 at 12); the compensation multiplies it by about
    1 + s (1 - exp(-k^2 h^2 / (4 alpha))), s = 3 (Numerics.curvature_compensation):
    1.118 at 12, 1.053 at 18 (measured 1.116 and 1.050); s = 2 would give 1.078 and
    1.035."""
    _, mode4, _ = clouds
    num = Numerics()
    for row in mode4.values():
        y = (4 * row["h"] / cs.RADIUS) ** 2 / (4 * num.alpha)  # k h = 4 h / R
        gain = 1 + (num.colour_passes + 2) * (1 - math.exp(-y))
        compensated = row["kappa"][cs.DEFAULT_KEY]["mode_ratio"]
        alone = row["kappa"][cs.smoothing_key(UNCOMPENSATED)]["mode_ratio"]
        assert alone < compensated < 1.0
        assert compensated / alone == pytest.approx(gain, rel=0.01)  # measured 0.2 to 0.3 %


def test_table_and_figure_of_real_rows(clouds, tmp_path):
    circle, mode4, _ = clouds
    rows = [circle, *mode4.values()]
    text = cs.table(rows)
    assert text.count("\n") == len(rows) + 1
    assert f"{mode4[18]['kappa']['raw']['mode_ratio']:.3f}" in text
    path = cs.figure(rows, tmp_path / "curvature.png")
    assert path.stat().st_size > 10_000


@pytest.mark.slow
def test_full_study_converges(tmp_path):
    """The study of docs/validation.md through the command line: the raw curvature's
    mode ratio approaches 1 with resolution for every shape, each filter of the band
    average (with or without the compensation) does not keep more of a mode the more
    passes it makes, and the exit code says whether the target is met."""
    from fpm_taichi.cli.main import main

    path = tmp_path / "curvature.json"
    code = main(["validate", "curvature", "--resolutions", "12,25,50", "--quiet",
                 "--json", str(path)])
    record = json.loads(path.read_text())
    rows = record["rows"]
    assert code == (0 if record["targets_met"] else 1)
    assert record["targets_met"] == cs.targets_met(rows)
    for name in {r["shape"] for r in rows if r["mode"]}:
        series = sorted((r for r in rows if r["shape"] == name),
                        key=lambda r: r["resolution"])
        raw = [abs(r["kappa"]["raw"]["mode_ratio"] - 1) for r in series]
        assert raw[-1] < raw[0], name
        for r in series:
            for kind in {(name, compensated) for name, _, compensated in cs.SMOOTHINGS}:
                ratios = [r["kappa"][cs.smoothing_key(sm)]["mode_ratio"]
                          for sm in sorted(cs.SMOOTHINGS, key=lambda sm: sm[1])
                          if (sm[0], sm[2]) == kind]
                # the flat filter's passband is flat to third order: with more passes a
                # low mode may keep the same ratio to the table's three decimals (the
                # ellipse at R/dx = 25: 0.98869 and 0.98871 for 3 x 20 and 3 x 30)
                assert all(b < a + 1e-3 for a, b in zip(ratios, ratios[1:])), (name, ratios)
