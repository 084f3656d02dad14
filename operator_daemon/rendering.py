"""Haptic rendering at 1 kHz behind a pluggable :class:`ForceSource` contract.

Today's source is :class:`TwinRenderer`, a god-object (proxy) renderer against the twin;
spec 04's passivity-controlled measured force will be another :class:`ForceSource`.

God-object algorithm, once per tick (all geometry in plain float tuples, see frames.py):

1. **Carry.** If the proxy was in contact with object O, it is re-placed at the same point of
   O's frame, so it stays on the surface of a moving object (and moves with a model jump —
   which is why the model updater smooths).
2. **Un-trap.** A free proxy that a moving object has swallowed is pushed out to the nearest
   surface point (:meth:`shared.geometry.Shape.push_out` for primitives, PyBullet closest
   points for meshes: the twin's PyBullet body is the mesh's convex hull, which the ray test
   of step 3 meets too).
3. **Move.** The proxy moves from where it is toward the device point with a continuous ray
   test (no pop-through at any speed: at 0.5 m/s a tick is 0.5 mm of ray). When blocked it
   stops ``surface_epsilon_m`` outside the surface and the remaining motion is projected onto
   the constraint planes met so far (one plane: slide; two: along their crease; three: stop),
   and re-tested, up to ``max_iterations`` times. Optional Coulomb friction: the proxy does
   not slide while the tangential offset is inside the friction cone μ·depth.
4. **Force.** f̂ = k·(proxy − device) + b·(v_proxy − v_device) in contact, zero when free; the
   damping part may not pull the hand into the surface (f̂·n ≥ 0 is kept); |f̂| is capped at
   the device's maximum force. At rest (device and proxy still) f̂ = k·(proxy − device) is
   constant: no chatter and, the spring being conservative, no energy generated.

The contact (object id and version, proxy point in the object frame, normal, depth) is
reported for the virtual ink and for the operator sample.
"""

from __future__ import annotations

import math
from abc import ABC, abstractmethod
from dataclasses import dataclass

import pybullet as p
from pydantic import Field

from operator_daemon.devices import DeviceState
from operator_daemon.frames import Vec3, inverse_transform_point, quat_rotate, transform_point
from operator_daemon.twin import Twin, TwinObject
from shared.config import Frozen
from shared.geometry import Shape, from_wire
from shared.wire.messages import Geometry, TriangleMesh

ZERO: Vec3 = (0.0, 0.0, 0.0)


class RenderingConfig(Frozen):
    """Haptic rendering parameters."""

    stiffness_n_m: float = Field(default=1000.0, gt=0.0, le=20_000.0)
    damping_n_s_m: float = Field(default=2.0, ge=0.0, le=200.0)
    max_force_n: float | None = Field(
        default=None, gt=0.0, description="None: the device's maximum"
    )
    use_object_impedance: bool = Field(
        default=False,
        description="take k and b from the twin object's impedance (capped by the values above)",
    )
    friction: bool = False
    friction_coefficient: float | None = Field(
        default=None, ge=0.0, le=5.0, description="None: the object's impedance friction"
    )
    max_iterations: int = Field(default=3, ge=1, le=10)
    surface_epsilon_m: float = Field(default=1e-5, gt=0.0, le=1e-3)


@dataclass(frozen=True, slots=True)
class ContactState:
    """Where the proxy touches a twin object."""

    object_id: int
    version: int
    point_world_m: Vec3
    point_object_m: Vec3  # the proxy in the object's frame (the virtual ink point)
    normal_world: Vec3
    depth_m: float  # how far the device is behind the surface along the normal


@dataclass(frozen=True, slots=True)
class RenderResult:
    force_n: Vec3
    proxy_m: Vec3
    contact: ContactState | None
    saturated: bool = False


class ForceSource(ABC):
    """Computes the force to display from the device state, once per tick."""

    @abstractmethod
    def render(self, device: DeviceState, now_ns: int) -> RenderResult:
        """The force (world frame, N) for the device state ``device`` at ``now_ns``."""

    def reset(self) -> None:  # noqa: B027 - optional hook
        """Forget contact state (the twin was rebuilt, the device disengaged, an alarm)."""


class NullForceSource(ForceSource):
    """No force: the proxy is the device point."""

    def render(self, device: DeviceState, now_ns: int) -> RenderResult:
        return RenderResult(ZERO, device.position_m, None)


def _sub(a: Vec3, b: Vec3) -> Vec3:
    return (a[0] - b[0], a[1] - b[1], a[2] - b[2])


def _dot(a: Vec3, b: Vec3) -> float:
    return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]


def _cross(a: Vec3, b: Vec3) -> Vec3:
    return (a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0])


def _norm(a: Vec3) -> float:
    return math.sqrt(a[0] * a[0] + a[1] * a[1] + a[2] * a[2])


class TwinRenderer(ForceSource):
    """God-object rendering against a :class:`~operator_daemon.twin.Twin` (module doc)."""

    def __init__(self, twin: Twin, config: RenderingConfig, device_max_force_n: float) -> None:
        self.twin = twin
        self.config = config
        cap = (
            device_max_force_n
            if config.max_force_n is None
            else min(config.max_force_n, device_max_force_n)
        )
        self.max_force_n = cap
        self._eps = config.surface_epsilon_m
        self._probe = p.createCollisionShape(
            p.GEOM_SPHERE, radius=1e-5, physicsClientId=twin.client
        )
        self.proxy_m: Vec3 | None = None
        self._contact_obj: TwinObject | None = None
        self._contact_local: Vec3 = ZERO
        self._contact_normal_local: Vec3 = (0.0, 0.0, 1.0)
        self._generation = twin.generation
        self._last_ns: int | None = None
        self._last_proxy: Vec3 = ZERO
        self.rays = 0
        self.untraps = 0
        # each primitive object's shared.geometry shape, with the wire geometry it was made of
        self._shapes: dict[int, tuple[Geometry, Shape]] = {}

    def reset(self) -> None:
        self.proxy_m = None
        self._contact_obj = None
        self._last_ns = None
        self._generation = self.twin.generation
        self._shapes.clear()

    def _shape(self, obj: TwinObject) -> Shape:
        """The geometry shape of a twin object, made once per geometry it carries (the loops
        below read the cache themselves first: a call less per object and tick)."""
        g = obj.geometry
        cached = self._shapes.get(obj.object_id)
        if cached is not None and cached[0] is g:
            return cached[1]
        shape = from_wire(g)
        self._shapes[obj.object_id] = (g, shape)
        return shape

    # -- step 2 --------------------------------------------------------------------------

    def _untrap(self, proxy: Vec3) -> tuple[Vec3, TwinObject | None, Vec3]:
        shapes = self._shapes
        for obj in self.twin.objects.values():
            if math.dist(proxy, obj.position_m) > obj.bound_radius_m:
                continue
            g = obj.geometry
            pose = obj.pose
            if isinstance(g, TriangleMesh):
                res = p.getClosestPoints(
                    bodyA=obj.body_id,
                    bodyB=-1,
                    distance=0.0,
                    collisionShapeB=self._probe,
                    collisionShapePositionB=list(proxy),
                    physicsClientId=self.twin.client,
                )
                if not res or res[0][8] >= 0.0:
                    continue
                on_a, n_ba = res[0][5], res[0][7]
                normal = (-n_ba[0], -n_ba[1], -n_ba[2])
                surface = (on_a[0], on_a[1], on_a[2])
            else:
                cached = shapes.get(obj.object_id)
                shape = cached[1] if cached is not None and cached[0] is g else self._shape(obj)
                found = shape.push_out(inverse_transform_point(pose, proxy))
                if found is None:
                    continue
                surface = transform_point(pose, found[0])
                normal = quat_rotate(pose[1], found[1])
            self.untraps += 1
            e = self._eps
            return (
                (
                    surface[0] + normal[0] * e,
                    surface[1] + normal[1] * e,
                    surface[2] + normal[2] * e,
                ),
                obj,
                normal,
            )
        return proxy, None, ZERO

    # -- step 3 --------------------------------------------------------------------------

    def _friction(self, obj: TwinObject) -> float:
        if not self.config.friction:
            return 0.0
        mu = self.config.friction_coefficient
        return obj.impedance.friction if mu is None else mu

    def _move(
        self, proxy: Vec3, device: Vec3, obj: TwinObject | None, normal: Vec3
    ) -> tuple[Vec3, TwinObject | None, Vec3]:
        eps = self._eps
        planes: list[Vec3] = []
        hit_obj = obj
        hit_normal = normal
        if obj is not None:
            planes.append(normal)
        target = self._constrain(proxy, device, planes, obj)
        for _ in range(self.config.max_iterations):
            move = _sub(target, proxy)
            if _norm(move) < 1e-9:
                break
            self.rays += 1
            found = self._raycast(proxy, target)
            if found is None:
                proxy = target
                break
            o, f, n = found
            hp = (proxy[0] + f * move[0], proxy[1] + f * move[1], proxy[2] + f * move[2])
            # stop just outside the surface (never behind the ray's start)
            cand = (hp[0] + n[0] * eps, hp[1] + n[1] * eps, hp[2] + n[2] * eps)
            if _dot(_sub(cand, proxy), move) < 0.0:
                cand = proxy
            proxy = cand
            hit_obj, hit_normal = o, n
            if len(planes) >= 3:
                break
            planes.append((n[0], n[1], n[2]))
            target = self._constrain(proxy, device, planes, hit_obj)
        return proxy, hit_obj, hit_normal

    def _raycast(self, a: Vec3, b: Vec3) -> tuple[TwinObject, float, Vec3] | None:
        """First surface on the segment a→b: (object, fraction, world normal). Boxes, spheres
        and planes exactly (:meth:`shared.geometry.Shape.ray`); other shapes with one PyBullet
        ray test."""
        best: tuple[TwinObject, float, Vec3] | None = None
        need_bullet = False
        seg_len = math.dist(a, b)
        shapes = self._shapes
        for obj in self.twin.objects.values():
            g = obj.geometry
            if (
                not math.isinf(obj.bound_radius_m)
                and math.dist(a, obj.position_m) > obj.bound_radius_m + seg_len
            ):
                continue
            if isinstance(g, TriangleMesh):
                need_bullet = True
                continue
            cached = shapes.get(obj.object_id)
            shape = cached[1] if cached is not None and cached[0] is g else self._shape(obj)
            if not shape.exact_ray:
                need_bullet = True
                continue
            pose = obj.pose
            hit = shape.ray(inverse_transform_point(pose, a), inverse_transform_point(pose, b))
            if hit is not None and (best is None or hit[0] < best[1]):
                best = (obj, hit[0], quat_rotate(pose[1], hit[1]))
        if need_bullet:
            res = p.rayTest(a, b, physicsClientId=self.twin.client)[0]
            o = self.twin.by_body.get(res[0])
            if o is not None and (best is None or res[2] < best[1]):
                g = o.geometry
                if isinstance(g, TriangleMesh) or not self._shape(o).exact_ray:
                    n = res[4]
                    best = (o, float(res[2]), (n[0], n[1], n[2]))
        return best

    def _constrain(
        self, proxy: Vec3, device: Vec3, planes: list[Vec3], obj: TwinObject | None
    ) -> Vec3:
        """Where the proxy may go toward ``device`` without entering the constraint planes."""
        r = _sub(device, proxy)
        active = [n for n in planes if _dot(r, n) < 0.0]
        if not active:
            return device
        if len(active) == 1:
            n = active[0]
            dn = _dot(r, n)
            rt = (r[0] - dn * n[0], r[1] - dn * n[1], r[2] - dn * n[2])
            if obj is not None:
                mu = self._friction(obj)
                if mu > 0.0:
                    lt = _norm(rt)
                    allowed = lt - mu * (-dn)
                    if allowed <= 0.0:
                        return proxy
                    s = allowed / lt
                    rt = (rt[0] * s, rt[1] * s, rt[2] * s)
            return (proxy[0] + rt[0], proxy[1] + rt[1], proxy[2] + rt[2])
        if len(active) == 2:
            line = _cross(active[0], active[1])
            ll = _dot(line, line)
            if ll < 1e-12:
                return proxy
            s = _dot(r, line) / ll
            return (proxy[0] + s * line[0], proxy[1] + s * line[1], proxy[2] + s * line[2])
        return proxy

    # -- the tick ------------------------------------------------------------------------

    def render(self, device: DeviceState, now_ns: int) -> RenderResult:
        d = device.position_m
        twin = self.twin
        if self._generation != twin.generation:
            # bodies were created or removed: keep the contact only if its object survived
            obj0 = self._contact_obj
            if obj0 is not None and twin.objects.get(obj0.object_id) is not obj0:
                self._contact_obj = None
            self._generation = twin.generation
            self._shapes.clear()
        if self.proxy_m is None or not device.engaged:
            self.proxy_m = d
            self._contact_obj = None
            self._last_ns = now_ns
            self._last_proxy = d
            return RenderResult(ZERO, d, None)
        obj = self._contact_obj
        normal = ZERO
        if obj is not None:
            pose = obj.pose
            proxy = transform_point(pose, self._contact_local)
            normal = quat_rotate(pose[1], self._contact_normal_local)
        else:
            proxy, obj, normal = self._untrap(self.proxy_m)
        proxy, obj, normal = self._move(proxy, d, obj, normal)
        gap = _sub(proxy, d)
        contact: ContactState | None = None
        surface = proxy
        eps = self._eps
        if obj is None or _norm(gap) < 1e-9 or _dot(gap, normal) <= eps:
            obj = None
        else:
            pose = obj.pose
            self._contact_local = inverse_transform_point(pose, proxy)
            self._contact_normal_local = quat_rotate(
                (-pose[1][0], -pose[1][1], -pose[1][2], pose[1][3]), normal
            )
            # the proxy floats eps outside the surface; force and ink use the surface point
            surface = (
                proxy[0] - eps * normal[0],
                proxy[1] - eps * normal[1],
                proxy[2] - eps * normal[2],
            )
            gap = _sub(surface, d)
            local = inverse_transform_point(pose, surface)
            contact = ContactState(
                obj.object_id, obj.version, surface, local, normal, _dot(gap, normal)
            )
        self._contact_obj = obj
        # force
        force = ZERO
        saturated = False
        if obj is not None:
            k, b = self.config.stiffness_n_m, self.config.damping_n_s_m
            if self.config.use_object_impedance:
                imp = obj.impedance
                k = min(k, imp.stiffness_n_m) if imp.stiffness_n_m > 0 else k
                b = min(b, imp.damping_n_s_m)
            fx, fy, fz = k * gap[0], k * gap[1], k * gap[2]
            last_ns = self._last_ns
            if b > 0.0 and last_ns is not None and now_ns > last_ns:
                inv_dt = 1e9 / (now_ns - last_ns)
                lp = self._last_proxy
                vd = device.velocity_m_s
                fx += b * ((proxy[0] - lp[0]) * inv_dt - vd[0])
                fy += b * ((proxy[1] - lp[1]) * inv_dt - vd[1])
                fz += b * ((proxy[2] - lp[2]) * inv_dt - vd[2])
                fn = fx * normal[0] + fy * normal[1] + fz * normal[2]
                if fn < 0.0:  # damping must not pull the hand into the surface
                    fx, fy, fz = fx - fn * normal[0], fy - fn * normal[1], fz - fn * normal[2]
            mag = math.sqrt(fx * fx + fy * fy + fz * fz)
            if mag > self.max_force_n:
                s = self.max_force_n / mag
                fx, fy, fz = fx * s, fy * s, fz * s
                saturated = True
            force = (fx, fy, fz)
        self.proxy_m = proxy
        self._last_proxy = proxy
        self._last_ns = now_ns
        return RenderResult(force, surface, contact, saturated)
