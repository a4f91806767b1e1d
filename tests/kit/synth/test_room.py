"""Procedural rooms: objects on the floor, footprints disjoint, realistic placement."""

from __future__ import annotations

import numpy as np
import pytest

from tests.tolerances import NUMERIC
from vid2cad_fg.kit.synth.cads import CLASSES
from vid2cad_fg.kit.synth.room import (
    ALIGNED,
    STACKABLE,
    VARIANTS,
    Footprint,
    overlaps,
    place_objects,
)
from vid2cad_fg.kit.synth.simulate import STREAMS

SEEDS = range(8)


@pytest.fixture(scope="module")
def rooms(library):
    return [place_objects(np.random.default_rng(seed), library, 10) for seed in SEEDS]


def test_footprints_are_disjoint(rooms):
    for _, objects in rooms:
        floor = [o.footprint() for o in objects if o.support is None]
        for i in range(len(floor)):
            for j in range(i):
                assert not overlaps(floor[i], floor[j])


def test_objects_rest_on_the_floor_or_their_support(rooms):
    for room, objects in rooms:
        for o in objects:
            z = o.world_vertices()[:, 2].min()
            base = room.floor if o.support is None else objects[o.support].top()
            assert z == pytest.approx(base, abs=NUMERIC)
            assert np.allclose(o.R[:, 1], [0, 0, 1])       # upright: CAD +y is world +z


def test_objects_stay_inside_the_walls(rooms):
    for room, objects in rooms:
        for o in objects:
            assert room.contains(o.footprint().corners(), -1e-9).all()
            assert o.top() < room.origin[2] + room.size[2]


def test_rooms_are_ordinary_sizes(rooms):
    for room, _ in rooms:
        assert np.all(room.size[:2] >= 3.0) and np.all(room.size[:2] <= 8.0)
        assert 2.4 <= room.size[2] <= 3.1


def test_metric_sizes_are_realistic(rooms):
    heights = {}
    for _, objects in rooms:
        for o in objects:
            heights.setdefault(o.cls, []).append(2 * o.half_extent()[1])
    limits = {"chair": (0.5, 1.3), "table": (0.3, 1.0), "bed": (0.6, 1.4),
              "trashbin": (0.3, 0.8), "sofa": (0.65, 1.1)}
    for cls, (lo, hi) in limits.items():
        assert all(lo < h < hi for h in heights.get(cls, [])), cls


def test_wall_objects_have_their_back_to_a_wall(rooms):
    n = 0
    for room, objects in rooms:
        for o in (o for o in objects if o.wall):
            back = o.footprint().centre - o.front() * o.footprint().half[1]
            gap = np.min(np.abs(np.r_[back - room.origin[:2],
                                      room.origin[:2] + room.size[:2] - back]))
            assert gap < 0.08
            n += 1
    assert n >= 10


def test_displays_stand_inside_their_support(library):
    found = 0
    for seed in range(40):
        _room, objects = place_objects(np.random.default_rng(seed), library, 8)
        for o in objects:
            if o.support is not None:
                sup = objects[o.support]
                assert o.cls == "display" and sup.cls in ("table", "cabinet", "nightstand")
                assert sup.footprint().contains(o.footprint().corners(), 1e-6).all()
                found += 1
    assert found >= 3


def test_every_class_appears_over_a_few_seeds(library):
    seen = set()
    for seed in range(30):
        seen |= {o.cls for o in place_objects(np.random.default_rng(seed), library, 8)[1]}
    assert seen == set(CLASSES)


def test_given_cad_ids_are_used_in_turn(library):
    ids = ["synth/chair_plain", "synth/table_round"]
    _, objects = place_objects(np.random.default_rng(0), library, 5, ids)
    assert [o.cad_id for o in objects] == [ids[i % 2] for i in range(5)]


def test_many_objects_still_fit(library):
    _room, objects = place_objects(np.random.default_rng(3), library, 40)
    assert len(objects) == 40
    floor = [o.footprint() for o in objects if o.support is None]
    assert not any(overlaps(a, b) for i, a in enumerate(floor) for b in floor[:i])


def test_overlap_test():
    a = Footprint(np.zeros(2), np.array([1.0, 0.5]), 0.0)
    assert overlaps(a, Footprint(np.array([1.9, 0.0]), np.array([1.0, 0.5]), 0.0))
    assert not overlaps(a, Footprint(np.array([2.1, 0.0]), np.array([1.0, 0.5]), 0.0))
    assert not overlaps(a, Footprint(np.array([1.6, 1.1]), np.array([0.5, 0.5]), np.pi / 4))
    assert overlaps(a, Footprint(np.array([1.3, 0.9]), np.array([0.5, 0.5]), np.pi / 4))


def _off_grid(o) -> float:
    yaw = np.degrees(np.arctan2(o.R[1, 0], o.R[0, 0])) % 90.0
    return float(min(yaw, 90.0 - yaw))


def _assert_physical(room, objects) -> None:
    """Floor footprints disjoint, every object on the floor or inside its support's top."""
    floor = [o.footprint() for o in objects if o.support is None]
    assert not any(overlaps(floor[i], floor[j]) for i in range(len(floor)) for j in range(i))
    for o in objects:
        base = room.floor if o.support is None else objects[o.support].top()
        assert o.world_vertices()[:, 2].min() == pytest.approx(base, abs=NUMERIC)
        assert room.contains(o.footprint().corners(), -1e-9).all()
        if o.support is not None:
            assert objects[o.support].footprint().contains(o.footprint().corners(),
                                                           1e-6).all()


@pytest.mark.parametrize("seed", [94, 9825])
def test_unaligned_room_with_no_support_for_a_turned_display_still_places(library, seed):
    """These seeds' draws put a display or bin on furniture where no support has room for it
    at its yaw in all twelve growths (the bench's room for seed 9825 raised "could not place 8
    objects"); the last attempt stands it on the floor instead."""
    rng = np.random.default_rng([seed, STREAMS["layout"]])
    room, objects = place_objects(rng, library, 8, variant=VARIANTS["unaligned"])
    assert len(objects) == 8
    _assert_physical(room, objects)


def test_unaligned_variant_breaks_the_priors_and_stays_physical(library):
    """Wall-class furniture free at any yaw, displays and bins on furniture at any yaw; still
    upright, disjoint, on their supports and inside them."""
    free = stacked = 0
    for seed in range(12):
        room, objects = place_objects(np.random.default_rng(seed), library, 10,
                                      variant=VARIANTS["unaligned"])
        _assert_physical(room, objects)
        for o in objects:
            if o.support is not None:
                stacked += o.cls in STACKABLE and _off_grid(o) > 10.0
            elif o.cls in ALIGNED and not o.wall:
                free += _off_grid(o) > 10.0
    assert free >= 5 and stacked >= 3


def test_standard_variant_is_the_default_room(library):
    a = place_objects(np.random.default_rng(5), library, 10)[1]
    b = place_objects(np.random.default_rng(5), library, 10, variant=VARIANTS["standard"])[1]
    assert [o.cad_id for o in a] == [o.cad_id for o in b]
    assert all(np.array_equal(x.t, y.t) and np.array_equal(x.R, y.R) for x, y in zip(a, b))
