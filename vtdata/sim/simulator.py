"""The :class:`Simulator`: render, label pixels by cell, and try a grasp or push anywhere.

One physics path: :meth:`Simulator.try_action` (one trial, its noise drawn from the caller's
generator) and the dataset generator (:mod:`vtdata.sim.simulate`, whole batches) both go
through :meth:`Simulator.try_batch`. A trial's randomness is a :class:`TrialNoise`: four
uniforms (friction, grip force / vacuum), six F/T normals, 3 x 48 tactile normals and 48 drift
normals, always drawn in that order and amount, whatever the action.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from vtdata import schema as S
from vtdata.errors import VtDataError, VtError
from vtdata.sim import grasp as G
from vtdata.sim import push as P
from vtdata.sim import sensors
from vtdata.sim.objects import (
    MassModel,
    Polyomino,
    build_polyomino,
    config_mass_model,
    nearest_face,
    ray_first_contact,
    sample_area_points,
    sample_boundary_points,
)
from vtdata.sim.profiles import Profile, get_profile, profile_from_dict
from vtdata.sim.render import cell_map as _cell_map
from vtdata.sim.render import render_object

N_UNIFORM = 4
PUSH_STANDOFF_M = 0.010  # the fingertip is lowered this far behind the point, then pushes
_MAX_PUSH_DRAWS = 32  # an explorer redraws a push whose fingertip would land on the object


@dataclass(frozen=True, eq=False)
class Trial:
    """One tried action: ``outcome`` (schema codes), ``ft`` float32 [6] (N, N·m, tool frame,
    tared), ``tactile`` float32 [3, 48] (N; NaN without a tactile sensor), and ``info``: the
    physics behind it (failure mode, lever arm, rotation, CoM travel, ...)."""

    outcome: int
    ft: np.ndarray
    tactile: np.ndarray
    info: dict[str, float] = field(default_factory=dict)


@dataclass(frozen=True, eq=False)
class TrialNoise:
    """The random draws of a batch of trials (see the module docstring)."""

    uniform: np.ndarray  # [n, 4]
    ft: np.ndarray  # [n, 6]
    tactile: np.ndarray  # [n, 3, 48]
    drift: np.ndarray  # [n, 48]

    @staticmethod
    def draw(rng: np.random.Generator) -> TrialNoise:
        return TrialNoise(
            uniform=rng.random((1, N_UNIFORM)),
            ft=rng.standard_normal((1, 6)),
            tactile=rng.standard_normal((1, S.N_TACTILE_FRAMES, S.TACTILE_DIM)),
            drift=rng.standard_normal((1, S.TACTILE_DIM)),
        )

    @staticmethod
    def zeros(n: int) -> TrialNoise:
        """No sensor noise, mid-range parameters (uniforms 0.5)."""
        return TrialNoise(
            uniform=np.full((n, N_UNIFORM), 0.5),
            ft=np.zeros((n, 6)),
            tactile=np.zeros((n, S.N_TACTILE_FRAMES, S.TACTILE_DIM)),
            drift=np.zeros((n, S.TACTILE_DIM)),
        )

    @staticmethod
    def noise_free(uniform: np.ndarray) -> TrialNoise:
        """The trials' friction and force draws ``uniform`` [n, 4], without sensor noise."""
        z = TrialNoise.zeros(uniform.shape[0])
        return TrialNoise(uniform=np.asarray(uniform), ft=z.ft, tactile=z.tactile, drift=z.drift)

    @staticmethod
    def concat(parts: list[TrialNoise]) -> TrialNoise:
        return TrialNoise(
            uniform=np.concatenate([p.uniform for p in parts]),
            ft=np.concatenate([p.ft for p in parts]),
            tactile=np.concatenate([p.tactile for p in parts]),
            drift=np.concatenate([p.drift for p in parts]),
        )

    def take(self, index: np.ndarray) -> TrialNoise:
        return TrialNoise(
            self.uniform[index], self.ft[index], self.tactile[index], self.drift[index]
        )


@dataclass(frozen=True, eq=False)
class TrialBatch:
    """Results of :meth:`Simulator.try_batch`: outcome int8 [n], ft float32 [n, 6], tactile
    float32 [n, 3, 48], info: name -> float64 [n]."""

    outcome: np.ndarray
    ft: np.ndarray
    tactile: np.ndarray
    info: dict[str, np.ndarray]


def _span(lo_hi: tuple[float, float], u: np.ndarray) -> np.ndarray:
    lo, hi = lo_hi
    return lo + (hi - lo) * u


def to_object_frame(
    points_px: np.ndarray, pose: np.ndarray, m_per_px: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Batch image px [n, 2] -> object frame [n, 2] m for poses [n, 3]; also cos, sin of theta."""
    c, s = np.cos(pose[:, 2]), np.sin(pose[:, 2])
    rx = (points_px[:, 0] - pose[:, 0]) * m_per_px
    ry = (points_px[:, 1] - pose[:, 1]) * m_per_px
    return np.stack([c * rx + s * ry, -s * rx + c * ry], axis=1), c, s


class Simulator:
    """The built-in physics of one profile (``"sim-ycbusr"`` or ``"sim-vtgp"``).

    ``pose`` is (x_px, y_px, theta_rad): the object frame's origin (its area centroid) in the
    image and its rotation (positive turns +x towards +y, clockwise in the image). Points are
    (x = column, y = row) px; angles are in the image frame.
    """

    def __init__(self, profile: str | Profile):
        self.profile: Profile = get_profile(profile) if isinstance(profile, str) else profile
        p = self.profile
        self.object_names: list[str] = [o.name for o in p.objects]
        self.config_names: list[str] = [c.name for c in p.configs]
        self.config_object: list[int] = [p.object_index(c.object) for c in p.configs]
        self.polyominoes: list[Polyomino] = [build_polyomino(o, p.brick) for o in p.objects]
        self.masses: list[MassModel] = [
            config_mass_model(
                self.polyominoes[self.config_object[i]], c, p.brick, p.hidden_weight_kg
            )
            for i, c in enumerate(p.configs)
        ]
        self._limit_rho = [
            P.limit_surface(self.polyominoes[self.config_object[i]], m, 1.0, p.gravity_m_s2).rho_m
            for i, m in enumerate(self.masses)
        ]

    @classmethod
    def from_dataset(cls, ds: Any) -> Simulator:
        """The simulator that made a ``source == "sim"`` dataset, from its provenance."""
        prov = getattr(ds, "provenance", None) or {}
        if getattr(ds, "source", None) != "sim" or "parameters" not in prov:
            raise VtDataError(
                f"dataset {getattr(ds, 'name', '?')!r} was not made by vt simulate "
                "(no simulator parameters in its provenance): only sim datasets have a simulator"
            )
        return cls(profile_from_dict(prov["parameters"]))

    # ----------------------------------------------------------------------------------------
    # Catalogue

    @property
    def actions(self) -> tuple[int, ...]:
        """Actions this profile can try (0 grasp, 1 push)."""
        return (S.ACTION_GRASP, S.ACTION_PUSH) if self.profile.push else (S.ACTION_GRASP,)

    @property
    def has_tactile(self) -> bool:
        return self.profile.tactile is not None

    def object_cells(self) -> dict[str, list[list[int]]]:
        """{object: [[col, row], ...]} as stored in /objects/cells."""
        return {o.name: [list(c) for c in o.cells] for o in self.profile.objects}

    def config_com(self) -> np.ndarray:
        """True centre of mass of every configuration, object frame, float32 [C, 2] m."""
        return np.array([m.com_m for m in self.masses], dtype=np.float32)

    def _object(self, object_name: str) -> int:
        return self.profile.object_index(object_name)

    def _config(self, config_name: str) -> int:
        return self.profile.config_index(config_name)

    # ----------------------------------------------------------------------------------------
    # Camera

    def render(
        self, object_name: str, pose: np.ndarray, rng: np.random.Generator | None
    ) -> np.ndarray:
        """Top-down image uint8 [88, 88, 3]; the same for every configuration of the object.
        ``rng`` draws the exposure gain and pixel noise (None: noise-free)."""
        i = self._object(object_name)
        spec = self.profile.objects[i]
        return render_object(
            self.polyominoes[i], spec.color_rgb, self.profile.brick, pose, self.profile.camera, rng
        )

    def cell_map(self, object_name: str, pose: np.ndarray) -> np.ndarray:
        """int16 [88, 88]: -1 background, else the index of the object's cell under the pixel."""
        i = self._object(object_name)
        return _cell_map(self.polyominoes[i], np.asarray(pose, np.float64), self.profile.camera)

    # ----------------------------------------------------------------------------------------
    # Where a random explorer tries

    def sample_pose(self, rng: np.random.Generator, object_name: str | None = None) -> np.ndarray:
        """A random pose (x_px, y_px, theta) float64 [3] with the object wholly in the image
        (any object when ``object_name`` is None), 2 px from the border."""
        cam = self.profile.camera
        if object_name is None:
            radius = max(p.radius_m for p in self.polyominoes)
        else:
            radius = self.polyominoes[self._object(object_name)].radius_m
        r_px = radius / cam.m_per_px + 2.0
        lo, hi = r_px, cam.image_size - 1 - r_px
        if hi < lo:
            raise VtError(
                f"profile {self.profile.name}: an object of radius {radius * 1e3:.0f} mm does not "
                f"fit a {cam.image_size} px image at {cam.m_per_px * 1e3:.2f} mm/px"
            )
        u = rng.random(3)
        return np.array([lo + (hi - lo) * u[0], lo + (hi - lo) * u[1], math.pi * (2 * u[2] - 1)])

    @property
    def closing_axis_rad(self) -> float:
        """The gripper's closing axis in the image frame (rad); 0 for a suction cup (no axis)."""
        return self.profile.grasp.closing_axis_rad if self.profile.grasp else 0.0

    def push_direction(self, object_name: str, pose: np.ndarray, point_px: np.ndarray) -> float:
        """The direction (rad, image frame) of a push at ``point_px``: the inward normal of the
        outline face nearest the point (the face the fingertip touches)."""
        poly = self.polyominoes[self._object(object_name)]
        pose = np.asarray(pose, dtype=np.float64).reshape(1, 3)
        p_obj, c, s = to_object_frame(
            np.asarray(point_px, np.float64).reshape(1, 2), pose, self.profile.camera.m_per_px
        )
        face, _ = nearest_face(poly, p_obj)
        nx, ny = poly.faces.inward[face[0]]
        return float(math.atan2(s[0] * nx + c[0] * ny, c[0] * nx - s[0] * ny))

    def action_angle(
        self, object_name: str, pose: np.ndarray, action: int, point_px: np.ndarray
    ) -> float:
        """The angle every explorer uses at ``point_px``: the fixed closing axis for a grasp,
        :meth:`push_direction` for a push."""
        self._check_action(action)
        if action == S.ACTION_GRASP:
            return self.closing_axis_rad
        return self.push_direction(object_name, pose, point_px)

    def sample_exploration(
        self, object_name: str, pose: np.ndarray, action: int, rng: np.random.Generator
    ) -> tuple[np.ndarray, float]:
        """Where a random explorer tries: (point_px float64 [2], angle_rad).

        Grasp: a point uniform over the object's area, closing along the profile's fixed axis
        (:attr:`closing_axis_rad`). Push: a point uniform along the outline, pushed along the
        inward normal of its face; the point returned is where the fingertip first touches
        (redrawn while the fingertip, lowered ``PUSH_STANDOFF_M`` behind it, would land on the
        object).
        """
        self._check_action(action)
        i = self._object(object_name)
        poly = self.polyominoes[i]
        pose = np.asarray(pose, dtype=np.float64)
        cam = self.profile.camera
        c, s = math.cos(pose[2]), math.sin(pose[2])
        rot = np.array([[c, -s], [s, c]])
        if action == S.ACTION_GRASP:
            u = rng.random(3)
            p_obj = sample_area_points(poly, u[None])[0]
            return pose[:2] + rot @ p_obj / cam.m_per_px, self.closing_axis_rad
        for _ in range(_MAX_PUSH_DRAWS):
            point, inward = sample_boundary_points(poly, rng.random(1))
            d_obj = inward[0]
            start = point[0] - PUSH_STANDOFF_M * d_obj
            if poly.cell_at(start[None])[0] >= 0:
                continue
            t, face, _ = ray_first_contact(poly, start[None], d_obj[None])
            if face[0] < 0:
                continue
            contact = start + t[0] * d_obj
            d_img = rot @ d_obj
            return pose[:2] + rot @ contact / cam.m_per_px, float(math.atan2(d_img[1], d_img[0]))
        raise VtError(f"no push location found on {object_name} after {_MAX_PUSH_DRAWS} draws")

    # ----------------------------------------------------------------------------------------
    # Trying actions

    def _check_action(self, action: int) -> None:
        if action not in self.actions:
            names = ", ".join(f"{a} ({S.ACTIONS[a]})" for a in self.actions)
            raise VtError(f"profile {self.profile.name} cannot try action {action}: it has {names}")

    def try_action(
        self,
        config_name: str,
        pose: np.ndarray,
        action: int,
        point_px: np.ndarray,
        angle_rad: float,
        rng: np.random.Generator,
    ) -> Trial:
        """Try one grasp (action 0) or push (action 1) at ``point_px`` with closing axis / push
        direction ``angle_rad`` on configuration ``config_name`` at ``pose``; its friction,
        force and sensor noise are drawn from ``rng``."""
        c = self._config(config_name)
        noise = TrialNoise.draw(rng)
        batch = self.try_batch(
            c,
            int(action),
            np.asarray(pose, np.float64).reshape(1, 3),
            np.asarray(point_px, np.float64).reshape(1, 2),
            np.array([float(angle_rad)]),
            noise,
        )
        return Trial(
            outcome=int(batch.outcome[0]),
            ft=batch.ft[0],
            tactile=batch.tactile[0],
            info={k: float(v[0]) for k, v in batch.info.items()},
        )

    def try_batch(
        self,
        config: int,
        action: int,
        pose: np.ndarray,
        point_px: np.ndarray,
        angle_rad: np.ndarray,
        noise: TrialNoise,
    ) -> TrialBatch:
        """Vectorised trials of one configuration and action: pose [n, 3], point_px [n, 2],
        angle_rad [n], noise for n trials."""
        self._check_action(action)
        if not 0 <= config < len(self.config_names):
            raise VtError(
                f"configuration index {config} is outside 0..{len(self.config_names) - 1}"
            )
        pose = np.asarray(pose, np.float64)
        point_px = np.asarray(point_px, np.float64)
        angle_rad = np.asarray(angle_rad, np.float64)
        if action == S.ACTION_PUSH:
            return self._push(config, pose, point_px, angle_rad, noise)
        if self.profile.suction is not None:
            return self._suction(config, pose, point_px, angle_rad, noise)
        return self._two_finger(config, pose, point_px, angle_rad, noise)

    def _nan_tactile(self, n: int) -> np.ndarray:
        return np.full((n, S.N_TACTILE_FRAMES, S.TACTILE_DIM), np.nan, dtype=np.float32)

    def _batch_frame(
        self, config: int, pose: np.ndarray, point_px: np.ndarray
    ) -> tuple[Polyomino, MassModel, np.ndarray, np.ndarray, np.ndarray]:
        """(object, masses, points in the object frame [n, 2] m, cos theta, sin theta)."""
        poly = self.polyominoes[self.config_object[config]]
        p_obj, c, s = to_object_frame(point_px, pose, self.profile.camera.m_per_px)
        return poly, self.masses[config], p_obj, c, s

    def _two_finger(
        self,
        config: int,
        pose: np.ndarray,
        point_px: np.ndarray,
        angle: np.ndarray,
        noise: TrialNoise,
    ) -> TrialBatch:
        p = self.profile
        gp = p.grasp
        assert gp is not None
        poly, mass, p_obj, _, _ = self._batch_frame(config, pose, point_px)
        n = pose.shape[0]
        alpha = angle - pose[:, 2]
        grip = _span(gp.grip_force_n, noise.uniform[:, 0])
        mu = _span(gp.mu_pad, noise.uniform[:, 1])
        res = G.two_finger_grasp(
            poly,
            mass,
            p_obj,
            alpha,
            grip,
            mu,
            stroke_m=gp.stroke_m,
            pad_width_m=gp.pad_width_m,
            finger_width_m=gp.finger_width_m,
            pad_height_m=gp.pad_height_m,
            pad_clearance_m=gp.pad_clearance_m,
            brick_height_m=p.brick.height_m,
            min_contact_m=gp.min_contact_m,
            gravity=p.gravity_m_s2,
        )
        mode = res.mode
        weight = mass.mass_kg * p.gravity_m_s2
        mu_k = mu * gp.mu_kinetic_ratio
        # external load on the tool at "mid" (holding after the lift), tool frame
        force = np.zeros((n, 3))
        arm = res.com_tool_m.copy()
        stable = mode == G.MODE_STABLE
        force[stable, 2] = weight
        torsion = mode == G.MODE_TORSION
        # slipping about the grasp axis, the object pivots onto its far end on the table:
        # W d - R L = tau_k (kinetic torsional friction of both pads) gives the table's share R
        tau_k = mu_k * grip * (res.r_tau_a_m + res.r_tau_b_m)
        table = np.clip((weight * np.abs(res.lever_arm_m) - tau_k) / res.far_end_m, 0.0, weight)
        held = weight - table
        force[torsion, 2] = held[torsion]
        # the table reaction acts at the far end: shift the load's arm so the moment matches
        side = np.sign(res.lever_arm_m)
        axis_u = res.com_tool_m[:, 1] - res.lever_arm_m
        moment_x = weight * res.com_tool_m[:, 1] - table * (axis_u + side * res.far_end_m)
        with np.errstate(invalid="ignore", divide="ignore"):
            arm[torsion, 1] = (moment_x / np.where(held > 0, held, 1.0))[torsion]
        stroke = mode == G.MODE_STROKE
        force[stroke, 2] = -gp.touch_stop_n
        arm[stroke, 0] = res.collided_side[stroke] * (0.5 * gp.stroke_m + 0.005)
        arm[stroke, 1] = 0.0
        wrench = sensors.wrench_from_load(force, arm, gp.tool_length_m)
        ft = sensors.add_ft_noise(wrench, noise.ft, p.ft)

        tactile = self._nan_tactile(n)
        if p.tactile is not None:
            tp = p.tactile
            touching = np.isin(mode, (G.MODE_STABLE, G.MODE_TORSION, G.MODE_DROP))
            pad_top = gp.pad_clearance_m + gp.pad_height_m
            v0 = np.full(n, max(0.0, pad_top - p.brick.height_m))
            v1 = np.full(n, gp.pad_height_m)
            con = res.contacts
            u0 = np.where(touching, np.maximum(con.lo_a, -gp.pad_width_m / 2), 0.0)
            u1 = np.where(touching, np.minimum(con.hi_a, gp.pad_width_m / 2), 0.0)
            normal = np.where(touching[:, None], grip[:, None], 0.0) * np.ones((1, 3))
            shear_v = np.zeros((n, 3))
            tors = np.zeros((n, 3))
            slipping = np.zeros((n, 3), dtype=bool)
            cap = np.stack([mu, mu, mu], axis=1)
            centre_a = 0.5 * (u0 + u1)
            # pad A's share of the weight moment, about its own patch centre
            tau_pad = 0.5 * weight * (res.com_tool_m[:, 1] - centre_a)
            for k in (1, 2):
                shear_v[stable, k] = 0.5 * weight
                tors[stable, k] = tau_pad[stable]
            shear_v[torsion, 1] = 0.5 * weight
            tors[torsion, 1] = tau_pad[torsion]
            slipping[torsion, 1] = True
            shear_v[torsion, 2] = 0.5 * held[torsion]
            tors[torsion, 2] = (0.5 * tau_k * side)[torsion]
            slipping[torsion, 2] = True
            cap[torsion, 2] = mu_k[torsion]
            drop = mode == G.MODE_DROP
            shear_v[drop, 1] = 0.5 * weight
            slipping[drop, 1] = True
            normal[drop, 2] = 0.0  # the object has slid out of the fingers
            load = sensors.PadLoad(
                u0=u0,
                u1=u1,
                v0=v0,
                v1=v1,
                normal=normal,
                shear_u=np.zeros((n, 3)),
                shear_v=shear_v,
                torsion=tors,
                mu=cap,
                slipping=slipping,
            )
            tactile = sensors.tactile_reading(
                sensors.pad_forces(load, tp), noise.tactile, noise.drift, tp
            )
        outcome = stable.astype(np.int8)
        info = {
            "mode": mode.astype(np.float64),
            "lever_arm_m": res.lever_arm_m,
            "load_a": res.load_a,
            "load_b": res.load_b,
            "grip_force_n": grip,
            "mu": mu,
            "mass_kg": np.full(n, mass.mass_kg),
        }
        return TrialBatch(outcome=outcome, ft=ft, tactile=tactile, info=info)

    def _suction(
        self,
        config: int,
        pose: np.ndarray,
        point_px: np.ndarray,
        angle: np.ndarray,
        noise: TrialNoise,
    ) -> TrialBatch:
        p = self.profile
        sp = p.suction
        assert sp is not None
        poly, mass, p_obj, c, s = self._batch_frame(config, pose, point_px)
        n = pose.shape[0]
        vacuum = _span(sp.vacuum_pa, noise.uniform[:, 0])
        res = G.suction_grasp(
            poly,
            mass,
            p_obj,
            vacuum,
            cup_radius_m=sp.cup_radius_m,
            lip_factor=sp.lip_factor,
            gravity=p.gravity_m_s2,
        )
        stable = res.mode == G.MODE_STABLE
        # CoM offset: object frame -> image frame (pose) -> tool frame (angle)
        off = res.com_offset_m
        img = np.stack([c * off[:, 0] - s * off[:, 1], s * off[:, 0] + c * off[:, 1]], axis=1)
        ca, sa = np.cos(angle), np.sin(angle)
        arm = np.stack([ca * img[:, 0] + sa * img[:, 1], -sa * img[:, 0] + ca * img[:, 1]], axis=1)
        force = np.zeros((n, 3))
        force[stable, 2] = mass.mass_kg * p.gravity_m_s2
        wrench = sensors.wrench_from_load(force, arm, sp.tool_length_m)
        ft = sensors.add_ft_noise(wrench, noise.ft, p.ft)
        info = {
            "mode": res.mode.astype(np.float64),
            "lever_arm_m": res.lever_arm_m,
            "peel_moment_nm": res.peel_moment_nm,
            "capacity_nm": res.capacity_nm,
            "mass_kg": np.full(n, mass.mass_kg),
        }
        return TrialBatch(
            outcome=stable.astype(np.int8), ft=ft, tactile=self._nan_tactile(n), info=info
        )

    def _push(
        self,
        config: int,
        pose: np.ndarray,
        point_px: np.ndarray,
        angle: np.ndarray,
        noise: TrialNoise,
    ) -> TrialBatch:
        p = self.profile
        pp = p.push
        assert pp is not None
        poly, mass, p_obj, c, s = self._batch_frame(config, pose, point_px)
        n = pose.shape[0]
        m_px = p.camera.m_per_px
        ca, sa = np.cos(angle), np.sin(angle)
        d_obj = np.stack([c * ca + s * sa, -s * ca + c * sa], axis=1)
        start = p_obj - PUSH_STANDOFF_M * d_obj
        landed = poly.cell_at(start) >= 0
        t, face, along = ray_first_contact(poly, start, d_obj)
        travel_total = PUSH_STANDOFF_M + pp.distance_m
        reach = ~landed & (face >= 0) & (t < travel_total)
        face = np.where(reach, face, -1)
        distance = np.where(reach, travel_total - np.where(reach, t, 0.0), pp.distance_m)
        mu_table = _span(pp.mu_table, noise.uniform[:, 0])
        mu_c = _span(pp.mu_pusher, noise.uniform[:, 1])
        weight = mass.mass_kg * p.gravity_m_s2
        com_img = np.stack(
            [c * mass.com_m[0] - s * mass.com_m[1], s * mass.com_m[0] + c * mass.com_m[1]], axis=1
        )
        com0 = pose[:, :2] * m_px + com_img
        res = P.simulate_push(
            poly,
            mass,
            self._limit_rho[config],
            mu_table * weight,
            com0,
            pose[:, 2],
            face,
            along,
            np.stack([ca, sa], axis=1),
            mu_c,
            distance,
            pp.n_steps,
        )
        outcome = P.push_outcome(
            res.rotation_rad, res.travel_m, distance, pp.rotation_tol_rad, pp.beta
        )
        outcome[~res.touched] = P.OUTCOME_MIXED
        # contact force on the object (world) -> the tool's load (-f) in the tool frame
        f = res.force_n
        f_tool = np.stack(
            [
                ca[:, None] * f[..., 0] + sa[:, None] * f[..., 1],
                -sa[:, None] * f[..., 0] + ca[:, None] * f[..., 1],
            ],
            axis=-1,
        )  # [n, 3, 2], force on the object in tool axes
        load_mid = np.concatenate([-f_tool[:, 1], np.zeros((n, 1))], axis=1)
        wrench = sensors.wrench_from_load(load_mid, np.zeros((n, 2)), pp.tool_length_m)
        ft = sensors.add_ft_noise(wrench, noise.ft, p.ft)
        tactile = self._nan_tactile(n)
        if p.tactile is not None:
            tp = p.tactile
            gp = p.grasp
            pad_h = gp.pad_height_m if gp else 4 * tp.pitch_m
            clearance = gp.pad_clearance_m if gp else 0.003
            v_top = max(0.0, clearance + pad_h - p.brick.height_m)
            v_mid = 0.5 * (v_top + pad_h)
            half = 0.5 * pp.patch_m
            scale = np.array([0.5, 1.0, 1.0])  # the contact frame catches the force rising
            normal = np.clip(f_tool[..., 0], 0.0, None) * scale
            shear_u = -f_tool[..., 1] * scale
            load = sensors.PadLoad(
                u0=np.full(n, -half),
                u1=np.full(n, half),
                v0=np.full(n, v_mid - half),
                v1=np.full(n, v_mid + half),
                normal=normal,
                shear_u=shear_u,
                shear_v=np.zeros((n, 3)),
                torsion=np.zeros((n, 3)),
                mu=np.repeat(mu_c[:, None], 3, axis=1),
                slipping=res.sliding,
            )
            tactile = sensors.tactile_reading(
                sensors.pad_forces(load, tp), noise.tactile, noise.drift, tp
            )
        info = {
            "rotation_rad": res.rotation_rad,
            "travel_m": res.travel_m,
            "slip_m": res.slip_m,
            "touched": res.touched.astype(np.float64),
            "sliding_mid": res.sliding[:, 1].astype(np.float64),
            "mu_pusher": mu_c,
            "mass_kg": np.full(n, mass.mass_kg),
        }
        return TrialBatch(outcome=outcome, ft=ft, tactile=tactile, info=info)
