"""Level of detail from the camera: every class's bound holds when its trees are re-simulated at full detail.

A small scene of saplings (43 nodes, 1.8 m) in a line away from the camera, a 1 s bake at 24 frames/s.
Trees of every class are baked as their level of detail says and again at full detail (the species'
reference configuration), under the scene's wind where each stands; both motions go through the
camera, and the largest pixel difference must be under the tolerance.
"""

import dataclasses
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest

from growth.nodes import NodePlacement
from treesway.config import BakeSettings, WindSettings
from treesway.forest.camera import Camera
from treesway.forest.lod import LOD_KINDS, TreeLod, plan_lod
from treesway.forest.wind import scene_wind, tree_wind
from treesway.lod import point_displacement
from treesway.pipeline import grow_tree_report, simulate_settings, tree_material

SAPLING = str(Path(__file__).resolve().parents[2] / "samples" / "sapling.rules")
DURATION = 1.0
FRAME_RATE = 24.0
TOLERANCE = 0.5
WIND = WindSettings(kind="turbulent", options={"mean_speed": 7.0, "seed": 3})
TRIALS = dict(trial_duration=DURATION, segment_lengths=(0.8, 0.4), reference_segment_length=0.2,
              reference_dt=1 / 48, rate_factors=(2,), size_samples=1)


@dataclass
class Placement:
    """A tree of the scene (the shape of treesway.forest.placement.TreePlacement)."""

    index: int
    species: str
    growth_seed: int
    position: np.ndarray
    yaw: float
    source: str = SAPLING


def _scene():
    camera = Camera((0.0, -5.0, 1.5), (0.0, 100.0, 1.0), math.radians(40.0), 960, 540)
    dists = [3, 12, 25, 40, 70, 110, 160, 230, 300, 340, 380, 420, 460]
    trees = [Placement(i, "sapling", 7, np.array([(-1.0) ** i, d, 0.0]), 0.4 * i) for i, d in enumerate(dists)]
    trees.append(Placement(len(trees), "sapling", 7, np.array([0.0, -30.0, 0.0]), 0.0))  # behind the camera
    return camera, trees


@pytest.fixture(scope="module")
def planned():
    camera, trees = _scene()
    species = {}
    lods = plan_lod(trees, camera, tolerance_px=TOLERANCE, duration=DURATION, frame_rate=FRAME_RATE, wind=WIND,
                    prototype_count=2, seed=5, species=species, **TRIALS)
    return camera, trees, lods, species["sapling"]


def _bake(tree, overrides, *, duration=DURATION, yaw=None):
    """What the forest bake does for one tree: its settings under the overrides, grown and simulated in its wind.

    Returns (skeleton, frame times, skeleton-point displacement (F, P, 3)).
    """
    s = BakeSettings(tree=tree.source, seed=tree.growth_seed, duration=duration, frame_rate=FRAME_RATE, wind=WIND,
                     preview=None)
    ov = dict(overrides)
    placement = ov.pop("placement", None)
    s = dataclasses.replace(s, **ov)
    if placement is not None:
        s = dataclasses.replace(s, placement=NodePlacement(**placement))
    grow = grow_tree_report(s.tree, placement=s.placement, steps=s.steps, seed=s.seed)
    s = dataclasses.replace(s, material=tree_material(grow.material, s.material))
    wind = tree_wind(scene_wind(WIND), tree.position, yaw=tree.yaw if yaw is None else yaw)
    motion = simulate_settings(grow.tree, dataclasses.replace(s, wind=wind))
    assert motion.ok, motion.message
    return grow.tree.skeleton, np.asarray(motion.frame_time), point_displacement(grow.tree, motion.frame_position)


def _at_scene_frames(t, disp):
    """Linear interpolation to the scene's frames (what a viewer shows between a layer's samples)."""
    ts = np.arange(int(round(DURATION * FRAME_RATE)) + 1) / FRAME_RATE
    out = np.empty((ts.size,) + disp.shape[1:])
    for p in range(disp.shape[1]):
        for c in range(3):
            out[:, p, c] = np.interp(ts, t, disp[:, p, c])
    return out


def _pixels(camera, tree, skeleton, disp):
    """Pixel positions (F, P, 2) of the skeleton points of ``tree`` under displacement ``disp`` (F, P, 3)."""
    c, s = math.cos(tree.yaw), math.sin(tree.yaw)
    r = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    world = (skeleton.point_position[None] + disp) @ r.T + np.asarray(tree.position)
    return camera.project(world.reshape(-1, 3)).reshape(disp.shape[0], disp.shape[1], 2)


def _motion_px(camera, tree, skeleton, disp):
    """Screen motion of each point from its rest pixel, (F, P, 2)."""
    return _pixels(camera, tree, skeleton, disp) - _pixels(camera, tree, skeleton, np.zeros_like(disp[:1]))


def test_every_class_meets_its_bound_at_full_detail(planned):
    camera, trees, lods, sp = planned
    kinds = [lod.kind for lod in lods]
    assert set(kinds) == set(LOD_KINDS), kinds  # the scene is laid out to use every class
    # recorded bounds: under the tolerance, classes ordered by distance (full, modal, static, prototype)
    assert all(0.0 <= lod.predicted_error_px <= TOLERANCE for lod in lods)
    rank = {"full": 0, "modal": 1, "static": 2, "prototype": 3}
    seen = [rank[lod.kind] for lod in sorted(lods[:-1], key=lambda x: x.distance)]
    assert seen == sorted(seen)
    assert lods[-1].kind == "static" and "out of view" in lods[-1].reason
    assert any(lod.settings_overrides.get("frame_rate", FRAME_RATE) < FRAME_RATE for lod in lods if lod.kind == "modal")

    full_options = sp.options[-1].settings_overrides  # the reference configuration: full detail
    sample = {k: [i for i, lod in enumerate(lods[:-1]) if lod.kind == k][:2] for k in LOD_KINDS}
    sample["full"] = sample["full"][:1]
    worst = {}
    for kind, chosen in sample.items():
        for i in chosen:
            tree, lod = trees[i], lods[i]
            sk, t_full, d_full = _bake(tree, full_options)
            own = _motion_px(camera, tree, sk, d_full)
            assert np.abs(own).max() > 0.02  # there is motion to see on screen
            if kind == "static":
                shown = np.zeros_like(own)
            elif kind == "prototype":
                members = [j for j, other in enumerate(lods) if other.kind == "prototype"
                           and other.prototype == lod.prototype]
                source = trees[min(members, key=lambda j: trees[j].index)]
                longest = max(lods[j].time_offset for j in members)
                psk, t_p, d_p = _bake(source, lod.settings_overrides, duration=DURATION + longest, yaw=0.0)
                k = int(round(lod.time_offset * FRAME_RATE))
                d_shown = d_p[k:k + own.shape[0]]
                d_shown = np.concatenate([d_shown, np.repeat(d_shown[-1:], own.shape[0] - d_shown.shape[0], 0)])
                # the prototype's points nearest to the tree's own at rest carry what is shown there
                near = np.argmin(np.linalg.norm(sk.point_position[:, None] - psk.point_position[None], axis=2), axis=1)
                shown = _motion_px(camera, tree, psk, d_shown)[:, near]
            else:
                sk2, t_l, d_l = _bake(tree, lod.settings_overrides)
                assert sk2.point_count == sk.point_count
                shown = _motion_px(camera, tree, sk, _at_scene_frames(t_l, d_l))
            diff = float(np.linalg.norm(shown - own, axis=2).max())
            worst[(kind, i)] = (diff, lod.predicted_error_px)
            assert diff <= TOLERANCE, (kind, i, diff, lod)
            if kind != "full":
                assert diff <= lod.predicted_error_px, (kind, i, diff, lod)
    assert all(len(v) for v in sample.values())


def test_plan_records_and_checks(planned):
    camera, trees, lods, sp = planned
    d = lods[0].to_dict()
    assert set(d) >= {"kind", "settingsOverrides", "prototype", "timeOffset", "predictedErrorPx", "distance"}
    protos = [lod for lod in lods if lod.kind == "prototype"]
    assert len({round(p.time_offset * FRAME_RATE) for p in protos}) > 1  # instances do not sway in lockstep
    assert all(p.time_offset >= 0 and abs(p.time_offset * FRAME_RATE - round(p.time_offset * FRAME_RATE)) < 1e-9
               for p in protos)
    # the same seed plans the same forest, from the trials already run
    again = plan_lod(trees, camera, tolerance_px=TOLERANCE, duration=DURATION, frame_rate=FRAME_RATE, wind=WIND,
                     prototype_count=2, seed=5, species={"sapling": sp}, **TRIALS)
    assert [x.to_dict() for x in again] == [x.to_dict() for x in lods]
    # a looser tolerance never needs more detail
    loose = plan_lod(trees, camera, tolerance_px=4 * TOLERANCE, duration=DURATION, frame_rate=FRAME_RATE,
                     wind=WIND, prototype_count=2, seed=5, species={"sapling": sp}, **TRIALS)
    order = {"prototype": 0, "static": 1, "modal": 2, "full": 3}
    assert sum(order[x.kind] for x in loose) < sum(order[x.kind] for x in lods)
    with pytest.raises(ValueError, match="tolerance_px"):
        plan_lod(trees, camera, tolerance_px=0.0, duration=DURATION, frame_rate=FRAME_RATE, species={"sapling": sp})
    assert isinstance(lods[0], TreeLod) and plan_lod([], camera, duration=1.0, frame_rate=24.0) == []


def test_the_plan_does_not_follow_the_timer(planned, monkeypatch):
    """Measured timings vary run to run; the plan (so the stage and the layers' hashes) must not."""
    import time as _time

    import treesway.forest.lod as forest_lod
    import treesway.lod as single_lod

    camera, trees, lods, _ = planned
    rng = np.random.default_rng(0)
    clock = [0.0]

    def noisy():
        clock[0] += float(rng.exponential(5.0))  # every timed stretch takes a random time
        return clock[0]

    fake = type("T", (), {"perf_counter": staticmethod(noisy), "process_time": staticmethod(_time.process_time)})
    monkeypatch.setattr(single_lod, "time", fake)
    monkeypatch.setattr(forest_lod, "time", fake)
    monkeypatch.setattr(forest_lod, "_TRIALS_MEMO", {})
    again = plan_lod(trees, camera, tolerance_px=TOLERANCE, duration=DURATION, frame_rate=FRAME_RATE, wind=WIND,
                     prototype_count=2, seed=5, **TRIALS)
    assert [x.to_dict() for x in again] == [x.to_dict() for x in lods]
