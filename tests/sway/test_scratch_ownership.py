"""Every integrator owns its scratch: two integrators stepping the SAME model alternately follow
exactly the trajectories each follows alone (issue 11, "the model/state/solver split made true").

Two ways of alternating:

* step by step: A steps, B steps, A steps, ... on one shared model;
* inside each other's steps: A's wind, each time A samples it (mid-step, between A's force
  evaluations), first lets B take a step -- as a co-simulation or a second tree sharing the model
  in the same loop would. A model that kept the segment tangents of its last force evaluation in
  its own buffers (the scratch ``_work`` of commit 21639a4) handed A the tangents at B's state.

The comparison is bitwise: the same arithmetic on the same numbers in the same order.
"""

import numpy as np
import pytest

from sway.integrate import IntegratorImplicit, IntegratorSymplecticEuler, IntegratorVerlet
from sway.model import build_model
from sway.wind import Wind, WindGust
from tests.sway.frames import azimuth_frame

STEPS = 12
#: the methods compared: the explicit ones on their default (compiled, sway.kernels) path and on the
#: numpy path (the model's force functions with the integrator's workspace)
METHODS = {
    "symplectic-euler": (IntegratorSymplecticEuler, {}),
    "verlet": (IntegratorVerlet, {}),
    "symplectic-numpy": (IntegratorSymplecticEuler, {"kernel": "numpy"}),
    "verlet-numpy": (IntegratorVerlet, {"kernel": "numpy"}),
    "implicit": (IntegratorImplicit, {}),
}


@pytest.fixture(scope="module")
def model():
    """A 3-D branched tree (46 nodes) with torsion: the twist solve's scratch is shared too."""
    return build_model(azimuth_frame(5))


@pytest.fixture(scope="module")
def steps(model):
    """Each method's step: half the explicit stable step, 1 ms for the implicit one."""
    explicit = 0.5 * min(IntegratorSymplecticEuler(model).stable_step(), IntegratorVerlet(model).stable_step())
    return {name: (1e-3 if cls is IntegratorImplicit else explicit) for name, (cls, _) in METHODS.items()}


def start(model):
    """The rest shape with the free nodes swinging (0.5 m/s, seeded): every force term is at work."""
    state = model.rest_state()
    v = np.random.default_rng(3).uniform(-0.5, 0.5, state.velocity.shape)
    state.velocity[:] = np.where(model.node_fixed[:, None], 0.0, v)
    return state


def wind_a():
    return WindGust(speed=9.0, direction=(1.0, 0.3, 0.0), start=0.0)


def wind_b():
    return WindGust(speed=6.0, direction=(-0.2, 1.0, 0.1), start=0.0, ramp=0.01)


class Runner:
    """One integrator's run: its own states, stepped one step at a time, its positions recorded."""

    def __init__(self, name, model, wind, steps):
        self.dt = steps[name]
        cls, options = METHODS[name]
        self.integ = cls(model, **options)
        self.wind = wind
        self.a = start(model)
        self.b = self.a.copy()
        self.integ.reset(self.a)
        self.path = []

    def step(self, wind=None):
        self.integ.step(self.a, self.b, self.wind if wind is None else wind, self.dt)
        self.a, self.b = self.b, self.a
        self.path.append(np.concatenate([self.a.position, self.a.velocity]))


class HandOff(Wind):
    """A's wind: every sample first lets the other runner take one step (mid-way through A's step)."""

    def __init__(self, wind, other):
        self.wind, self.other = wind, other

    def velocity(self, time, position):
        self.other.step()
        return self.wind.velocity(time, position)

    def max_speed(self):
        return self.wind.max_speed()


def alone(name, model, wind, steps, count):
    r = Runner(name, model, wind, steps)
    for _ in range(count):
        r.step()
    return np.array(r.path)


PAIRS = [
    ("symplectic-euler", "verlet"),
    ("verlet", "symplectic-euler"),
    ("implicit", "symplectic-euler"),
    ("verlet", "implicit"),
    ("verlet", "verlet"),
    ("verlet-numpy", "symplectic-numpy"),
    ("verlet-numpy", "implicit"),
    ("symplectic-numpy", "verlet-numpy"),
]
IDS = [f"{a}+{b}" for a, b in PAIRS]


@pytest.mark.parametrize(("method_a", "method_b"), PAIRS, ids=IDS)
def test_alternating_steps_match_each_run_alone(model, steps, method_a, method_b):
    ra, rb = Runner(method_a, model, wind_a(), steps), Runner(method_b, model, wind_b(), steps)
    for _ in range(STEPS):
        ra.step()
        rb.step()
    np.testing.assert_array_equal(np.array(ra.path), alone(method_a, model, wind_a(), steps, STEPS))
    np.testing.assert_array_equal(np.array(rb.path), alone(method_b, model, wind_b(), steps, STEPS))


@pytest.mark.parametrize(("method_a", "method_b"), PAIRS, ids=IDS)
def test_steps_inside_each_others_steps_match_each_run_alone(model, steps, method_a, method_b):
    rb = Runner(method_b, model, wind_b(), steps)
    ra = Runner(method_a, model, wind_a(), steps)
    handoff = HandOff(wind_a(), rb)
    for _ in range(STEPS):
        ra.step(handoff)
    assert len(rb.path) >= STEPS  # B really stepped inside A's steps
    np.testing.assert_array_equal(np.array(ra.path), alone(method_a, model, wind_a(), steps, STEPS))
    np.testing.assert_array_equal(np.array(rb.path), alone(method_b, model, wind_b(), steps, len(rb.path)))


@pytest.mark.parametrize("torsion", [True, False], ids=["torsion", "no-torsion"])
def test_two_workspaces_interleaved_keep_their_own_links(model, torsion):
    """The model-level form of the same property: A's tangents stay A's while B evaluates."""
    if not torsion:
        model = build_model(azimuth_frame(5), torsion=False)
    rng = np.random.default_rng(11)
    xa = model.rest_position + 0.01 * rng.standard_normal(model.rest_position.shape)
    xb = model.rest_position + 0.01 * rng.standard_normal(model.rest_position.shape)
    v = 0.1 * rng.standard_normal(xa.shape)
    u = np.tile([7.0, 2.0, 0.0], (model.node_count, 1))
    wa, wb = model.new_workspace(), model.new_workspace()
    fa = model.internal_force(xa, work=wa)
    fb = model.internal_force(xb, work=wb)  # B evaluates between A's two calls
    ga = model.velocity_force(xa, v, u, reuse_links=True, work=wa)
    np.testing.assert_array_equal(fa, model.internal_force(xa))
    np.testing.assert_array_equal(fb, model.internal_force(xb))
    np.testing.assert_array_equal(ga, model.velocity_force(xa, v, u))
    with pytest.raises(ValueError, match="reuse_links"):
        model.velocity_force(xa, v, u, reuse_links=True)  # a fresh workspace holds no links


def test_the_model_holds_read_only_data_only(model):
    """Everything the model holds is read-only: its arrays and the index arrays derived from them."""
    for name, value in vars(model).items():
        if isinstance(value, np.ndarray):
            assert not value.flags.writeable, name
    for key, value in model._derived.items():
        if isinstance(value, np.ndarray):
            assert not value.flags.writeable, key
    before = {k: v.copy() for k, v in model._derived.items() if isinstance(v, np.ndarray)}
    model.internal_force(model.rest_position + 0.01)
    model.stiffness_matrix()
    for key, value in before.items():
        np.testing.assert_array_equal(value, model._derived[key], err_msg=key)
