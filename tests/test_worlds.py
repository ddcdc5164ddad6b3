"""World descriptions: validation errors, layout geometry, the shipped and generated worlds."""

from __future__ import annotations

import copy
import math

import numpy as np
import pytest

from shoslif_sim.vocabulary import LZ, RZ, STATE_NAMES, A, L, S
from shoslif_sim.worlds import SHIPPED, WorldSpecError, load_layout, load_world
from shoslif_sim.worlds.layout import layout
from shoslif_sim.worlds.spec import load_world_file, parse_world
from tests.conftest import TINY_WORLD, write_world


def _err(tmp_path, data) -> WorldSpecError:
    path = write_world(tmp_path, data)
    with pytest.raises(WorldSpecError) as exc:
        layout(load_world_file(path), str(path))
    return exc.value


def _tiny():
    return copy.deepcopy(TINY_WORLD)


# ------------------------------------------------------------------ malformed descriptions
def test_unknown_junction_type_names_file_field_and_choices(tmp_path):
    d = _tiny()
    d["route"]["segments"][1]["junction"]["type"] = "Q"
    e = _err(tmp_path, d)
    assert str(e).startswith(str(tmp_path / "w.yaml"))
    assert e.field == "route.segments[1].junction.type"
    assert "'S'" in str(e) and "'RZ'" in str(e) and "'Q'" in str(e)
    assert e.line is not None and e.line > 1


def test_negative_width_is_refused(tmp_path):
    d = _tiny()
    d["route"]["segments"][0]["corridor"]["width_m"] = -2.0
    e = _err(tmp_path, d)
    assert e.field == "route.segments[0].corridor.width_m"
    assert "greater than 0" in str(e)


def test_route_that_does_not_close_is_refused(tmp_path):
    d = _tiny()
    d["route"]["closed"] = True
    e = _err(tmp_path, d)
    assert e.field == "route.segments"
    assert "must end where it starts" in str(e)


def test_missing_texture_file_is_refused(tmp_path):
    d = _tiny()
    d["appearance"] = {"wall": {"style": "file", "file": "no_such_texture.png"}}
    e = _err(tmp_path, d)
    assert e.field == "appearance.wall.file"
    assert "texture file not found" in str(e) and "no_such_texture.png" in str(e)


def test_unknown_key_gets_a_suggestion(tmp_path):
    d = _tiny()
    d["route"]["segments"][0]["corridor"]["lenght_m"] = 3.0
    e = _err(tmp_path, d)
    assert "unknown key 'lenght_m'" in str(e) and "did you mean 'length_m'" in str(e)


def test_t_junction_without_turn_and_overlap_and_bad_segment(tmp_path):
    d = _tiny()
    d["route"]["segments"][1]["junction"] = {"type": "T"}
    assert "needs 'turn'" in str(_err(tmp_path, d))
    d = _tiny()
    d["route"]["segments"] += [
        {"junction": {"type": "L"}},
        {"corridor": {"length_m": 6.0}},
        {"junction": {"type": "L"}},
        {"corridor": {"length_m": 12.0}},
    ]
    e = _err(tmp_path, d)
    assert "overlaps" in str(e)
    d = _tiny()
    d["route"]["segments"][0] = {"hallway": {"length_m": 3}}
    assert "exactly one key, 'corridor' or 'junction'" in str(_err(tmp_path, d))


def test_yaml_syntax_error_and_unknown_world(tmp_path):
    bad = tmp_path / "bad.yaml"
    bad.write_text("route: [unclosed\n")
    with pytest.raises(WorldSpecError) as exc:
        load_world_file(bad)
    assert "not valid YAML" in str(exc.value) and exc.value.line is not None
    with pytest.raises(WorldSpecError, match="unknown world"):
        load_world("eb4_nowhere")


def test_narrow_corridor_is_refused(tmp_path):
    d = _tiny()
    d["route"]["segments"][0]["corridor"]["width_m"] = 1.0
    assert "the robot needs" in str(_err(tmp_path, d))


# ------------------------------------------------------------------ the shipped worlds
def test_eb3_loop_matches_the_thesis_test_loop():
    lay = load_layout("eb3_loop")
    assert lay.closed and 400 <= lay.length_m <= 500
    corners = [z for z in lay.zones if z.turns]
    assert [z.type for z in corners] == ["T", "L", "LZ", "RZ", "T", "T"]
    assert [z.corner for z in corners] == [1, 2, 3, 4, 5, 6]
    assert corners[3].type == "RZ"
    widths = {
        round(c.rect.y1 - c.rect.y0 if c.axis % 2 == 0 else c.rect.x1 - c.rect.x0, 2)
        for c in lay.cells
        if c.kind == "corridor"
    }
    assert len(widths) >= 4
    x0, y0, x1, y1 = lay.bounds
    assert 100 < x1 - x0 < 160 and 80 < y1 - y0 < 130


def test_eb2_corner_has_an_untrained_corridor():
    lay = load_layout("eb2_corner")
    assert not lay.closed
    assert [z.type for z in lay.zones] == ["L", "L"]
    assert lay.train_at(5.0) and lay.train_at(lay.zones[0].s_exit + 5.0)
    assert not lay.train_at(lay.length_m - 5.0)
    assert not lay.zones[1].train


def test_square_road_is_a_road_world():
    lay = load_layout("square_road")
    assert lay.spec.surface == "road" and lay.closed and len(lay.zones) == 4


@pytest.mark.parametrize("name", SHIPPED + ("random:3",))
def test_walls_bound_the_floor(name):
    """Just inside every wall is floor, just outside is not (an independent boundary check)."""
    lay = load_layout(name)
    for w in lay.walls:
        if w.z0_m > 0:
            continue
        mx, my = (w.p0[0] + w.p1[0]) / 2, (w.p0[1] + w.p1[1]) / 2
        nx, ny = w.normal
        assert lay.on_floor(mx + 0.01 * nx, my + 0.01 * ny)
        assert not lay.on_floor(mx - 0.01 * nx, my - 0.01 * ny)
        # the winding is counter-clockwise seen from the inside: normal = left of p0 -> p1
        dx, dy = w.p1[0] - w.p0[0], w.p1[1] - w.p0[1]
        assert dx * ny - dy * nx < 0


@pytest.mark.parametrize("name", SHIPPED)
def test_centre_line_is_smooth_and_projects_back(name):
    c = load_layout(name).centre
    steps = np.diff(c.xy, axis=0)
    gaps = np.hypot(steps[:, 0], steps[:, 1])
    assert np.allclose(gaps, c.ds_m, atol=1e-6)  # continuous, arc-length sampled
    rng = np.random.default_rng(0)
    for s in rng.uniform(0, c.length_m, 50):
        x, y, yaw = c.at(s)
        proj = c.project(x + 1e-3, y, s_hint=s)
        assert abs(proj.s_m - s) < 2e-3 or abs(abs(proj.s_m - s) - c.length_m) < 2e-3
        # tangent = derivative of position
        x2, y2, _ = c.at(s + 1e-4)
        assert (
            abs(math.atan2(y2 - y, x2 - x) - yaw) < 1e-2
            or abs(abs(math.atan2(y2 - y, x2 - x) - yaw) - 2 * math.pi) < 1e-2
        )


def test_state_zones_run_s_a_turn_s():
    lay = load_layout("eb3_loop")
    seq = []
    for s in np.arange(0, lay.length_m, 0.05):
        st = lay.state_at(s)
        if not seq or seq[-1] != st:
            seq.append(st)
    names = [STATE_NAMES[s] for s in seq]
    assert names == "S A L S A L S A LZ S A RZ S A L S A L S".split()
    z = lay.zones[2]
    assert lay.state_at(z.s_enter - 0.1) == A and lay.state_at(z.s_enter + 0.1) == LZ
    assert lay.state_at(lay.zones[3].s_exit) == RZ and lay.state_at(lay.zones[3].s_clear) == S
    assert lay.state_at(lay.zones[0].s_enter + 0.1) == L


def test_random_worlds_are_valid_and_reproducible():
    for seed in range(20):
        a = load_world(f"random:{seed}")
        b = load_world(f"random:{seed}")
        assert a.to_dict() == b.to_dict()
        lay = layout(a, a.name)
        assert lay.closed and lay.length_m > 50
        types = {z.type for z in lay.zones}
        assert types <= {"S", "L", "R", "LZ", "RZ", "T", "X"}
    kinds = set()
    for seed in range(20):
        kinds |= {z.type for z in load_layout(f"random:{seed}").zones}
    assert {"L", "R", "LZ", "RZ", "T", "X"} <= kinds
    assert load_world("random:1").to_dict() != load_world("random:2").to_dict()


def test_parse_world_accepts_a_dict():
    spec = parse_world(TINY_WORLD, "dict")
    lay = layout(spec, "dict")
    assert abs(lay.length_m - (8 + 6 + 2.4 / 2 * 2 - 2 * 1.2 + math.pi / 2 * 1.2)) < 1e-6


# ------------------------------------------------------------------ every valid world builds
def _route(draw):
    """Segments of an open route: corridors (some very short) joined by junctions of every
    type, with their parameters."""
    from hypothesis import strategies as st

    widths, lengths = st.floats(1.6, 3.6), st.floats(0.3, 14.0)
    segs = []
    for _ in range(draw(st.integers(1, 4))):
        segs.append({"corridor": {"length_m": draw(lengths), "width_m": draw(widths)}})
        kind = draw(st.sampled_from(["S", "L", "R", "LZ", "RZ", "T", "X"]))
        j: dict = {"type": kind}
        if kind == "T":
            j["turn"] = draw(st.sampled_from(["L", "R", "S"]))
            j["branch"] = draw(st.sampled_from([b for b in "LRS" if b != j["turn"]]))
        if kind in ("T", "X"):
            j["branch_length_m"] = draw(st.floats(0.5, 8.0))
            j["branch_width_m"] = draw(widths)
        if kind in ("LZ", "RZ"):
            j["offset_m"] = draw(st.floats(0.5, 8.0))
        segs.append({"junction": j})
    segs.append({"corridor": {"length_m": draw(lengths), "width_m": draw(widths)}})
    return segs


def test_every_world_that_validates_also_builds():
    """Hypothesis draws valid world specs (junction types, widths, short corridors, wall
    heights, feature densities, seeds) and every one that lays out is built in PyBullet,
    its textures painted: a feature that cannot fit on a wall panel is left out, never a
    crash."""
    import pybullet as p
    from hypothesis import HealthCheck, assume, given, settings
    from hypothesis import strategies as st

    from shoslif_sim.worlds import WorldSpecError, layout, parse_world
    from shoslif_sim.worlds.builder import build

    density = st.floats(0.0, 5.0)

    @settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow])
    @given(st.data())
    def check(data):
        draw = data.draw
        spec = {
            "schema": "shoslif-sim/world-1",
            "name": "drawn",
            "seed": draw(st.integers(0, 2**31 - 1)),
            "defaults": {"wall_height_m": draw(st.floats(1.0, 3.5))},
            "appearance": {
                "wall": {
                    "style": draw(st.sampled_from(["painted", "panels", "brick"])),
                    "doors_per_10m": draw(density),
                    "posters_per_10m": draw(density),
                    "notice_boards_per_10m": draw(density),
                    "baseboard_m": draw(st.floats(0.0, 0.5)),
                }
            },
            "route": {"closed": False, "segments": _route(draw)},
        }
        try:
            lay = layout(parse_world(spec, "drawn"), "drawn")
        except WorldSpecError:
            assume(False)  # not a valid world: nothing to build
        cid = p.connect(p.DIRECT)
        try:
            world = build(lay, cid)
            assert world.wall_bodies and p.getNumBodies(physicsClientId=cid) > 2
        finally:
            p.disconnect(physicsClientId=cid)

    check()


@pytest.mark.parametrize("value", [float("inf"), float("nan")])
def test_a_non_finite_length_is_refused_by_name(tmp_path, value):
    data = _tiny()
    data["route"]["segments"][0]["corridor"]["length_m"] = value
    err = _err(tmp_path, data)
    assert "length_m" in str(err) and "finite" in str(err) and "\n" not in str(err)


def test_did_you_mean_suggests_only_keys_of_that_level(tmp_path):
    data = _tiny()
    data["route"]["segments"][0]["corridor"]["colour"] = "red"  # no colour on a corridor
    assert "did you mean" not in str(_err(tmp_path, data))
    data = _tiny()
    data["appearance"] = {"wall": {"colour": [0.5, 0.5, 0.5]}}
    assert "did you mean 'color'" in str(_err(tmp_path, data))
    data = _tiny()
    data["route"]["segmnts"] = data["route"].pop("segments")
    assert "did you mean 'segments'" in str(_err(tmp_path, data))


@pytest.mark.parametrize("key", ["\n", "a\nb", "x" * 5000, "é:é"])
def test_an_unknown_key_of_any_text_is_named_on_one_short_line(tmp_path, key):
    """The long fuzz run's find: a key "\n" put a line break into the field's name."""
    data = _tiny()
    data["appearance"] = {key: 0}
    msg = str(_err(tmp_path, data))
    assert "unknown key" in msg and "\n" not in msg and len(msg) < 400 + len(str(tmp_path))


def test_hostile_yaml_is_refused_quickly_in_one_short_line(tmp_path):
    """An alias bomb (billion laughs) as the world's name, a recursive alias, a device that
    never ends and a non-UTF-8 byte: each a one-line refusal naming the file."""
    import time

    lol = ['a0: &a0 ["lol", "lol", "lol", "lol", "lol", "lol", "lol", "lol", "lol"]']
    lol += [f"a{i}: &a{i} [{', '.join([f'*a{i - 1}'] * 9)}]" for i in range(1, 9)]
    cases = {
        "bomb.yaml": ("\n".join(lol) + "\nname: *a8\n", "expand to more than"),
        "loop.yaml": ("name: &x [*x]\n", "refers to itself"),
        "latin1.yaml": ("name: caf\xe9\n".encode("latin-1"), "not UTF-8"),
    }
    for name, (text, says) in cases.items():
        path = tmp_path / name
        path.write_bytes(text if isinstance(text, bytes) else text.encode())
        t0 = time.perf_counter()
        with pytest.raises(WorldSpecError, match=says) as e:
            load_world(path)
        assert time.perf_counter() - t0 < 5
        msg = str(e.value)
        assert msg.startswith(str(path)) and "\n" not in msg and len(msg) < 300 + len(str(path))
    with pytest.raises(WorldSpecError, match="larger than"):
        load_world("/dev/zero")


@pytest.mark.parametrize(
    "change, says",
    [
        (lambda d: d["route"]["segments"][0]["corridor"].update(length_m=1e6), "length_m"),
        (lambda d: d["route"]["segments"][0]["corridor"].update(width_m=300), "width_m"),
        (lambda d: d["route"]["segments"].extend(
            [{"corridor": {"length_m": 400.0}}, {"junction": {"type": "L"}}] * 8), "at most 3000"),
        (lambda d: d["route"]["segments"].extend([{"junction": {"type": "S"}}] * 600), "segments"),
        (lambda d: d.update(name="n" * 10_000), "name"),
    ],
)  # fmt: skip
def test_sizes_are_bounded_before_the_layout_is_built(tmp_path, change, says):
    data = _tiny()
    change(data)
    err = str(_err(tmp_path, data))
    assert says in err and "\n" not in err and len(err) < 600


def test_a_corrupt_texture_cache_is_rebuilt_and_an_unwritable_one_avoided(tmp_path, monkeypatch):
    from shoslif_sim.worlds.textures import atlas_files

    monkeypatch.setenv("SHOSLIF_SIM_CACHE", str(tmp_path / "cache"))
    lay = load_layout(write_world(tmp_path, _tiny()))
    first = atlas_files(lay)
    walls = first["walls"][1]
    good = walls.read_bytes()
    for name, cut in (("uvs.npz", 0.5), ("walls.png", 0.3)):
        f = walls.parent / name
        f.write_bytes(f.read_bytes()[: int(f.stat().st_size * cut)])
        with pytest.warns(UserWarning, match=f"corrupt.*{name}"):
            again = atlas_files(lay)
        assert walls.read_bytes() == good  # rebuilt, the same
        assert all(np.array_equal(again[k][2], first[k][2]) for k in first)
    blocker = tmp_path / "a-file"
    blocker.write_text("")
    monkeypatch.setenv("SHOSLIF_SIM_CACHE", str(blocker / "cache"))  # cannot be made
    with pytest.warns(UserWarning, match="not writable"):
        elsewhere = atlas_files(lay)
    assert elsewhere["walls"][1].read_bytes() == good


@pytest.mark.parametrize("name", ["eb3_loop", "eb2_corner", "random:98"])
def test_states_near_are_the_states_the_route_has_within_the_margin(name):
    """Against the states sampled every 1.5 mm over the window (across a loop's seam too)."""
    lay = load_layout(name)
    rng = np.random.default_rng(0)
    for s, m in zip(rng.uniform(-3, lay.length_m + 3, 200), rng.uniform(0, 3, 200)):
        want = {lay.state_at(x) for x in np.linspace(s - m, s + m, 4001)}
        assert lay.states_near(s, m) == want, (s, m)
    assert all(lay.states_near(s, 0.0) == {lay.state_at(s)} for s in (0.0, 5.0, 11.3))
    z = next(z for z in lay.zones if z.turns)  # just before A: S and A; in the middle: A
    assert lay.states_near(z.s_approach - 0.2, 0.5) == {S, A}
    assert lay.states_near((z.s_approach + z.s_enter) / 2, 0.01) == {A}
