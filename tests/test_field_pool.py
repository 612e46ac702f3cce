"""Fields handed on from owners that are gone (:mod:`fpm_taichi.engine.field_pool`)."""

import gc

import numpy as np
import taichi as ti

from fpm_taichi.engine import field_pool
from fpm_taichi.engine.field_pool import allocate, owned_by
from fpm_taichi.flow.projection import Stepper
from fpm_taichi.flow.scene import Numerics, Phase, Scene
from fpm_taichi.flow.shapes import Circle

VEC2 = ti.types.vector(2, float)


class Owner:
    """Stands for a Stepper: holds what it allocated."""

    def __init__(self, n=37):
        with owned_by(self):
            self.a = allocate(float, n)
            self.b = allocate(VEC2, n)
            self.c = allocate(float, n)
            self.flag = allocate(ti.i32, ())


def test_fields_outside_an_owner_are_never_handed_on():
    gc.collect()  # the owners of the tests before, dead in reference cycles, give back
    before = field_pool.free_fields()
    assert field_pool.current_owner() is None
    plain = allocate(float, 41)
    del plain
    gc.collect()
    assert field_pool.free_fields() == before


def test_a_dead_owners_fields_come_back_zeroed_in_the_same_roles():
    first = Owner()
    first.a.fill(1.5)
    first.b.fill(2.5)
    first.c.fill(-3.0)
    first.flag[None] = 7
    ids = [id(f) for f in (first.a, first.b, first.c, first.flag)]
    alive = Owner()  # a live owner keeps its fields
    del first
    second = Owner()
    assert [id(f) for f in (second.a, second.b, second.c, second.flag)] == ids
    assert not {id(f) for f in (alive.a, alive.b, alive.c)} & set(ids)
    for f in (second.a, second.b, second.c):
        assert not f.to_numpy().any()
    assert second.flag[None] == 0
    other_shape = Owner(n=38)  # another shape is a new field
    assert id(other_shape.a) not in ids


def _drop():
    """The drop of tests/test_flow.py, at its capacity: this module compiles the
    kernels that module's steppers then take."""
    return Scene(name="t", domain=(0, 0, 1, 1), dx=1 / 24, t_end=1.0, sigma=1.0,
                 phases=(Phase("a", 1.0, 0.1),
                         Phase("b", 2.0, 0.2, region=Circle(0.5, 0.5, 0.25))),
                 velocity=lambda x, y: (0.1 * np.sin(np.pi * y), 0.05 * np.cos(np.pi * x)),
                 numerics=Numerics(manage_every=0))


def _run(steps=4):
    st = Stepper(_drop(), capacity=4096)
    for _ in range(steps):
        st.step()
    n = st.state.n
    return st, {k: getattr(st.state, k).to_numpy()[:n] for k in ("x", "v", "p")}


def test_a_stepper_on_handed_on_fields_runs_bitwise_like_the_first():
    first, a = _run()
    positions = id(first.state.x)
    del first
    second, b = _run()
    assert id(second.state.x) == positions  # the first stepper's fields, reused
    for key in a:
        assert np.array_equal(a[key], b[key]), key

