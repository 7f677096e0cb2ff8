"""The soap-bin reference scene (shared/scenes/soap-bin.md) in PyBullet and
MuJoCo: the same figures S, A, B, C, D as `tightpack bench`, with the same
key names, as JSON.

    python -m tightpack.peers [--quick] [--engines pybullet,mujoco] [--json out.json]
                              [--ours ours.json]

(`python bench/peers.py` is the same; `tightpack bench --peers` runs it in
the same run as our figures and adds the ratio table and the targets.)

Needs the optional extra `.[peers]` (pybullet and mujoco, pinned). With
`--ours`, a JSON of our own figures with the same flat keys (either flat or
under an "ours" object) is read and a markdown table of ratios ours/peer is
printed.

Scene fidelity, per engine (also written to the JSON under "settings"):

* Friction. The scene asks for an effective *pair* coefficient of 0.5 on
  every pair. Bullet multiplies the two bodies' lateral friction
  coefficients (btManifoldResult::calculateCombinedFriction, f = f0 * f1),
  so every body (floor, walls, cuboids, pusher) gets sqrt(0.5) = 0.70711.
  MuJoCo takes the element-wise maximum of the two geoms' friction vectors
  (equal geom priorities), so every geom gets sliding friction 0.5
  (condim 3: sliding only). Restitution 0 in Bullet; MuJoCo contacts are
  soft and inelastic (default solref).
* Damping. PyBullet's default linear/angular damping (0.04) is set to 0 to
  match an undamped rigid-body world.
* Kinematic holder and pusher. PyBullet: a fixed constraint (JOINT_FIXED,
  maxForce 1000 N) from the body to a world point that is moved every step
  (changeConstraint); the pusher is a 1 kg box held the same way. MuJoCo: the
  held cuboid is welded (equality weld) to a mocap body moved every step;
  the pusher is a mocap body with a box geom (MuJoCo's kinematic body).
  Release = remove the constraint / deactivate the weld.
* Solvers at their defaults: Bullet sequential impulse (the parameters
  pybullet reports are written out); MuJoCo Newton, 100 iterations, Euler
  integrator, pyramidal cones. Sleeping off: Bullet's deactivation is
  disabled on every body (A is also run with Bullet's sleeping on, as
  A.sleeping_on_steps_per_s); MuJoCo does not sleep.
* Depth (C): PyBullet getCameraImage with ER_TINY_RENDERER (the CPU
  renderer; segmentation off), the OpenGL depth buffer linearised to
  metric depth; PyBullet rayTestBatch (single thread, batches of at most
  16383 rays); MuJoCo mj_multiRay (one call per frame). Every frame ends as a
  float32 (H, W) array of depth along the optical axis. Each method is
  checked against an analytic ray-box depth image of the same scene state.
* B: "2 threads" = 2 Python threads, each stepping 8 of the 16 worlds, in
  lock-step with a barrier per tick; it only scales where the engine
  releases the GIL while stepping. B.2process_world_steps_per_s is the same
  with 2 processes (8 worlds each, not lock-stepped across processes).
  For MuJoCo, B.rollout_{1,2}thread_world_steps_per_s use its own C++
  threaded batch stepper (mujoco.rollout), the fastest way it offers.
* Ratio table (--ours): for C, our depth fps is divided by the peer's
  fastest depth method at that resolution.
"""

from __future__ import annotations

import argparse
import json
import math
import multiprocessing as mp
import os
import platform
import statistics
import sys
import threading
import time

import numpy as np

DT = 1.0 / 240.0
G = -9.81
CUBE_HALF = (0.0475, 0.0325, 0.015)
CUBE_MASS = 0.1
GRID = [(x, y, 0.015) for y in (-0.070, 0.0, 0.070) for x in (-0.100, 0.0, 0.100)]
EXTRA = (0.0, 0.0, 0.095)
WALLS = [
    ((0.0, 0.110, 0.05), (0.175, 0.005, 0.05)),
    ((0.0, -0.110, 0.05), (0.175, 0.005, 0.05)),
    ((0.170, 0.0, 0.05), (0.005, 0.105, 0.05)),
    ((-0.170, 0.0, 0.05), (0.005, 0.105, 0.05)),
]
PAIR_FRICTION = 0.5
CAM_EYE = (0.0, 0.0, 0.6)
CAM_VFOV_DEG = 55.0
NEAR, FAR = 0.05, 2.0
PUSHER_HALF = (0.01, 0.04, 0.02)
PUSHER_Z = 0.025
RESOLUTIONS = [(64, 64), (320, 240), (640, 480)]


# --------------------------------------------------------------------------
# shared geometry: camera rays and the analytic reference depth


def camera_rays(w: int, h: int) -> np.ndarray:
    """Unit ray directions (H*W, 3) through pixel centres, row 0 = top
    (image up = +y, right = +x, looking down -z), and the cosine with the
    optical axis for converting ray length to depth."""
    f = 0.5 * h / math.tan(math.radians(CAM_VFOV_DEG) / 2.0)
    u = (np.arange(w) + 0.5 - 0.5 * w) / f
    v = (np.arange(h) + 0.5 - 0.5 * h) / f
    uu, vv = np.meshgrid(u, v)  # (h, w)
    d = np.stack([uu, -vv, -np.ones_like(uu)], axis=-1).reshape(-1, 3)
    n = np.linalg.norm(d, axis=1, keepdims=True)
    return d / n


def analytic_depth(w: int, h: int, boxes: list) -> np.ndarray:
    """Depth along the optical axis of the scene: the floor z = 0 and
    oriented boxes [(centre, 3x3 rotation, half extents)], slab method."""
    dirs = camera_rays(w, h)
    eye = np.array(CAM_EYE)
    t_best = np.where(dirs[:, 2] < 0, -eye[2] / dirs[:, 2], np.inf)
    for c, r, he in boxes:
        o = (eye - np.asarray(c)) @ np.asarray(r)  # eye in box frame
        dl = dirs @ np.asarray(r)
        with np.errstate(divide="ignore", invalid="ignore"):
            t1 = (-np.asarray(he) - o) / dl
            t2 = (np.asarray(he) - o) / dl
        tmin = np.nanmax(np.minimum(t1, t2), axis=1)
        tmax = np.nanmin(np.maximum(t1, t2), axis=1)
        hit = (tmax >= tmin) & (tmax > 0)
        t = np.where(tmin > 0, tmin, tmax)
        t_best = np.where(hit & (t < t_best), t, t_best)
    depth = t_best * (-dirs[:, 2])
    depth = np.where((t_best <= FAR) & np.isfinite(t_best), depth, 0.0)
    return depth.reshape(h, w).astype(np.float32)


def depth_check(depth: np.ndarray, ref: np.ndarray) -> dict:
    m = (depth > 0) & (ref > 0)
    if not m.any():
        return {"median_abs_err_m": None, "p99_abs_err_m": None}
    e = np.abs(depth[m].astype(np.float64) - ref[m])
    return {
        "median_abs_err_m": float(np.median(e)),
        "p99_abs_err_m": float(np.percentile(e, 99)),
        # Share of the reference's valid pixels this method matches within
        # 5 mm (edge pixels of a rasterizer may land on the other side).
        "within_5mm_frac": float(np.sum(e <= 0.005) / max(1, np.sum(ref > 0))),
    }


def timed(fn, reps: int, warmup: int = 1):
    """Median, min and max seconds of fn() over reps runs after warm-up."""
    for _ in range(warmup):
        fn()
    ts = []
    for _ in range(reps):
        t0 = time.perf_counter()
        fn()
        ts.append(time.perf_counter() - t0)
    return statistics.median(ts), min(ts), max(ts)


def carry_path(start, waypoints, speed_mps: float) -> list:
    """Per-step positions moving at speed through waypoints."""
    out = []
    p = np.array(start, dtype=float)
    step = speed_mps * DT
    for wp in waypoints:
        wp = np.array(wp, dtype=float)
        while True:
            d = wp - p
            n = np.linalg.norm(d)
            if n <= step:
                p = wp.copy()
                out.append(p.copy())
                break
            p = p + d / n * step
            out.append(p.copy())
    return out


# --------------------------------------------------------------------------
# PyBullet


class BulletScene:
    name = "pybullet"
    can_sleep = True

    def __init__(self, sleeping: bool = False):
        import pybullet as p

        self.p = p
        self.sleeping = sleeping
        self.cid = p.connect(p.DIRECT)
        c = self.cid
        p.resetSimulation(physicsClientId=c)
        p.setGravity(0, 0, G, physicsClientId=c)
        p.setTimeStep(DT, physicsClientId=c)
        self.mu = math.sqrt(PAIR_FRICTION)
        plane = p.createCollisionShape(p.GEOM_PLANE, physicsClientId=c)
        self.floor = p.createMultiBody(0, plane, physicsClientId=c)
        self._fix(self.floor)
        self.walls = []
        for ctr, he in WALLS:
            s = p.createCollisionShape(p.GEOM_BOX, halfExtents=he, physicsClientId=c)
            b = p.createMultiBody(0, s, basePosition=ctr, physicsClientId=c)
            self._fix(b)
            self.walls.append(b)
        cube = p.createCollisionShape(p.GEOM_BOX, halfExtents=CUBE_HALF, physicsClientId=c)
        self.grid = []
        for pos in GRID:
            b = p.createMultiBody(CUBE_MASS, cube, basePosition=pos, physicsClientId=c)
            self._fix(b)
            self.grid.append(b)
        self.extra = p.createMultiBody(CUBE_MASS, cube, basePosition=EXTRA, physicsClientId=c)
        self._fix(self.extra)
        self.hold = p.createConstraint(
            self.extra, -1, -1, -1, p.JOINT_FIXED, [0, 0, 0], [0, 0, 0], EXTRA,
            physicsClientId=c,
        )
        p.changeConstraint(self.hold, EXTRA, maxForce=1000, physicsClientId=c)
        self.pusher = None

    def _fix(self, b):
        p = self.p
        p.changeDynamics(
            b, -1, lateralFriction=self.mu, restitution=0.0, linearDamping=0.0,
            angularDamping=0.0, rollingFriction=0.0, spinningFriction=0.0,
            activationState=(p.ACTIVATION_STATE_ENABLE_SLEEPING if self.sleeping
                             else p.ACTIVATION_STATE_DISABLE_SLEEPING),
            physicsClientId=self.cid,
        )

    def step(self, n=1):
        for _ in range(n):
            self.p.stepSimulation(physicsClientId=self.cid)

    def pos(self, b):
        return np.array(self.p.getBasePositionAndOrientation(b, physicsClientId=self.cid)[0])

    def boxes(self):
        out = []
        for b in self.grid + [self.extra] + ([self.pusher] if self.pusher is not None else []):
            x, q = self.p.getBasePositionAndOrientation(b, physicsClientId=self.cid)
            r = np.array(self.p.getMatrixFromQuaternion(q)).reshape(3, 3)
            he = PUSHER_HALF if b == self.pusher else CUBE_HALF
            out.append((x, r, he))
        out += [(c, np.eye(3), he) for c, he in WALLS]
        return out

    def contacts(self):
        cps = self.p.getContactPoints(physicsClientId=self.cid)
        pen = max([-c[8] for c in cps] + [0.0])
        return len(cps), pen

    def set_hold(self, pos):
        self.p.changeConstraint(self.hold, list(pos), maxForce=1000, physicsClientId=self.cid)

    def release(self):
        self.p.removeConstraint(self.hold, physicsClientId=self.cid)

    def add_pusher(self, pos):
        p, c = self.p, self.cid
        s = p.createCollisionShape(p.GEOM_BOX, halfExtents=PUSHER_HALF, physicsClientId=c)
        self.pusher = p.createMultiBody(1.0, s, basePosition=pos, physicsClientId=c)
        self._fix(self.pusher)
        self.push_c = p.createConstraint(
            self.pusher, -1, -1, -1, p.JOINT_FIXED, [0, 0, 0], [0, 0, 0], pos,
            physicsClientId=c,
        )
        p.changeConstraint(self.push_c, pos, maxForce=1000, physicsClientId=c)

    def set_pusher(self, pos):
        self.p.changeConstraint(self.push_c, list(pos), maxForce=1000, physicsClientId=self.cid)

    # depth methods
    def depth_methods(self):
        return {"tinyrenderer": self.depth_tiny, "raytestbatch": self.depth_rays}

    def depth_tiny(self, w, h):
        p = self.p
        view = p.computeViewMatrix(CAM_EYE, [0, 0, 0], [0, 1, 0])
        proj = p.computeProjectionMatrixFOV(CAM_VFOV_DEG, w / h, NEAR, FAR)
        img = p.getCameraImage(
            w, h, view, proj, renderer=p.ER_TINY_RENDERER,
            flags=p.ER_NO_SEGMENTATION_MASK, physicsClientId=self.cid,
        )
        buf = np.asarray(img[3], dtype=np.float64).reshape(h, w)
        depth = FAR * NEAR / (FAR - (FAR - NEAR) * buf)
        depth[buf >= 1.0] = 0.0
        return depth.astype(np.float32)

    def depth_rays(self, w, h, _cache={}):
        key = (w, h)
        if key not in _cache:
            d = camera_rays(w, h)
            eye = np.array(CAM_EYE)
            _cache[key] = (np.tile(eye, (len(d), 1)), eye + d * FAR, -d[:, 2])
        frm, to, cosz = _cache[key]
        frac = np.empty(len(frm))
        n = 16383  # pybullet refuses batches of 16384 rays or more
        for i in range(0, len(frm), n):
            res = self.p.rayTestBatch(
                frm[i:i + n], to[i:i + n], numThreads=1, physicsClientId=self.cid
            )
            frac[i:i + n] = [r[2] if r[0] >= 0 else -1.0 for r in res]
        depth = np.where(frac >= 0, frac * FAR * cosz, 0.0)
        return depth.reshape(h, w).astype(np.float32)

    def close(self):
        self.p.disconnect(physicsClientId=self.cid)

    @staticmethod
    def version():
        import importlib.metadata

        import pybullet as p

        return {"pybullet": importlib.metadata.version("pybullet"),
                "pybullet_api": p.getAPIVersion()}

    def settings(self):
        mu = math.sqrt(PAIR_FRICTION)
        params = self.p.getPhysicsEngineParameters(physicsClientId=self.cid)
        return {
            "engine_parameters": {k: v for k, v in params.items()
                                  if isinstance(v, (int, float))},
            "friction_rule": "product (f0 * f1)",
            "per_body_lateral_friction": mu,
            "pair_friction": mu * mu,
            "restitution": 0.0,
            "damping": 0.0,
            "holder": "JOINT_FIXED constraint, maxForce 1000 N, moved by changeConstraint",
            "pusher": "1 kg box on a JOINT_FIXED constraint, maxForce 1000 N",
            "sleeping": "off (ACTIVATION_STATE_DISABLE_SLEEPING on every body)",
        }


# --------------------------------------------------------------------------
# MuJoCo


def mujoco_xml() -> str:
    walls = "\n".join(
        f'<geom type="box" pos="{c[0]} {c[1]} {c[2]}" size="{h[0]} {h[1]} {h[2]}"/>'
        for c, h in WALLS
    )
    hx, hy, hz = CUBE_HALF
    grid = "\n".join(
        f'<body pos="{x} {y} {z}"><freejoint/>'
        f'<geom type="box" size="{hx} {hy} {hz}" mass="{CUBE_MASS}"/></body>'
        for x, y, z in GRID
    )
    ph = PUSHER_HALF
    return f"""
<mujoco model="soap-bin">
  <option timestep="{DT!r}" gravity="0 0 {G}"/>
  <default><geom friction="{PAIR_FRICTION} 0.005 0.0001" condim="3"/></default>
  <worldbody>
    <geom type="plane" size="0 0 1"/>
    {walls}
    {grid}
    <body name="extra" pos="{EXTRA[0]} {EXTRA[1]} {EXTRA[2]}"><freejoint/>
      <geom type="box" size="{hx} {hy} {hz}" mass="{CUBE_MASS}"/></body>
    <body name="holder" mocap="true" pos="{EXTRA[0]} {EXTRA[1]} {EXTRA[2]}"/>
    <body name="pusher" mocap="true" pos="5 5 {PUSHER_Z}">
      <geom type="box" size="{ph[0]} {ph[1]} {ph[2]}"/></body>
  </worldbody>
  <equality><weld body1="holder" body2="extra"/></equality>
</mujoco>
"""


class MujocoScene:
    name = "mujoco"

    def __init__(self):
        import mujoco

        self.mj = mujoco
        self.m = mujoco.MjModel.from_xml_string(mujoco_xml())
        self.d = mujoco.MjData(self.m)
        mujoco.mj_forward(self.m, self.d)
        self.extra_body = self.m.body("extra").id
        self.grid_bodies = [self.extra_body - 9 + i for i in range(9)]
        self.holder = self.m.body("holder").mocapid[0]
        self.pusher_m = self.m.body("pusher").mocapid[0]
        self.pusher_on = False

    def step(self, n=1):
        for _ in range(n):
            self.mj.mj_step(self.m, self.d)

    def pos_body(self, b):
        return np.array(self.d.xpos[b])

    def boxes(self):
        out = []
        for b in self.grid_bodies + [self.extra_body]:
            out.append((self.d.xpos[b].copy(), self.d.xmat[b].reshape(3, 3).copy(), CUBE_HALF))
        if self.pusher_on:
            out.append((self.d.mocap_pos[self.pusher_m].copy(), np.eye(3), PUSHER_HALF))
        out += [(c, np.eye(3), he) for c, he in WALLS]
        return out

    def contacts(self):
        n = self.d.ncon
        pen = max([-float(self.d.contact[i].dist) for i in range(n)] + [0.0])
        return n, pen

    def set_hold(self, pos):
        self.d.mocap_pos[self.holder] = pos

    def release(self):
        self.d.eq_active[0] = 0

    def add_pusher(self, pos):
        self.pusher_on = True
        self.d.mocap_pos[self.pusher_m] = pos

    def set_pusher(self, pos):
        self.d.mocap_pos[self.pusher_m] = pos

    def depth_methods(self):
        return {"mj_multiray": self.depth_rays}

    def native_batch(self, n_worlds: int, steps: int) -> dict:
        """B with MuJoCo's own threaded batch stepper (mujoco.rollout): each
        world runs `steps` steps on a C++ thread pool with 1 and 2 threads
        (no per-tick lock-step, no Python in the loop)."""
        from mujoco import rollout

        mj = self.mj
        spec = mj.mjtState.mjSTATE_FULLPHYSICS
        st = np.zeros(mj.mj_stateSize(self.m, spec))
        mj.mj_getState(self.m, self.d, st, spec)
        init = np.tile(st, (n_worlds, 1))
        out = {}
        for nthread in (1, 2):
            datas = [mj.MjData(self.m) for _ in range(nthread)]
            rollout.rollout(self.m, datas, init, nstep=10)  # warm-up
            t0 = time.perf_counter()
            rollout.rollout(self.m, datas, init, nstep=steps)
            out[f"B.rollout_{nthread}thread_world_steps_per_s"] = (
                n_worlds * steps / (time.perf_counter() - t0)
            )
        return out

    def depth_rays(self, w, h, _cache={}):
        key = (w, h)
        if key not in _cache:
            d = camera_rays(w, h)
            _cache[key] = (
                np.ascontiguousarray(d.reshape(-1)),
                -d[:, 2],
                np.zeros(len(d), dtype=np.int32),
                np.zeros(len(d)),
            )
        vec, cosz, gid, dist = _cache[key]
        self.mj.mj_multiRay(
            self.m, self.d, np.array(CAM_EYE, dtype=np.float64), vec, None, True, -1,
            gid, dist, None, len(cosz), FAR,
        )
        depth = np.where(gid >= 0, dist * cosz, 0.0)
        return depth.reshape(h, w).astype(np.float32)

    def close(self):
        pass

    @staticmethod
    def version():
        import mujoco

        return {"mujoco": mujoco.__version__}

    def settings(self):
        o = self.m.opt
        return {
            "timestep": float(o.timestep),
            "iterations": int(o.iterations),
            "friction_rule": "element-wise max of the two geoms (equal priority)",
            "per_geom_sliding_friction": PAIR_FRICTION,
            "pair_friction": PAIR_FRICTION,
            "condim": 3,
            "solver": "Newton, 100 iterations, Euler, pyramidal (defaults)",
            "holder": "mocap body + equality weld (default solref)",
            "pusher": "mocap body with a box geom",
            "sleeping": "none (MuJoCo has no sleeping)",
        }


ENGINES = {"pybullet": BulletScene, "mujoco": MujocoScene}


# --------------------------------------------------------------------------
# the figures


def grid_positions(sc):
    if isinstance(sc, BulletScene):
        return np.array([sc.pos(b) for b in sc.grid])
    return np.array([sc.pos_body(b) for b in sc.grid_bodies])


def extra_pos(sc):
    return sc.pos(sc.extra) if isinstance(sc, BulletScene) else sc.pos_body(sc.extra_body)


def fig_s(cls) -> dict:
    sc = cls()
    settings = sc.settings()
    g0 = grid_positions(sc)
    e0 = extra_pos(sc)
    sc.step(240)
    n, pen = sc.contacts()
    drift = float(np.max(np.linalg.norm(grid_positions(sc) - g0, axis=1)))
    sag = float(e0[2] - extra_pos(sc)[2])
    sc.close()
    return {
        "S.contact_points": int(n),
        "S.max_penetration_m": float(pen),
        "S.max_grid_drift_m": drift,
        "S.held_sag_m": sag,
        "settings": settings,
    }


def fig_a(cls, reps) -> dict:
    """A with sleeping off; for an engine that can sleep (Bullet) also
    with sleeping on, as A.sleeping_on_steps_per_s."""

    def run(**kw):
        sc = cls(**kw)
        t0 = time.perf_counter()
        sc.step(2400)
        dt = time.perf_counter() - t0
        sc.close()
        return dt

    out = {}
    variants = [("A.steps_per_s", {})]
    if getattr(cls, "can_sleep", False):
        variants.append(("A.sleeping_on_steps_per_s", {"sleeping": True}))
    for key, kw in variants:
        sps = [2400 / run(**kw) for _ in range(reps)]
        out[key] = statistics.median(sps)
        out[key + "_min"] = min(sps)
        out[key + "_max"] = max(sps)
    return out


def _b_worker(cls_name, n_worlds, steps, q):
    scenes = [ENGINES[cls_name]() for _ in range(n_worlds)]
    for s in scenes:
        s.step(10)
    t0 = time.perf_counter()
    for _ in range(steps):
        for s in scenes:
            s.step()
    q.put(time.perf_counter() - t0)


def fig_b(cls, steps) -> dict:
    worlds = [cls() for _ in range(16)]
    for w in worlds:
        w.step(10)
    t0 = time.perf_counter()
    for _ in range(steps):
        for w in worlds:
            w.step()
    one = 16 * steps / (time.perf_counter() - t0)
    # 2 threads in lock-step: a barrier per tick.
    bar = threading.Barrier(2)

    def half(ws):
        for _ in range(steps):
            for w in ws:
                w.step()
            bar.wait()

    th = [threading.Thread(target=half, args=(worlds[k::2],)) for k in range(2)]
    t0 = time.perf_counter()
    for t in th:
        t.start()
    for t in th:
        t.join()
    two = 16 * steps / (time.perf_counter() - t0)
    for w in worlds:
        w.close()
    # 2 processes, 8 worlds each.
    ctx = mp.get_context("spawn")
    q = ctx.Queue()
    ps = [ctx.Process(target=_b_worker, args=(cls.name, 8, steps, q)) for _ in range(2)]
    for p in ps:
        p.start()
    times = [q.get() for _ in ps]
    for p in ps:
        p.join()
    proc = 16 * steps / max(times)
    out = {
        "B.1thread_world_steps_per_s": one,
        "B.2thread_world_steps_per_s": two,
        "B.2process_world_steps_per_s": proc,
    }
    if hasattr(cls, "native_batch"):
        sc = cls()
        out.update(sc.native_batch(16, steps))
        sc.close()
    return out


def fig_c(cls, reps, resolutions) -> dict:
    sc = cls()
    sc.step(240)
    out = {}
    boxes = sc.boxes()
    for w, h in resolutions:
        ref = analytic_depth(w, h, boxes)
        for name, fn in sc.depth_methods().items():
            med, lo, hi = timed(lambda: fn(w, h), reps)
            out[f"C.{w}x{h}.{name}_fps"] = 1.0 / med
            out[f"C.{w}x{h}.{name}_fps_min"] = 1.0 / hi
            out[f"C.{w}x{h}.{name}_fps_max"] = 1.0 / lo
            chk = depth_check(fn(w, h), ref)
            for k, v in chk.items():
                out[f"C.{w}x{h}.{name}_{k}"] = v
    sc.close()
    return out


def fig_d(cls, reps: int) -> dict:
    """D, repeated `reps` times from a fresh scene: median/min/max steps
    per second of the timed push; the displacement of the first run (the
    engines are deterministic, so every run gives the same)."""
    runs = [push_once(cls) for _ in range(reps)]
    sps = [r["D.steps_per_s"] for r in runs]
    out = dict(runs[0])
    out["D.steps_per_s"] = statistics.median(sps)
    out["D.steps_per_s_min"] = min(sps)
    out["D.steps_per_s_max"] = max(sps)
    out["D.displacement_spread_m"] = max(r["D.displacement_m"] for r in runs) - min(
        r["D.displacement_m"] for r in runs
    )
    return out


def push_once(cls) -> dict:
    sc = cls()
    path = carry_path(EXTRA, [(0, 0, 0.16), (0.30, 0, 0.16), (0.30, 0, 0.016)], 0.2)
    for p in path:
        sc.set_hold(p)
        sc.step()
    sc.release()
    sc.step(72)  # settle 0.3 s
    x0 = extra_pos(sc)
    start = np.array([x0[0] + CUBE_HALF[0] + 0.01 + PUSHER_HALF[0], x0[1], PUSHER_Z])
    sc.add_pusher(start)
    v = 0.05 * DT
    k = 0
    for _ in range(48):
        k += 1
        sc.set_pusher(start - [v * k, 0, 0])
        sc.step()
    t0 = time.perf_counter()
    for _ in range(240):
        k += 1
        sc.set_pusher(start - [v * k, 0, 0])
        sc.step()
    dt = time.perf_counter() - t0
    x1 = extra_pos(sc)
    sc.close()
    return {
        "D.steps_per_s": 240 / dt,
        "D.displacement_m": float(np.linalg.norm((x1 - x0)[:2])),
        "D.cuboid_z_after_m": float(x1[2]),
        "D.carry_steps": len(path),
    }


def run_engine(name: str, quick: bool) -> dict:
    cls = ENGINES[name]
    res = {"version": cls.version()}
    res.update(fig_s(cls))
    res.update(fig_a(cls, 1 if quick else 5))
    res.update(fig_b(cls, 60 if quick else 480))
    res.update(fig_c(cls, 3 if quick else 10, RESOLUTIONS[:2] if quick else RESOLUTIONS))
    res.update(fig_d(cls, 1 if quick else 5))
    return res


def agreement(engines: dict) -> dict:
    """Do the engines build the same scene? Resting drift well under
    0.1 mm, push displacement within 5 mm of the expected 4.9 cm (and of
    each other), every depth method's median error against the analytic
    depth within 2 mm."""
    ok = {k: v for k, v in engines.items() if "error" not in v}
    out = {}
    for name, r in ok.items():
        out[f"{name}.resting_drift_ok"] = r["S.max_grid_drift_m"] < 1e-4
        out[f"{name}.push_displacement_ok"] = abs(r["D.displacement_m"] - 0.049) < 0.005
        med = [v for k, v in r.items() if k.endswith("_median_abs_err_m") and v is not None]
        out[f"{name}.depth_ok"] = bool(med) and max(med) < 0.002
    disp = [r["D.displacement_m"] for r in ok.values()]
    if len(disp) > 1:
        out["push_displacement_spread_m"] = max(disp) - min(disp)
    out["all_ok"] = all(v for k, v in out.items() if k.endswith("_ok"))
    return out


TABLE_KEYS = (
    ["S.contact_points", "S.max_penetration_m", "S.max_grid_drift_m", "S.held_sag_m",
     "A.steps_per_s", "A.sleeping_on_steps_per_s",
     "B.1thread_world_steps_per_s", "B.2thread_world_steps_per_s",
     "B.2process_world_steps_per_s", "B.rollout_1thread_world_steps_per_s",
     "B.rollout_2thread_world_steps_per_s"]
    + [f"C.{w}x{h}.{m}_fps" for w, h in RESOLUTIONS
       for m in ("tinyrenderer", "raytestbatch", "mj_multiray")]
    + ["D.steps_per_s", "D.displacement_m"]
)


def peers_table(result: dict) -> str:
    """Markdown table of a peers.py JSON: median (min-max) per engine."""
    engines = [e for e, r in result["engines"].items() if "error" not in r]

    def fmt(v):
        if v is None:
            return "n/a"
        if isinstance(v, float):
            return f"{v:.0f}" if abs(v) >= 100 else f"{v:.3g}"
        return str(v)

    head = " | ".join(f"{e} {result['engines'][e]['version'].get(e, '')}" for e in engines)
    lines = [f"| key | {head} |", "|---|" + "---|" * len(engines)]
    for k in TABLE_KEYS:
        row = []
        for e in engines:
            r = result["engines"][e]
            cell = fmt(r.get(k))
            if k + "_min" in r and r[k + "_min"] != r[k + "_max"]:
                cell += f" ({fmt(r[k + '_min'])}-{fmt(r[k + '_max'])})"
            row.append(cell)
        if any(c != "n/a" for c in row):
            lines.append(f"| `{k}` | " + " | ".join(row) + " |")
    return "\n".join(lines)


def flatten(d: dict, prefix: str = "") -> dict:
    """{"A": {"steps_per_s": 1}} -> {"A.steps_per_s": 1}; flat keys stay."""
    out = {}
    for k, v in d.items():
        if isinstance(v, dict):
            out.update(flatten(v, f"{prefix}{k}."))
        else:
            out[f"{prefix}{k}"] = v
    return out


def ratio_table(ours: dict, peers: dict) -> str:
    keys = [
        "A.steps_per_s",
        "B.1thread_world_steps_per_s",
        "B.2thread_world_steps_per_s",
        "D.steps_per_s",
    ]
    for w, h in RESOLUTIONS:
        keys += [k for k in ours if k.startswith(f"C.{w}x{h}.") and k.endswith("_fps")]
    lines = ["| figure | ours | " + " | ".join(f"{p} | ours/{p}" for p in peers) + " |"]
    lines.append("|---|---|" + "---|---|" * len(peers))
    for k in keys:
        if k not in ours:
            continue
        row = [k, f"{ours[k]:.4g}"]
        for p, r in peers.items():
            if k.startswith("C."):
                # Compare our depth fps with each of the peer's methods.
                res = k.split(".")[1]
                pk = [x for x in r if x.startswith(f"C.{res}.") and x.endswith("_fps")]
                best = max((r[x] for x in pk), default=None)
                row += [f"{best:.4g}" if best else "n/a",
                        f"{ours[k] / best:.3g}" if best else "n/a"]
            elif k in r:
                row += [f"{r[k]:.4g}", f"{ours[k] / r[k]:.3g}"]
            else:
                row += ["n/a", "n/a"]
        lines.append("| " + " | ".join(row) + " |")
    return "\n".join(lines)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--quick", action="store_true", help="fewer repetitions (< 1 min)")
    ap.add_argument("--engines", default="pybullet,mujoco")
    ap.add_argument("--json", help="write the JSON here (default: stdout)")
    ap.add_argument("--ours", help="JSON of our figures: print a ratio table")
    ap.add_argument("--table", metavar="PEERS_JSON",
                    help="print the markdown table of an earlier run and exit")
    a = ap.parse_args(argv)
    if a.table:
        with open(a.table) as f:
            print(peers_table(json.load(f)))
        return 0
    names = [e.strip() for e in a.engines.split(",") if e.strip()]
    for name in names:
        if name not in ENGINES:
            ap.error(f"unknown engine {name!r}; known: {sorted(ENGINES)}")
    out = run(names, a.quick)
    text = json.dumps(out, indent=2, sort_keys=True)
    if a.json:
        with open(a.json, "w") as f:
            f.write(text + "\n")
    else:
        print(text)
    if a.ours:
        with open(a.ours) as f:
            ours = json.load(f)
        ours = flatten(ours.get("ours", ours))
        peers = {k: v for k, v in out["engines"].items() if "error" not in v}
        print(ratio_table(ours, peers))
    return 0


def run(names=("pybullet", "mujoco"), quick: bool = False) -> dict:
    """Every figure for each engine in ``names`` (an engine that is not
    installed gets an ``error`` entry) and the scenes' agreement block."""
    out = {
        "scene": "soap-bin",
        "date_utc": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
        "machine": {
            "cpu_count": os.cpu_count(),
            "platform": platform.platform(),
            "processor": platform.processor(),
            "python": sys.version.split()[0],
            "loadavg_1_5_15": list(os.getloadavg()),
        },
        "quick": quick,
        "engines": {},
    }
    for name in names:
        try:
            out["engines"][name] = run_engine(name, quick)
        except ImportError as e:
            out["engines"][name] = {"error": f"not installed ({e}); pip install '.[peers]'"}
    out["agreement"] = agreement(out["engines"])
    return out


if __name__ == "__main__":
    sys.exit(main())
