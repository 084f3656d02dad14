"""God-object haptic rendering against a real PyBullet twin."""

from __future__ import annotations

import math

import pytest

from operator_daemon.devices import DeviceState
from operator_daemon.frames import Vec3, quat_from_axis_angle
from operator_daemon.rendering import NullForceSource, RenderingConfig, TwinRenderer
from operator_daemon.twin import Twin
from shared.wire.messages import ObjectAdded, Primitive
from tests.twin_fakes import IMP, ball, board

MS = 1_000_000
K = 1000.0
SURFACE_Z = 0.055  # top of the board (centre z 0.05, half thickness 5 mm)


@pytest.fixture
def twin():
    t = Twin()
    t.apply(board())
    t.apply(ball())
    yield t
    t.close()


def _state(pos: Vec3, vel: Vec3 = (0.0, 0.0, 0.0), t_ns: int = 0) -> DeviceState:
    return DeviceState(pos, (0.0, 0.0, 0.0, 1.0), vel, 0, True, t_ns)


def _renderer(twin: Twin, **kw: object) -> TwinRenderer:
    return TwinRenderer(twin, RenderingConfig(stiffness_n_m=K, **kw), device_max_force_n=50.0)  # type: ignore[arg-type]


@pytest.mark.parametrize("speed", [0.05, 0.2, 0.5])
def test_pressing_into_a_box_no_pop_through_and_force_is_k_depth(twin: Twin, speed: float) -> None:
    r = _renderer(twin, damping_n_s_m=2.0)
    z0, z_end = SURFACE_Z + 0.005, SURFACE_Z - 0.02  # press right through the 10 mm board
    n = int((z0 - z_end) / speed * 1000)
    worst_pen = 0.0
    for k in range(n + 200):
        z = max(z_end, z0 - speed * k / 1000)
        v = -speed if z > z_end else 0.0
        res = r.render(_state((0.40, 0.02, z), (0.0, 0.0, v)), k * MS)
        worst_pen = max(worst_pen, SURFACE_Z - res.proxy_m[2])
        if z < SURFACE_Z:
            depth = SURFACE_Z - z
            assert res.contact is not None and res.contact.object_id == 1
            assert res.force_n[2] == pytest.approx(K * depth, abs=2.0 * abs(v) + 0.02)
    assert worst_pen <= 0.5e-3
    assert res.force_n[2] == pytest.approx(K * 0.02, rel=1e-3)  # at rest: exactly k·depth
    assert res.contact.point_object_m[2] == pytest.approx(0.005, abs=1e-4)


@pytest.mark.parametrize("speed", [0.05, 0.5])
def test_pressing_into_a_sphere_off_centre(twin: Twin, speed: float) -> None:
    r = _renderer(twin, damping_n_s_m=0.0)
    centre = (0.0, 0.5, 0.1)
    direction = (math.sin(0.5), 0.0, math.cos(0.5))  # 0.5 rad off the pole
    start = 0.06
    for k in range(int(0.03 / speed * 1000) + 50):
        dist = max(0.035, start - speed * k / 1000)
        pos = tuple(c + dist * u for c, u in zip(centre, direction, strict=True))
        res = r.render(_state(pos), k * MS)  # type: ignore[arg-type]
        proxy_r = math.dist(res.proxy_m, centre)
        assert proxy_r >= 0.05 - 0.5e-3
    depth = 0.05 - 0.035
    f = res.force_n
    assert math.sqrt(sum(c * c for c in f)) == pytest.approx(K * depth, rel=0.01)
    assert [c / (K * depth) for c in f] == pytest.approx(list(direction), abs=0.01)


def test_fast_lateral_swipe_across_a_box_edge_stays_outside(twin: Twin) -> None:
    r = _renderer(twin)
    r.render(_state((0.45, 0.0, SURFACE_Z + 0.001)), 0)
    for k in range(1, 400):
        x = 0.45 + 0.5 * k / 1000  # crosses the edge at x = 0.5 at 0.5 m/s, 2 mm deep
        res = r.render(_state((x, 0.0, SURFACE_Z - 0.002), (0.5, 0.0, 0.0)), k * MS)
        px, _, pz = res.proxy_m
        inside = abs(px - 0.35) < 0.15 - 1e-4 and abs(pz - 0.05) < 0.005 - 1e-4
        assert not inside, f"proxy inside the board at tick {k}: {res.proxy_m}"
    assert res.contact is not None and res.force_n[0] < 0.0  # pushed back by the side face


def test_force_on_a_moving_object_follows_its_surface(twin: Twin) -> None:
    r = _renderer(twin, damping_n_s_m=0.0)
    device = (0.35, 0.0, SURFACE_Z - 0.003)
    r.render(_state((0.35, 0.0, SURFACE_Z + 0.001)), 0)
    errors = []
    for k in range(1, 2000):
        t = k / 1000
        dz = 0.001 * math.sin(2 * math.pi * t)  # the board bobs ±1 mm and slides along y
        dy = 0.05 * math.sin(2 * math.pi * 0.5 * t)
        twin.set_pose(1, (0.35, dy, 0.05 + dz), (0.0, 0.0, 0.0, 1.0))
        res = r.render(_state(device), k * MS)
        surface = SURFACE_Z + dz
        errors.append(abs(res.force_n[2] - K * (surface - device[2])))
        assert res.contact is not None
        assert res.proxy_m[2] == pytest.approx(surface, abs=1e-4)
    assert max(errors) < 0.02  # N
    # a tilting board: the force follows the tilted normal
    q = quat_from_axis_angle((1.0, 0.0, 0.0), math.radians(5))
    twin.set_pose(1, (0.35, 0.0, 0.05), q)
    res = r.render(_state(device), 3000 * MS)
    assert res.contact is not None
    n = res.contact.normal_world
    assert n[1] == pytest.approx(-math.sin(math.radians(5)), abs=1e-3)


def test_at_rest_no_chatter_no_energy(twin: Twin) -> None:
    r = _renderer(twin, damping_n_s_m=3.0)
    device = (0.30, 0.01, SURFACE_Z - 0.002)
    r.render(_state((0.30, 0.01, SURFACE_Z + 0.001)), 0)
    forces = [r.render(_state(device), k * MS).force_n for k in range(1, 2001)]
    fz = [f[2] for f in forces[10:]]
    assert max(fz) - min(fz) < 1e-9 and fz[0] == pytest.approx(2.0, rel=1e-3)
    # a small tremor while pressed: the rendering does net negative work on the hand (passive)
    work = 0.0
    last = device
    for k in range(2001, 6001):
        z = device[2] + 0.0002 * math.sin(2 * math.pi * 7 * k / 1000)
        v = 0.0002 * 2 * math.pi * 7 * math.cos(2 * math.pi * 7 * k / 1000)
        pos = (device[0], device[1], z)
        f = r.render(_state(pos, (0.0, 0.0, v)), k * MS).force_n
        work += f[2] * (pos[2] - last[2])
        last = pos
    assert work <= 1e-6  # J: energy flows into the rendering (damping), never out


def test_untrap_when_an_object_moves_into_a_free_proxy(twin: Twin) -> None:
    r = _renderer(twin, damping_n_s_m=0.0)
    device = (0.35, 0.0, SURFACE_Z + 0.001)
    r.render(_state(device), 0)
    twin.set_pose(1, (0.35, 0.0, 0.053), (0.0, 0.0, 0.0, 1.0))  # the board rises 3 mm at once
    res = r.render(_state(device), MS)
    assert res.contact is not None and res.proxy_m[2] == pytest.approx(0.058, abs=1e-4)
    assert res.force_n[2] == pytest.approx(K * 0.002, rel=0.01)


def test_friction_cone_holds_then_slides(twin: Twin) -> None:
    r = _renderer(twin, damping_n_s_m=0.0, friction=True, friction_coefficient=0.5)
    r.render(_state((0.35, 0.0, SURFACE_Z + 0.001)), 0)
    r.render(_state((0.35, 0.0, SURFACE_Z - 0.002)), MS)
    res = r.render(_state((0.3505, 0.0, SURFACE_Z - 0.002)), 2 * MS)  # 0.5 mm < 0.5·2 mm
    assert res.force_n[0] == pytest.approx(-0.5, abs=0.01)
    res = r.render(_state((0.355, 0.0, SURFACE_Z - 0.002)), 3 * MS)  # 5 mm: slides to the cone
    assert res.force_n[0] == pytest.approx(-0.5 * res.force_n[2], rel=0.02)


def test_force_cap_and_disengaged_and_null_source(twin: Twin) -> None:
    r = TwinRenderer(
        twin, RenderingConfig(stiffness_n_m=K, max_force_n=3.0), device_max_force_n=10.0
    )
    r.render(_state((0.35, 0.0, SURFACE_Z + 0.001)), 0)
    res = r.render(_state((0.35, 0.0, SURFACE_Z - 0.01)), MS)
    assert math.dist(res.force_n, (0, 0, 0)) == pytest.approx(3.0) and res.saturated
    off = DeviceState((0.35, 0.0, SURFACE_Z - 0.01), (0, 0, 0, 1), (0, 0, 0), 0, False, 2 * MS)
    assert r.render(off, 2 * MS).force_n == (0.0, 0.0, 0.0)
    assert NullForceSource().render(off, 0).force_n == (0.0, 0.0, 0.0)


def test_a_changed_geometry_is_rendered_with_its_new_shape(twin: Twin) -> None:
    """The renderer keeps each object's shared.geometry shape while its wire geometry stays
    the same object, and makes it anew when a model update brings another geometry."""
    r = _renderer(twin, damping_n_s_m=0.0)
    r.render(_state((0.35, 0.0, SURFACE_Z + 0.001)), 0)
    res = r.render(_state((0.35, 0.0, SURFACE_Z - 0.002)), MS)
    assert res.contact is not None and res.proxy_m[2] == pytest.approx(SURFACE_Z, abs=1e-4)
    box = Primitive.box(0.15, 0.10, 0.010)
    thicker = ObjectAdded(1, 2, "whiteboard", box, IMP, (0.35, 0.0, 0.05), (0, 0, 0, 1.0), False)
    twin.apply(thicker)  # the surface rises 5 mm: the device is now 7 mm deep
    r.reset()
    r.render(_state((0.35, 0.0, SURFACE_Z + 0.006)), 2 * MS)
    res = r.render(_state((0.35, 0.0, SURFACE_Z - 0.002)), 3 * MS)
    assert res.contact is not None and res.proxy_m[2] == pytest.approx(0.060, abs=1e-4)
    assert res.force_n[2] == pytest.approx(K * 0.007, rel=0.01)
